"""The moving platform: closed-form trajectories of its reference point and the authorisation chi.

The reference point p_R is the deck top centre (docs/CONTRACTS.md).  Every trajectory is a
pure function of sim time with exact position, velocity and acceleration:

- ``paper``: p_R(t) = [0.5 t, 2 sin 0.2t + 2 cos 0.2t, 0] (Section IV; docs/PAPER-MAP.md, section 2).  This
  is the paper's formula verbatim, so p_R(0) = [0, 2, 0] (``start_ned_m`` is not used).
- ``line``: p_R = start + V t [cos psi0, sin psi0, 0].
- ``turn``: psi = psi0 + r t, p_R = start + (V/r) [sin psi - sin psi0, cos psi0 - cos psi, 0]
  (a circle of radius V/r; r > 0 turns clockwise seen from above, i.e. to the right).
- ``stop_and_go``: along psi0, repeating: cosine ramp 0 -> V (duration T_r = pi V / (2 a_max),
  so the peak acceleration is a_max), cruise for move_s, cosine ramp V -> 0, stand for stop_s.
- ``segments``: (duration_s, speed_m_s, yaw_rate_rad_s) pieces, each integrated exactly as a
  line or an arc from where the previous one ended; the speed may jump between segments.
  The platform stands still (yaw held) after the last one.
- ``accelerate``: at rest at start until t_0 = accel_start_s, then along psi0 with
  s(t) = a (t - t_0)^2 / 2 up to the speed V (reached at t_0 + V/a), then s grows at V.
- ``figure8``: the lemniscate of Gerono, in the frame of psi0 about start:
  [x, y] = [A sin wt, (A/2) sin 2wt], A = figure8_length_m / 2, w = V / (sqrt(2) A), so the
  top speed |v(0)| = sqrt(2) A w = V (at the crossing), A w = V / sqrt(2) at the tips, 0.47 V
  at the slowest (between them).

Yaw is the heading of the velocity (held while stopped).  For ``segments`` the yaw integrates
the segment's yaw rate, so a zero-speed segment with a yaw rate turns the platform in place.
"""

from __future__ import annotations

import bisect
import functools
import math
from dataclasses import dataclass

from sitl.config import PlatformConfig, Trajectory, Vec3


@dataclass(frozen=True, slots=True)
class PlatformState:
    """Deck top centre: position, velocity, acceleration (NED) and heading."""

    p_ned_m: Vec3
    v_ned_m_s: Vec3
    a_ned_m_s2: Vec3
    yaw_rad: float
    yaw_rate_rad_s: float


_SETTERS = tuple(
    getattr(PlatformState, name).__set__
    for name in ("p_ned_m", "v_ned_m_s", "a_ned_m_s2", "yaw_rad", "yaw_rate_rad_s")
)


def _new(p: Vec3, v: Vec3, a: Vec3, yaw: float, yaw_rate: float) -> PlatformState:
    """``PlatformState(...)`` without the frozen ``__init__`` (same object, half the time; the
    SITL evaluates the platform at every 1 kHz physics step)."""
    obj = object.__new__(PlatformState)
    s_p, s_v, s_a, s_y, s_r = _SETTERS
    s_p(obj, p)
    s_v(obj, v)
    s_a(obj, a)
    s_y(obj, yaw)
    s_r(obj, yaw_rate)
    return obj


def platform_state(cfg: PlatformConfig, t_s: float) -> PlatformState:
    """The platform's state at sim time ``t_s`` (exact closed forms, see the module docstring)."""
    kind = cfg.trajectory
    if kind is Trajectory.PAPER:
        return _paper(t_s)
    psi0 = math.radians(cfg.heading_deg)
    if kind is Trajectory.LINE:
        return _arc(cfg.start_ned_m, psi0, cfg.speed_m_s, 0.0, t_s)
    if kind is Trajectory.TURN:
        return _arc(cfg.start_ned_m, psi0, cfg.speed_m_s, cfg.yaw_rate_rad_s, t_s)
    if kind is Trajectory.STOP_AND_GO:
        return _stop_and_go(cfg, psi0, t_s)
    if kind is Trajectory.ACCELERATE:
        return _accelerate(cfg, psi0, t_s)
    if kind is Trajectory.FIGURE8:
        return _figure8(cfg, psi0, t_s)
    return _segments(cfg, psi0, t_s)


def auth_at(cfg: PlatformConfig, t_s: float) -> bool:
    """Landing authorisation chi at ``t_s``: the last schedule entry at or before t (0 before any)."""
    chi = 0
    for t_i, chi_i in cfg.auth_schedule:
        if t_i <= t_s:
            chi = chi_i
        else:
            break
    return chi == 1


# ------------------------------------------------------------------------------ forms
def _paper(t_s: float) -> PlatformState:
    s, c = math.sin(0.2 * t_s), math.cos(0.2 * t_s)
    vx, vy = 0.5, 0.4 * (c - s)
    ax, ay = 0.0, -0.08 * (s + c)
    return _new(
        (0.5 * t_s, 2.0 * (s + c), 0.0),
        (vx, vy, 0.0),
        (ax, ay, 0.0),
        math.atan2(vy, vx),
        vx * ay / (vx * vx + vy * vy),
    )


def _arc(p0: Vec3, psi0: float, speed: float, rate: float, elapsed_s: float) -> PlatformState:
    """Constant speed and yaw rate from (p0, psi0) for elapsed_s seconds (a line when rate == 0)."""
    psi = psi0 + rate * elapsed_s
    c, s = math.cos(psi), math.sin(psi)
    if rate == 0.0:
        dx, dy = speed * elapsed_s * c, speed * elapsed_s * s
    else:
        k = speed / rate
        dx, dy = k * (s - math.sin(psi0)), k * (math.cos(psi0) - c)
    return _new(
        (p0[0] + dx, p0[1] + dy, p0[2]),
        (speed * c, speed * s, 0.0),
        (-speed * rate * s, speed * rate * c, 0.0),
        psi,
        rate,
    )


def _stop_and_go(cfg: PlatformConfig, psi: float, t_s: float) -> PlatformState:
    v_max, move, stop = cfg.speed_m_s, cfg.move_s, cfg.stop_s
    p0 = cfg.start_ned_m
    if v_max == 0.0 or t_s <= 0.0:
        dist, speed, acc = 0.0, 0.0, 0.0  # at rest at the start (and before t_s = 0)
    else:
        t_r = math.pi * v_max / (2.0 * cfg.accel_max_m_s2)
        period = 2.0 * t_r + move + stop
        n_cycles, tau = divmod(t_s, period)
        dist = n_cycles * v_max * (t_r + move)
        w = math.pi / t_r
        if tau < t_r:
            speed = 0.5 * v_max * (1.0 - math.cos(w * tau))
            dist += 0.5 * v_max * (tau - math.sin(w * tau) / w)
            acc = 0.5 * v_max * w * math.sin(w * tau)
        elif tau < t_r + move:
            speed, acc = v_max, 0.0
            dist += v_max * (0.5 * t_r + tau - t_r)
        elif tau < 2.0 * t_r + move:
            u = tau - t_r - move
            speed = 0.5 * v_max * (1.0 + math.cos(w * u))
            dist += v_max * (0.5 * t_r + move) + 0.5 * v_max * (u + math.sin(w * u) / w)
            acc = -0.5 * v_max * w * math.sin(w * u)
        else:
            speed, acc = 0.0, 0.0
            dist += v_max * (t_r + move)
    c, s = math.cos(psi), math.sin(psi)
    return PlatformState(
        p_ned_m=(p0[0] + dist * c, p0[1] + dist * s, p0[2]),
        v_ned_m_s=(speed * c, speed * s, 0.0),
        a_ned_m_s2=(acc * c, acc * s, 0.0),
        yaw_rad=psi,
        yaw_rate_rad_s=0.0,
    )


@functools.lru_cache(maxsize=32)
def _segment_starts(
    segments: tuple[tuple[float, float, float], ...], p0: Vec3, psi0: float
) -> tuple[tuple[float, ...], tuple[tuple[Vec3, float], ...]]:
    """Start time and (position, yaw) of each segment, and the final rest pose as a last entry."""
    times = [0.0]
    poses = [(p0, psi0)]
    t = 0.0
    p, psi = p0, psi0
    for duration, speed, rate in segments:
        end = _arc(p, psi, speed, rate, duration)
        t += duration
        p, psi = end.p_ned_m, end.yaw_rad
        times.append(t)
        poses.append((p, psi))
    return tuple(times), tuple(poses)


def _segments(cfg: PlatformConfig, psi0: float, t_s: float) -> PlatformState:
    times, poses = _segment_starts(cfg.segments, cfg.start_ned_m, psi0)
    if t_s <= 0.0:
        p, psi = poses[0]
        return PlatformState(p, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), psi, 0.0)
    i = bisect.bisect_right(times, t_s) - 1
    if i >= len(cfg.segments):
        p, psi = poses[-1]
        return PlatformState(p, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), psi, 0.0)
    _, speed, rate = cfg.segments[i]
    p, psi = poses[i]
    return _arc(p, psi, speed, rate, t_s - times[i])


def _accelerate(cfg: PlatformConfig, psi: float, t_s: float) -> PlatformState:
    v_max, acc_max, p0 = cfg.speed_m_s, cfg.accel_max_m_s2, cfg.start_ned_m
    tau = t_s - cfg.accel_start_s
    t_ramp = v_max / acc_max
    if tau <= 0.0:
        dist, speed, acc = 0.0, 0.0, 0.0
    elif tau < t_ramp:
        dist, speed, acc = 0.5 * acc_max * tau * tau, acc_max * tau, acc_max
    else:
        dist, speed, acc = 0.5 * v_max * t_ramp + v_max * (tau - t_ramp), v_max, 0.0
    c, s = math.cos(psi), math.sin(psi)
    return PlatformState(
        p_ned_m=(p0[0] + dist * c, p0[1] + dist * s, p0[2]),
        v_ned_m_s=(speed * c, speed * s, 0.0),
        a_ned_m_s2=(acc * c, acc * s, 0.0),
        yaw_rad=psi,
        yaw_rate_rad_s=0.0,
    )


def _figure8(cfg: PlatformConfig, psi0: float, t_s: float) -> PlatformState:
    big_a = 0.5 * cfg.figure8_length_m
    w = cfg.speed_m_s / (math.sqrt(2.0) * big_a)
    s1, c1 = math.sin(w * t_s), math.cos(w * t_s)
    s2, c2 = math.sin(2.0 * w * t_s), math.cos(2.0 * w * t_s)
    x, y = big_a * s1, 0.5 * big_a * s2  # in the heading's frame
    vx, vy = big_a * w * c1, big_a * w * c2
    ax, ay = -big_a * w * w * s1, -2.0 * big_a * w * w * s2
    c, s = math.cos(psi0), math.sin(psi0)
    p0 = cfg.start_ned_m
    v = (c * vx - s * vy, s * vx + c * vy, 0.0)
    a = (c * ax - s * ay, s * ax + c * ay, 0.0)
    s2v = vx * vx + vy * vy  # never 0: |v| >= A w
    return PlatformState(
        p_ned_m=(p0[0] + c * x - s * y, p0[1] + s * x + c * y, p0[2]),
        v_ned_m_s=v,
        a_ned_m_s2=a,
        yaw_rad=math.atan2(v[1], v[0]),
        yaw_rate_rad_s=(vx * ay - vy * ax) / s2v,
    )
