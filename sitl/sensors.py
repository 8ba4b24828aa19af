"""Sensor models with the paper's noise (Section IV, ``[sensors]``): pure (truth, rng, cfg) -> sample.

Every function takes the true quantity, a ``numpy.random.Generator`` owned and seeded by the
caller (so a run is reproducible) and the :class:`~sitl.config.SensorConfig`; noise is white
Gaussian with the configured 1-sigma.  Rates are the caller's business (the config carries
``gps_rate_hz``; docs/PAPER-MAP.md D28 suggests GPS 10 Hz, AHRS 200 Hz, gyro 500 Hz, altimeter 20 Hz).

- :func:`gps`: NED position (m) and velocity (m/s); the caller converts to geodetic (pymap3d).
- :func:`attitude`: roll/pitch/yaw with AHRS noise (roll/pitch sigma, yaw sigma), and its q.
- :func:`gyro`: body rates FRD + noise.
- :func:`accelerometer`: specific force in FRD, R^T (a - g e3), + noise (HIGHRES_IMU).
- :func:`rangefinder`: distance along body +z (down) from the CoG to the first surface: the
  platform box (top or side, exact ray/box slab test) or the ground; valid only within
  [range_min_m, range_max_m]; the measured value is clamped to that interval.  This is the
  *slant* range; the paper's h in (5)/(6) is the vertical relative altitude, roughly
  range * cos(phi) cos(theta) over flat ground (docs/PAPER-MAP.md D16): the consumer converts.
- :func:`baro`: altitude AMSL = origin_alt - z + noise.

Faults (``[sensors]`` fault keys, :class:`~sitl.config.SensorConfig`):

- :func:`in_outage`: whether sim time ``t_s`` is inside one of the outage windows (GPS dropouts).
- :func:`glitch_range`: a rangefinder reading replaced, at ``range_glitch_probability``, by a
  spike, a zero or a max-range reading (:class:`~sitl.config.RangeGlitch`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.config import RangeGlitch, SensorConfig
from sitl.dynamics import Quat, Vec3, euler_from_quat, quat_from_euler, rotation_ned_from_frd
from sitl.platform import PlatformState
from sitl.world import Surface, World, deck_top_z_m


@dataclass(frozen=True, slots=True)
class GpsSample:
    p_ned_m: Vec3
    v_ned_m_s: Vec3


@dataclass(frozen=True, slots=True)
class AttitudeSample:
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    q: Quat  # the noisy attitude as a quaternion (w, x, y, z), body FRD -> NED


@dataclass(frozen=True, slots=True)
class RangeSample:
    """A downward range reading; ``valid`` False when the truth is outside [min, max]."""

    distance_m: float
    valid: bool
    surface: Surface | None  # what the ray hit (None: nothing within reach)
    true_distance_m: float  # inf when nothing is hit
    glitch: RangeGlitch | None = None  # the reading is this glitch, not a measurement


def _noise3(rng: np.random.Generator, sigma: float) -> tuple[float, float, float]:
    n = rng.normal(0.0, sigma, 3) if sigma > 0.0 else (0.0, 0.0, 0.0)
    return (float(n[0]), float(n[1]), float(n[2]))


def gps(p_ned_m: Vec3, v_ned_m_s: Vec3, rng: np.random.Generator, cfg: SensorConfig) -> GpsSample:
    """GPS fix (Emlid RTK in the paper): sigma 0.02 m per axis, 0.02 m/s per axis."""
    dp = _noise3(rng, cfg.gps_sigma_m)
    dv = _noise3(rng, cfg.gps_velocity_sigma_m_s)
    return GpsSample(
        p_ned_m=(p_ned_m[0] + dp[0], p_ned_m[1] + dp[1], p_ned_m[2] + dp[2]),
        v_ned_m_s=(v_ned_m_s[0] + dv[0], v_ned_m_s[1] + dv[1], v_ned_m_s[2] + dv[2]),
    )


def attitude(q: Quat, rng: np.random.Generator, cfg: SensorConfig) -> AttitudeSample:
    """AHRS attitude: ZYX Euler angles + noise (0.03 deg roll/pitch, 0.1 deg yaw in the paper)."""
    roll, pitch, yaw = euler_from_quat(q)
    n = rng.normal(0.0, 1.0, 3)
    roll += cfg.roll_pitch_sigma_rad * float(n[0])
    pitch += cfg.roll_pitch_sigma_rad * float(n[1])
    yaw = math.remainder(yaw + cfg.yaw_sigma_rad * float(n[2]), 2.0 * math.pi)
    return AttitudeSample(roll, pitch, yaw, quat_from_euler(roll, pitch, yaw))


def gyro(rate_frd_rad_s: Vec3, rng: np.random.Generator, cfg: SensorConfig) -> Vec3:
    """Body rates FRD (rad/s) + white noise of ``gyro_sigma_rad_s``."""
    d = _noise3(rng, cfg.gyro_sigma_rad_s)
    return (rate_frd_rad_s[0] + d[0], rate_frd_rad_s[1] + d[1], rate_frd_rad_s[2] + d[2])


def specific_force_frd(a_ned_m_s2: Vec3, q: Quat, gravity_m_s2: float) -> Vec3:
    """What an ideal accelerometer reads: R^T (a - g e3); at rest level it is (0, 0, -g)."""
    r = rotation_ned_from_frd(q)
    f = (a_ned_m_s2[0], a_ned_m_s2[1], a_ned_m_s2[2] - gravity_m_s2)
    return (
        r[0][0] * f[0] + r[1][0] * f[1] + r[2][0] * f[2],
        r[0][1] * f[0] + r[1][1] * f[1] + r[2][1] * f[2],
        r[0][2] * f[0] + r[1][2] * f[1] + r[2][2] * f[2],
    )


def accelerometer(
    a_ned_m_s2: Vec3, q: Quat, gravity_m_s2: float, rng: np.random.Generator, cfg: SensorConfig
) -> Vec3:
    """Specific force FRD (m/s^2) + white noise of ``accel_sigma_m_s2`` (HIGHRES_IMU x/y/zacc)."""
    f = specific_force_frd(a_ned_m_s2, q, gravity_m_s2)
    d = _noise3(rng, cfg.accel_sigma_m_s2)
    return (f[0] + d[0], f[1] + d[1], f[2] + d[2])


def baro(p_ned_m: Vec3, origin_alt_amsl_m: float, rng: np.random.Generator, cfg: SensorConfig) -> float:
    """Barometric altitude AMSL (m): origin altitude minus NED z, + noise of ``baro_sigma_m``."""
    return origin_alt_amsl_m - p_ned_m[2] + cfg.baro_sigma_m * float(rng.normal())


def true_range(world: World, p_ned_m: Vec3, q: Quat, plat: PlatformState) -> tuple[float, Surface | None]:
    """Exact distance along body +z from the CoG to the platform box or the ground (inf: none)."""
    r = rotation_ned_from_frd(q)
    d = (r[0][2], r[1][2], r[2][2])  # body z in NED
    ground_z = world.cfg.world.ground_z_m
    best, surface = math.inf, None
    if d[2] > 1e-12:
        t_ground = (ground_z - p_ned_m[2]) / d[2]
        if t_ground >= 0.0:
            best, surface = t_ground, Surface.GROUND
    # slab test in the deck frame: x along the heading, y right, z down; box [top, ground]
    c, s = math.cos(plat.yaw_rad), math.sin(plat.yaw_rad)
    ox, oy = p_ned_m[0] - plat.p_ned_m[0], p_ned_m[1] - plat.p_ned_m[1]
    o = (c * ox + s * oy, -s * ox + c * oy, p_ned_m[2])
    dd = (c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2])
    half_l, half_w = 0.5 * world.cfg.platform.deck_length_m, 0.5 * world.cfg.platform.deck_width_m
    lo = (-half_l, -half_w, deck_top_z_m(world, plat))
    hi = (half_l, half_w, ground_z)
    t_in, t_out = -math.inf, math.inf
    for k in range(3):
        if abs(dd[k]) < 1e-12:
            if not lo[k] <= o[k] <= hi[k]:
                return best, surface
            continue
        t1, t2 = (lo[k] - o[k]) / dd[k], (hi[k] - o[k]) / dd[k]
        if t1 > t2:
            t1, t2 = t2, t1
        t_in, t_out = max(t_in, t1), min(t_out, t2)
    if t_in <= t_out and t_out >= 0.0:
        t_hit = max(t_in, 0.0)
        if t_hit < best:
            best, surface = t_hit, Surface.DECK
    return best, surface


def rangefinder(
    world: World, p_ned_m: Vec3, q: Quat, plat: PlatformState, rng: np.random.Generator, cfg: SensorConfig
) -> RangeSample:
    """Downward rangefinder: slant range + noise (sigma_h = 0.09 m in the paper), range-limited."""
    true_m, surface = true_range(world, p_ned_m, q, plat)
    noise = cfg.range_sigma_m * float(rng.normal())
    valid = cfg.range_min_m <= true_m <= cfg.range_max_m
    measured = min(max(true_m + noise, cfg.range_min_m), cfg.range_max_m) if valid else cfg.range_max_m
    return RangeSample(distance_m=measured, valid=valid, surface=surface, true_distance_m=true_m)


def in_outage(windows: tuple[tuple[float, float], ...], t_s: float) -> bool:
    """True when ``start_s <= t_s < end_s`` for one of ``windows``."""
    return any(start_s <= t_s < end_s for start_s, end_s in windows)


def glitch_range(sample: RangeSample, rng: np.random.Generator, cfg: SensorConfig) -> RangeSample:
    """``sample``, or with probability ``range_glitch_probability`` a glitch in its place.

    The kind is drawn uniformly from ``range_glitch_kinds``; the glitch is reported as a valid
    reading (the sensor does not know): SPIKE uniform in [range_min_m, range_max_m], ZERO 0 m,
    MAX range_max_m.  Draws from ``rng`` only when the probability is > 0 (three draws per
    reading then, glitch or not, so the stream's use does not depend on the outcomes).
    """
    p = cfg.range_glitch_probability
    if p <= 0.0:
        return sample
    u, v, w = rng.random(3)
    if u >= p:
        return sample
    kinds = cfg.range_glitch_kinds
    kind = kinds[min(int(v * len(kinds)), len(kinds) - 1)]
    if kind is RangeGlitch.SPIKE:
        distance_m = cfg.range_min_m + w * (cfg.range_max_m - cfg.range_min_m)
    elif kind is RangeGlitch.ZERO:
        distance_m = 0.0
    else:
        distance_m = cfg.range_max_m
    return RangeSample(distance_m, True, sample.surface, sample.true_distance_m, kind)
