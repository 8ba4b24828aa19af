"""Intercept, not chase: the airframe's limits and the meeting point with a moving platform.

While searching on GPS the vehicle flies a collision course to where the platform will be, not to
where it is, then matches its velocity (issue 10.3). Pure functions over the platform's broadcast
position, velocity and acceleration (its acceleration from the observer (9)) and the airframe's
limits:

* drag: F_D = -(c_1 + c_2 |v|) v (the SITL's model; [companion.airframe] carries the coefficients
  the companion assumes);
* top speed in level flight: the horizontal thrust m g tan(theta_max) balances the drag,
  c_1 v + c_2 v^2 = m g tan(theta_max), so v_top = (-c_1 + sqrt(c_1^2 + 4 c_2 m g tan theta_max)) / (2 c_2);
  the tilt limit binds only while the thrust at that tilt, m g / cos(theta_max), is within
  thrust_to_weight m g (otherwise the thrust limit sets the tilt: cos(theta) = 1 / thrust_to_weight);
* the meeting point: the earliest tau with |p + v_R tau + a_R tau^2 / 2| <= v_c tau, where p =
  p_R - p_Q now and v_c = cruise_fraction v_top (the platform's acceleration is trusted over at
  most ``accel_horizon_s``, after which its velocity is held);
* the closing velocity: w + s u, with u the line of sight now and w = (p_R(tau) - p_R) / tau the
  platform's mean velocity until the meeting (constant bearing: flown at s = d / tau it meets the
  platform at tau); s is the largest closing speed keeping |w + s u| <= v_c, and no more than a
  braking profile sqrt(2 a_b d) allows, so the vehicle arrives with the platform's velocity.

Drag feed-forward (``drag_acceleration``): the flight controllers' target acceleration gets
+(c_1 + c_2 |v|) v / m, the acceleration the thrust must supply against the drag at the target's
velocity, which the paper's model (11) leaves to its adaptive disturbance estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.mathutil import Vec3
from missionfile import checks


@dataclass(frozen=True, slots=True)
class InterceptConfig:
    """[companion.intercept]: the airframe as the companion assumes it, and the intercept law."""

    enabled: bool = True
    thrust_to_weight: float = 2.0
    tilt_max_deg: float = 35.0
    drag_linear_n_per_m_s: float = 0.05
    drag_quadratic_n_per_m2_s2: float = 0.03
    drag_feedforward: bool = True
    cruise_fraction: float = 0.9  # of the top speed, kept for manoeuvre
    brake_accel_m_s2: float = 1.5  # the closing speed is at most sqrt(2 a d)
    min_range_m: float = 8.0  # closer than this (horizontally) the ordinary homing takes over (blend from 2x)
    cruise_height_m: float = (
        2.5  # the least height above the deck while intercepting (PX4's MIS_TAKEOFF_ALT default)
    )
    accel_horizon_s: float = 3.0  # the platform's acceleration is extrapolated at most this long
    max_lead_time_s: float = 60.0  # a meeting point later than this is not sought
    # the command leads the vehicle's own velocity by at most this much (the velocity loop then asks
    # for a bounded acceleration: a step of 13 m/s would saturate the tilt and overshoot it)
    max_velocity_lead_m_s: float = 2.0
    slew_accel_m_s2: float = 2.5  # the command changes at most this fast (no bang-bang tilt at the start)

    def __post_init__(self) -> None:
        if not self.thrust_to_weight > 1.0:
            raise ValueError(f"thrust_to_weight must be > 1 (got {self.thrust_to_weight})")
        checks.in_interval("tilt_max_deg", self.tilt_max_deg, 0.0, 90.0)
        checks.non_negative_fields(self, "drag_linear_n_per_m_s", "drag_quadratic_n_per_m2_s2")
        if not self.drag_linear_n_per_m_s + self.drag_quadratic_n_per_m2_s2 > 0.0:
            raise ValueError(
                "drag_linear_n_per_m_s + drag_quadratic_n_per_m2_s2 must be > 0 (no drag: no top speed)"
            )
        checks.in_interval("cruise_fraction", self.cruise_fraction, 0.0, 1.0, high_closed=True)
        checks.positive_fields(
            self,
            "brake_accel_m_s2",
            "min_range_m",
            "cruise_height_m",
            "max_lead_time_s",
            "max_velocity_lead_m_s",
            "slew_accel_m_s2",
        )
        checks.non_negative("accel_horizon_s", self.accel_horizon_s)


def usable_tilt_rad(cfg: InterceptConfig) -> float:
    """The tilt the airframe can hold level: the tilt limit, or acos(1 / thrust_to_weight) if smaller."""
    return min(math.radians(cfg.tilt_max_deg), math.acos(1.0 / cfg.thrust_to_weight))


def top_speed_m_s(cfg: InterceptConfig, mass_kg: float, gravity_m_s2: float = 9.8) -> float:
    """Level-flight top air speed: c_1 v + c_2 v^2 = m g tan(theta) (module docstring)."""
    f = mass_kg * gravity_m_s2 * math.tan(usable_tilt_rad(cfg))
    c1, c2 = cfg.drag_linear_n_per_m_s, cfg.drag_quadratic_n_per_m2_s2
    if c2 == 0.0:
        return f / c1
    return (-c1 + math.sqrt(c1 * c1 + 4.0 * c2 * f)) / (2.0 * c2)


def drag_acceleration(cfg: InterceptConfig, mass_kg: float, v_ned_m_s: Vec3) -> Vec3:
    """(c_1 + c_2 |v|) v / m: what the thrust must add to the target's acceleration against the drag."""
    if not cfg.drag_feedforward:
        return (0.0, 0.0, 0.0)
    vx, vy, vz = v_ned_m_s
    k = (
        cfg.drag_linear_n_per_m_s + cfg.drag_quadratic_n_per_m2_s2 * math.sqrt(vx * vx + vy * vy + vz * vz)
    ) / mass_kg
    return (k * vx, k * vy, k * vz)


def _platform_offset(
    v: tuple[float, float], a: tuple[float, float], tau: float, horizon: float
) -> tuple[float, float]:
    """Where the platform will be after tau relative to now: acceleration for at most ``horizon``."""
    ta = min(tau, horizon)
    return (
        v[0] * tau + a[0] * ta * (tau - 0.5 * ta),
        v[1] * tau + a[1] * ta * (tau - 0.5 * ta),
    )


def meeting_time_s(
    cfg: InterceptConfig,
    p_rel_h_m: tuple[float, float],
    v_r_h: tuple[float, float],
    a_r_h: tuple[float, float],
    speed_m_s: float,
) -> float | None:
    """The earliest tau in (0, max_lead_time_s] at which a vehicle flying at ``speed_m_s`` meets the
    platform (horizontal plane); None if it cannot within the horizon."""

    def gap(tau: float) -> float:
        dx, dy = _platform_offset(v_r_h, a_r_h, tau, cfg.accel_horizon_s)
        return math.hypot(p_rel_h_m[0] + dx, p_rel_h_m[1] + dy) - speed_m_s * tau

    if gap(0.0) <= 0.0:
        return 0.0
    # the first sign change on a grid, then bisection (gap may be non-monotonic under acceleration)
    n = 240
    step = cfg.max_lead_time_s / n
    lo, g_lo = 0.0, gap(0.0)
    for k in range(1, n + 1):
        hi = k * step
        g_hi = gap(hi)
        if g_hi <= 0.0:
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                if gap(mid) <= 0.0:
                    hi = mid
                else:
                    lo = mid
            return hi
        lo, g_lo = hi, g_hi
    del g_lo
    return None


@dataclass(frozen=True, slots=True)
class Intercept:
    """The closing command: total horizontal velocity to fly, the meeting point's time and range."""

    v_cmd_h_m_s: tuple[float, float]
    meet_in_s: float | None  # None: cannot be met at the cruise speed (the platform outruns it)
    range_m: float
    cruise_m_s: float


def intercept_velocity(
    cfg: InterceptConfig,
    mass_kg: float,
    p_rel_h_m: tuple[float, float],
    v_r_h: tuple[float, float],
    a_r_h: tuple[float, float],
) -> Intercept:
    """w + s u on a collision course to the predicted meeting point (module docstring); p_rel = p_R - p_Q."""
    v_c = cfg.cruise_fraction * top_speed_m_s(cfg, mass_kg)
    d = math.hypot(*p_rel_h_m)
    tau = meeting_time_s(cfg, p_rel_h_m, v_r_h, a_r_h, v_c)
    if tau is None or tau <= 0.0 or d <= 0.0:
        vx, vy = v_r_h
        n = math.hypot(vx, vy)
        if tau is None and n > v_c:  # outrun: follow at the cruise speed along its velocity
            vx, vy = vx * v_c / n, vy * v_c / n
        if tau is None and n <= v_c and d > 0.0:
            # cannot meet within the horizon although not faster: head at the cruise speed
            ux, uy = p_rel_h_m[0] / d, p_rel_h_m[1] / d
            return Intercept((v_c * ux, v_c * uy), None, d, v_c)
        return Intercept((vx, vy), tau, d, v_c)
    mx, my = _platform_offset(v_r_h, a_r_h, tau, cfg.accel_horizon_s)
    # flying w + s u with u the line of sight now and w the platform's mean velocity until the
    # meeting keeps the bearing constant: p_rel + m(tau) - (w + s u) tau = 0 at s = d / tau
    ux, uy = p_rel_h_m[0] / d, p_rel_h_m[1] / d
    wx, wy = mx / tau, my / tau
    wu = wx * ux + wy * uy
    disc = wu * wu - (wx * wx + wy * wy) + v_c * v_c
    s_max = -wu + math.sqrt(disc) if disc > 0.0 else 0.0
    s = min(s_max, math.sqrt(2.0 * cfg.brake_accel_m_s2 * d))
    return Intercept((wx + s * ux, wy + s * uy), tau, d, v_c)


def lead_limited(
    cfg: InterceptConfig, v_cmd_h_m_s: tuple[float, float], mu_h_m_s: tuple[float, float]
) -> tuple[float, float]:
    """The command moved toward the vehicle's velocity mu until |v_cmd - mu| <= max_velocity_lead_m_s."""
    dx, dy = v_cmd_h_m_s[0] - mu_h_m_s[0], v_cmd_h_m_s[1] - mu_h_m_s[1]
    n = math.hypot(dx, dy)
    if n <= cfg.max_velocity_lead_m_s:
        return v_cmd_h_m_s
    k = cfg.max_velocity_lead_m_s / n
    return (mu_h_m_s[0] + dx * k, mu_h_m_s[1] + dy * k)


def slewed(
    cfg: InterceptConfig, v_cmd_h_m_s: tuple[float, float], prev_h_m_s: tuple[float, float], dt_s: float
) -> tuple[float, float]:
    """The command moved from the previous one by at most slew_accel_m_s2 * dt."""
    dx, dy = v_cmd_h_m_s[0] - prev_h_m_s[0], v_cmd_h_m_s[1] - prev_h_m_s[1]
    n = math.hypot(dx, dy)
    step = cfg.slew_accel_m_s2 * dt_s
    if n <= step:
        return v_cmd_h_m_s
    return (prev_h_m_s[0] + dx * step / n, prev_h_m_s[1] + dy * step / n)
