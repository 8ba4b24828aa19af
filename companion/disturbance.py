"""A rate disturbance observer: what the autopilot's rate loop leaves of a torque disturbance, fed forward.

The companion closes its attitude loop (33)/(37) around the autopilot's body-rate loop, through
the link, so a disturbance torque (wind gusts, a periodic load, a slowly varying imbalance) is
answered only once it has turned into an attitude error, a round trip and a rate-loop lag later;
near the attitude loop's crossover the answer comes so late that it amplifies the wobble
(docs/GAINS.md, "px4-sih at 50 ms: a rate disturbance observer"). The same identified FOPDT
model the gain rule uses ([companion.inner_loop], (G1)) predicts what the measured body rate
would be without a disturbance; the difference is the rate disturbance the autopilot's loop
leaves, and subtracting it from the rate setpoint cancels it (a disturbance observer):

    u(t)      = alpha_hat(t) - clip(d_hat(t), +-max_rad_s)                      (G10)
    m(t)      : lag_s dm/dt + m = u(t - delay_s),  delay_s = rate_delay + 2 latency   (G11)
    d_hat(t)  : q_tau_s dd_hat/dt + d_hat = omega_measured(t) - m(t)            (G12)

alpha_hat is the controller's setpoint (35), u what is sent; t is the sample's autopilot time, so
a setpoint answered at sample time t reaches the autopilot one latency after the companion saw that
sample one latency late: the model's dead time is the rate loop's delay plus the round trip. With
the model exact, omega = G u + d and d_hat = Q d: the setpoint's response is untouched (what the
observer adds it also predicts) and the disturbance is left as (1 - G Q) d, small wherever the
delay is short against its period. Roll and pitch only: the yaw loop's 128 ms + 308 ms (docs/
GAINS.md) leaves little to gain at the frequencies that tilt the vehicle.

The flight core runs it with the paper controller in the air (not in TOUCHDOWN or LANDED, nor
while the autopilot reports the vehicle on the ground: the deck holds the rates whatever is
commanded, which the model would read as a disturbance), holds d_hat while the controller is at a
limit (at the tilt limit the rate loop's allocation saturates and is not the linear model), and
feeds it forward while the vehicle tracks the deck (HOMING, ORBIT, DESCENT; not in SEARCH's chase
at the tilt limit): companion/flight.py ``dob_stage``. Elsewhere the observer passes the setpoint
through and starts afresh next time.

Pure: :func:`dob_step` returns the new state and the setpoint to send.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.mathutil import Vec3


@dataclass(frozen=True, slots=True)
class DisturbanceConfig:
    """``[companion.disturbance]``: the rate disturbance observer (G10)-(G12)."""

    enabled: bool = True
    q_tau_s: float = 0.02  # (G12): the observer's low-pass, as the DSC filter kappa2 of (35)
    max_rad_s: float = 1.0  # (G10): |d_hat| per axis fed forward at most

    def __post_init__(self) -> None:
        if not (math.isfinite(self.q_tau_s) and 0.0 < self.q_tau_s <= 5.0):
            raise ValueError(f"q_tau_s must be in (0, 5] s (got {self.q_tau_s})")
        if not (math.isfinite(self.max_rad_s) and self.max_rad_s >= 0.0):
            raise ValueError(f"max_rad_s must be >= 0 (got {self.max_rad_s})")


@dataclass(frozen=True, slots=True)
class RateModel:
    """The model of (G11): dead time (the rate loop's delay plus the link's round trip) and lag (s).

    Set by ``schedule_gains`` (companion/flight.py) from [companion.inner_loop] and the link latency."""

    delay_s: float = 0.045
    lag_s: float = 0.048

    def __post_init__(self) -> None:
        if not (math.isfinite(self.delay_s) and 0.0 <= self.delay_s <= 10.0):
            raise ValueError(f"delay_s must be in [0, 10] s (got {self.delay_s})")
        if not (math.isfinite(self.lag_s) and 0.0 <= self.lag_s <= 10.0):
            raise ValueError(f"lag_s must be in [0, 10] s (got {self.lag_s})")


@dataclass(frozen=True, slots=True)
class DobState:
    """``history``: (t, p, q) of the setpoints sent, oldest first, back to one dead time ago;
    ``model``: m of (G11); ``d_hat``: (G12). ``history`` empty: not started (the next step starts it)."""

    history: tuple[tuple[float, float, float], ...] = ()
    model: tuple[float, float] = (0.0, 0.0)
    d_hat: tuple[float, float] = (0.0, 0.0)
    t_s: float = -math.inf


DOB_IDLE = DobState()


def delayed_setpoint(history: tuple[tuple[float, float, float], ...], t_s: float) -> tuple[float, float]:
    """The setpoint in force at ``t_s`` (zero-order hold): the last one sent at or before it, else
    the oldest one."""
    p, q = history[0][1], history[0][2]
    for tk, pk, qk in history:
        if tk > t_s:
            break
        p, q = pk, qk
    return p, q


def _trim(
    history: tuple[tuple[float, float, float], ...], t_old_s: float
) -> tuple[tuple[float, float, float], ...]:
    """Drop the entries no longer needed: keep the last one at or before ``t_old_s`` and all later."""
    k = 0
    while k + 1 < len(history) and history[k + 1][0] <= t_old_s:
        k += 1
    return history[k:]


def _clip(x: float, lim: float) -> float:
    return -lim if x < -lim else lim if x > lim else x


def dob_step(
    cfg: DisturbanceConfig,
    model: RateModel,
    st: DobState,
    t_s: float,
    airborne: bool,
    setpoint_frd_rad_s: Vec3,
    rate_frd_rad_s: Vec3,
    hold: bool = False,
    feed: bool = True,
) -> tuple[DobState, Vec3]:
    """One sample (G10)-(G12): the new state and the setpoint to send. ``hold``: d_hat kept as it is
    (the model (G11) advances), while the controller is at a limit. ``feed`` False: d_hat estimated
    but not fed forward (the setpoint is sent as it is, and the model sees it so).

    Not ``airborne`` or disabled: the setpoint as it is, the observer idle. Starting (or after a
    stop): the model is set to the measured rate and the history to it, so d_hat starts at 0. A
    repeated or earlier ``t_s`` advances nothing."""
    if not cfg.enabled or not airborne:
        return DOB_IDLE, setpoint_frd_rad_s
    w0, w1 = rate_frd_rad_s[0], rate_frd_rad_s[1]
    if not st.history:
        m0, m1, d0, d1 = w0, w1, 0.0, 0.0
        hist: tuple[tuple[float, float, float], ...] = ((t_s, w0, w1),)
    else:
        dt = t_s - st.t_s
        m0, m1 = st.model
        d0, d1 = st.d_hat
        hist = st.history
        if dt > 0.0:
            u0, u1 = delayed_setpoint(hist, t_s - model.delay_s)
            gm = 1.0 - math.exp(-dt / model.lag_s) if model.lag_s > 0.0 else 1.0
            m0, m1 = m0 + (u0 - m0) * gm, m1 + (u1 - m1) * gm  # (G11)
            gq = 0.0 if hold else 1.0 - math.exp(-dt / cfg.q_tau_s)
            d0, d1 = d0 + ((w0 - m0) - d0) * gq, d1 + ((w1 - m1) - d1) * gq  # (G12)
    lim = cfg.max_rad_s if feed else 0.0
    out = (
        setpoint_frd_rad_s[0] - _clip(d0, lim),
        setpoint_frd_rad_s[1] - _clip(d1, lim),
        setpoint_frd_rad_s[2],
    )  # (G10)
    if t_s > st.t_s or not st.history:
        hist = _trim((*hist, (t_s, out[0], out[1])), t_s - model.delay_s)
    return DobState(hist, (m0, m1), (d0, d1), max(t_s, st.t_s)), out
