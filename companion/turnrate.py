"""The platform's turn rate from its broadcast velocity: a coordinated-turn acceleration model.

The observer (9) estimates the platform's acceleration with a constant-acceleration model. In a
steady turn the acceleration vector rotates (a constant jerk |a| omega), which that model tracks
with a lag and a shortfall: measured on a 10 m/s, 0.3 rad/s turn, |a_hat| = 2.6 m/s^2 against the
true 3.0 and some 20 deg behind, which leaves a steady 0.4-0.7 m tracking error in the homing phase.
A turning vehicle is better described by its turn rate (the coordinated-turn model of target
tracking): omega = d psi_v / dt, psi_v = atan2(v_E, v_N) of the broadcast GPS velocity, and

    a = omega e3 x v + (a_hat . v_hat) v_hat            (NED; omega > 0 turns right)

i.e. the centripetal part from the turn rate and the along-track part from the observer. omega is
the low-passed heading difference of successive new broadcast velocities. At low speed the GPS
velocity's heading is noise (0.02 m/s at 0.6 m/s is 2 deg a sample), so :func:`blend_acceleration`
hands over from the observer's a_hat (below ``min_speed_m_s``) to the model (above
``full_speed_m_s``) linearly in between.

The observer's a_hat lags a deck that speeds up or brakes as well: its triple pole at 2.5 rad/s
takes about a second, and a stop-and-go deck (1 m/s^2 for 3 s) was at 0.9 m/s^2 while a_hat read
0.27, so the vehicle fell behind and then overshot at touchdown (|v_h| 0.3 m/s). The broadcast
velocity itself says it sooner: ``a_dv``, the low-passed difference of successive new broadcast
velocities (the same tau as omega), stands in for a_hat horizontally below the blend speed, and
the low-passed difference of successive broadcast speeds is the along-track part above it (the
along-track share of a lagging a_dv would be the centripetal part's lag, not a speed change).
Without a broadcast (or after a gap longer than ``max_gap_s``, until two new velocities have
come) a_hat is used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.mathutil import Vec3, lowpass_gain, wrap_pi


@dataclass(frozen=True, slots=True)
class TurnConfig:
    tau_s: float = 0.4  # low-pass of the turn rate
    min_speed_m_s: float = 2.0
    full_speed_m_s: float = 4.0
    max_gap_s: float = 0.5  # a longer gap between broadcast velocities restarts the difference

    def __post_init__(self) -> None:
        if not self.tau_s >= 0.0:
            raise ValueError(f"tau_s must be >= 0 (got {self.tau_s})")
        if not 0.0 < self.min_speed_m_s < self.full_speed_m_s:
            raise ValueError(
                f"need 0 < min_speed_m_s < full_speed_m_s (got {self.min_speed_m_s}, {self.full_speed_m_s})"
            )
        if not self.max_gap_s > 0.0:
            raise ValueError(f"max_gap_s must be > 0 (got {self.max_gap_s})")


@dataclass(frozen=True, slots=True)
class TurnState:
    t_s: float  # time of the last new velocity
    v_h_m_s: tuple[float, float] | None  # the last new broadcast horizontal velocity
    omega_rad_s: float
    # the low-passed difference of successive broadcast velocities (NED, horizontal); None until two
    a_dv_h_m_s2: tuple[float, float] | None = None
    along_m_s2: float = 0.0  # the low-passed difference of successive broadcast speeds


TURN_START = TurnState(-math.inf, None, 0.0)


def turn_update(cfg: TurnConfig, st: TurnState, t_s: float, v_ned_m_s: Vec3 | None) -> TurnState:
    """Take the broadcast velocity of this step (repeated between GPS fixes: only a new value counts)."""
    if v_ned_m_s is None:
        return st
    v = (v_ned_m_s[0], v_ned_m_s[1])
    if v == st.v_h_m_s:
        return st
    dt = t_s - st.t_s
    if st.v_h_m_s is None or not 0.0 < dt <= cfg.max_gap_s:
        return TurnState(t_s, v, st.omega_rad_s, None, 0.0)
    pv = st.v_h_m_s
    k = lowpass_gain(dt, cfg.tau_s)
    dvx, dvy = (v[0] - pv[0]) / dt, (v[1] - pv[1]) / dt
    dspeed = (math.hypot(*v) - math.hypot(*pv)) / dt
    if st.a_dv_h_m_s2 is None:
        a_dv, along = (dvx, dvy), dspeed
    else:
        ox, oy = st.a_dv_h_m_s2
        a_dv, along = (ox + (dvx - ox) * k, oy + (dvy - oy) * k), st.along_m_s2 + (dspeed - st.along_m_s2) * k
    if math.hypot(*v) < 0.5 * cfg.min_speed_m_s or math.hypot(*pv) < 0.5 * cfg.min_speed_m_s:
        return TurnState(t_s, v, st.omega_rad_s, a_dv, along)
    raw = wrap_pi(math.atan2(v[1], v[0]) - math.atan2(pv[1], pv[0])) / dt
    omega = st.omega_rad_s + (raw - st.omega_rad_s) * k
    return TurnState(t_s, v, omega, a_dv, along)


def blend_acceleration(cfg: TurnConfig, st: TurnState, v_ned_m_s: Vec3, a_hat_r_ned_m_s2: Vec3) -> Vec3:
    """omega e3 x v + the along-track acceleration, blended by speed with the low-speed estimate
    (module docstring): a_dv where the broadcast flows, else the observer's a_hat."""
    ax, ay, az = a_hat_r_ned_m_s2
    vx, vy = v_ned_m_s[0], v_ned_m_s[1]
    speed = math.hypot(vx, vy)
    flowing = st.a_dv_h_m_s2 is not None
    if st.a_dv_h_m_s2 is not None:
        ax, ay = st.a_dv_h_m_s2
    w = _speed_weight(cfg, speed)
    if w == 0.0:
        return (ax, ay, az)
    ux, uy = vx / speed, vy / speed
    along = st.along_m_s2 if flowing else a_hat_r_ned_m_s2[0] * ux + a_hat_r_ned_m_s2[1] * uy
    om = st.omega_rad_s
    mx, my = -om * vy + along * ux, om * vx + along * uy
    return (ax + (mx - ax) * w, ay + (my - ay) * w, az)


def turn_rate(cfg: TurnConfig, st: TurnState, v_ned_m_s: Vec3) -> float:
    """omega weighted by the same speed blend as :func:`blend_acceleration`: 0 below
    ``min_speed_m_s`` (the broadcast heading is noise there), omega above ``full_speed_m_s``."""
    return st.omega_rad_s * _speed_weight(cfg, math.hypot(v_ned_m_s[0], v_ned_m_s[1]))


def _speed_weight(cfg: TurnConfig, speed_m_s: float) -> float:
    """The turn model's share by speed: 0 up to min_speed_m_s, 1 from full_speed_m_s, linear between."""
    if speed_m_s <= cfg.min_speed_m_s:
        return 0.0
    return min(1.0, (speed_m_s - cfg.min_speed_m_s) / (cfg.full_speed_m_s - cfg.min_speed_m_s))
