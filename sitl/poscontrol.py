"""PX4-like internal position control for the autopilot's own modes, and a land detector.

Serves TAKEOFF (climb to the target at the takeoff speed, the climb-rate limit ramped up from
the ground over MPC_TKO_RAMP_T as PX4's TakeoffHandling does; the autopilot ends it within
NAV_MC_ALT_RAD of the target altitude, still climbing, and holds the target), HOLD / POSCTL (hold the target)
and LAND (hold x, y and descend at the landing speed until the land detector fires), as
PX4's multicopter position and attitude controllers do (parameter names in the comments):

1. position P -> velocity setpoint, limited (MPC_XY_P, MPC_Z_P, MPC_XY_VEL_MAX,
   MPC_Z_VEL_MAX_UP/DN, MPC_TKO_SPEED, MPC_LAND_SPEED with MPC_LAND_ALT1/2 when the distance
   to the ground is known);
2. velocity PID -> acceleration setpoint (MPC_XY_VEL_P/I/D_ACC, MPC_Z_VEL_P/I/D_ACC), the
   integrator clamped and frozen in the saturated direction of the thrust;
3. thrust vector F = m (a_sp - g e3) with the tilt limit applied to its horizontal part first
   (vertical priority, MPC_TILTMAX_AIR) and the magnitude within [MPC_THR_MIN, MPC_THR_MAX];
4. attitude setpoint from the thrust direction and the yaw setpoint (PX4 bodyzToAttitude);
5. tilt-prioritised attitude control (PX4 AttitudeControl: reduced attitude first, yaw
   weighted by MC_YAW_P / MC_ROLL_P) -> body-rate setpoint (MC_ROLL_P, MC_PITCH_P, MC_YAW_P,
   MC_*RATE_MAX) and the normalised collective thrust |F| / T_max.

Everything is pure: ``update(cfg, params, estimate, setpoint, state, dt_s) -> (state,
rate_frd_rad_s, thrust_norm)``; :func:`detect_landed` is the land detector (low thrust and no
vertical motion for ``land_detect_s``) the autopilot uses for auto-disarm.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from sitl.dynamics import DynamicsParams, Quat, Vec3

_ZERO3: Vec3 = (0.0, 0.0, 0.0)
_G = 9.80665  # PX4's CONSTANTS_ONE_G (the takeoff ramp's start value)


class PosMode(enum.Enum):
    TAKEOFF = "takeoff"
    HOLD = "hold"
    POSCTL = "posctl"  # position hold without sticks: the same as HOLD
    LAND = "land"


@dataclass(frozen=True, slots=True)
class PosControlConfig:
    """Gains and limits (PX4 defaults where they fit this airframe)."""

    xy_p: float = 0.95  # MPC_XY_P, 1/s
    z_p: float = 1.0  # MPC_Z_P, 1/s
    xy_vel_p: float = 1.8  # MPC_XY_VEL_P_ACC, 1/s
    xy_vel_i: float = 0.4  # MPC_XY_VEL_I_ACC, 1/s^2
    xy_vel_d: float = 0.2  # MPC_XY_VEL_D_ACC, -
    z_vel_p: float = 4.0  # MPC_Z_VEL_P_ACC, 1/s
    z_vel_i: float = 2.0  # MPC_Z_VEL_I_ACC, 1/s^2
    z_vel_d: float = 0.0  # MPC_Z_VEL_D_ACC, -
    xy_vel_max_m_s: float = 5.0  # MPC_XY_VEL_MAX (PX4: 12)
    z_vel_max_up_m_s: float = 3.0  # MPC_Z_VEL_MAX_UP
    z_vel_max_dn_m_s: float = 1.5  # MPC_Z_VEL_MAX_DN
    takeoff_speed_m_s: float = 1.5  # MPC_TKO_SPEED
    takeoff_ramp_s: float = 3.0  # MPC_TKO_RAMP_T: the climb-rate limit ramps up over this time
    land_speed_m_s: float = 0.7  # MPC_LAND_SPEED
    land_alt1_m: float = 10.0  # MPC_LAND_ALT1: above it LAND descends at z_vel_max_dn
    land_alt2_m: float = 5.0  # MPC_LAND_ALT2: below it LAND descends at land_speed
    tilt_max_deg: float = 35.0  # MPC_TILTMAX_AIR (PX4: 45)
    thrust_min_norm: float = 0.05  # MPC_THR_MIN
    thrust_max_norm: float = 1.0  # MPC_THR_MAX
    vel_i_limit_m_s2: float = 3.0  # bound of each axis' integral acceleration
    roll_p: float = 6.5  # MC_ROLL_P, 1/s
    pitch_p: float = 6.5  # MC_PITCH_P, 1/s
    yaw_p: float = 2.8  # MC_YAW_P, 1/s
    rate_max_rad_s: Vec3 = (3.84, 3.84, 3.49)  # MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX
    land_detect_s: float = 1.0  # land detector: time of low thrust and no vertical motion
    land_vz_max_m_s: float = 0.25  # LNDMC_Z_VEL_MAX
    land_thrust_frac: float = 0.6  # "low thrust": below this fraction of the hover thrust

    def __post_init__(self) -> None:
        for name in (
            "xy_p", "z_p", "xy_vel_p", "z_vel_p", "xy_vel_max_m_s", "z_vel_max_up_m_s", "z_vel_max_dn_m_s",
            "takeoff_speed_m_s", "takeoff_ramp_s", "land_speed_m_s", "roll_p", "pitch_p", "yaw_p", "land_detect_s",
            "land_vz_max_m_s", "land_thrust_frac", "thrust_max_norm",
        ):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be > 0 and finite (got {v!r})")
        for name in ("xy_vel_i", "xy_vel_d", "z_vel_i", "z_vel_d", "thrust_min_norm", "vel_i_limit_m_s2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be >= 0 and finite (got {v!r})")
        if not 0.0 < self.tilt_max_deg < 90.0:
            raise ValueError(f"tilt_max_deg must be in (0, 90) (got {self.tilt_max_deg})")
        if not self.thrust_min_norm < self.thrust_max_norm <= 1.0:
            raise ValueError("need thrust_min_norm < thrust_max_norm <= 1")
        if not self.land_alt2_m <= self.land_alt1_m:
            raise ValueError("land_alt2_m must be <= land_alt1_m")


@dataclass(frozen=True, slots=True)
class Estimate:
    """What the position controller knows of the vehicle (NED, FRD)."""

    p_ned_m: Vec3
    v_ned_m_s: Vec3
    q: Quat
    dist_bottom_m: float | None = None  # distance to the ground when known (rangefinder)


@dataclass(frozen=True, slots=True)
class PositionSetpoint:
    mode: PosMode
    target_ned_m: Vec3
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class PosControlState:
    vel_integral_m_s2: Vec3 = _ZERO3  # integral acceleration (already multiplied by the I gain)
    prev_v_ned_m_s: Vec3 | None = None
    thrust_saturation: float = 0.0  # > 0: thrust at its maximum, < 0: at its minimum (last tick)
    takeoff_ramp_progress: float = 1.0  # 0 -> 1 over MPC_TKO_RAMP_T from a takeoff off the ground


def takeoff_from_ground() -> PosControlState:
    """The state at the start of a takeoff from the ground: the MPC_TKO_RAMP_T ramp ahead."""
    return PosControlState(takeoff_ramp_progress=0.0)


def takeoff_speed_limit(cfg: PosControlConfig, progress: float) -> float:
    """PX4 TakeoffHandling::updateRamp: the upward speed limit (m/s, up positive) ramps linearly
    from -g / MPC_Z_VEL_P_ACC (a descent demand that asks for zero thrust: the motors spin up
    without a jump) to MPC_TKO_SPEED over MPC_TKO_RAMP_T."""
    if progress >= 1.0:
        return cfg.takeoff_speed_m_s
    start = -_G / cfg.z_vel_p
    return start + progress * (cfg.takeoff_speed_m_s - start)


@dataclass(frozen=True, slots=True)
class LandDetectorState:
    low_since_s: float = 0.0  # how long the landed conditions have held
    landed: bool = False


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


def _qmul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _qconj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def _body_z(q: Quat) -> Vec3:
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def _quat_from_rotation(r: tuple[Vec3, Vec3, Vec3]) -> Quat:
    """Rotation matrix (rows) -> unit quaternion (Shepperd's method)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = r
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def attitude_from_body_z(body_z_ned: Vec3, yaw_rad: float) -> Quat:
    """PX4 bodyzToAttitude: the attitude whose body z is ``body_z_ned`` with heading ``yaw_rad``."""
    zx, zy, zz = body_z_ned
    yc = (-math.sin(yaw_rad), math.cos(yaw_rad), 0.0)
    # body x = y_C x body z
    bx = (yc[1] * zz - yc[2] * zy, yc[2] * zx - yc[0] * zz, yc[0] * zy - yc[1] * zx)
    n = math.sqrt(bx[0] ** 2 + bx[1] ** 2 + bx[2] ** 2)
    if n < 1e-9:  # body z horizontal along the heading: any x orthogonal to it
        bx = (0.0, 0.0, 1.0) if abs(zz) < 0.9 else (1.0, 0.0, 0.0)
    else:
        bx = (bx[0] / n, bx[1] / n, bx[2] / n)
    by = (zy * bx[2] - zz * bx[1], zz * bx[0] - zx * bx[2], zx * bx[1] - zy * bx[0])
    return _quat_from_rotation(((bx[0], by[0], zx), (bx[1], by[1], zy), (bx[2], by[2], zz)))


def attitude_rates(cfg: PosControlConfig, q: Quat, q_sp: Quat) -> Vec3:
    """PX4 AttitudeControl::update: tilt first, yaw weighted; -> body rates FRD (rad/s), limited."""
    e_z = _body_z(q)
    e_zd = _body_z(q_sp)
    dot = _clamp(e_z[0] * e_zd[0] + e_z[1] * e_zd[1] + e_z[2] * e_zd[2], -1.0, 1.0)
    cross = (
        e_z[1] * e_zd[2] - e_z[2] * e_zd[1],
        e_z[2] * e_zd[0] - e_z[0] * e_zd[2],
        e_z[0] * e_zd[1] - e_z[1] * e_zd[0],
    )
    if dot > -1.0 + 1e-6:
        # shortest rotation from e_z to e_zd (in NED), then applied to the current attitude
        w = 1.0 + dot
        n = math.sqrt(w * w + cross[0] ** 2 + cross[1] ** 2 + cross[2] ** 2)
        q_red = _qmul((w / n, cross[0] / n, cross[1] / n, cross[2] / n), q)
    else:
        q_red = q_sp  # upside down: no reduced attitude, take the full setpoint
    yaw_w = _clamp(cfg.yaw_p / cfg.roll_p, 0.0, 1.0)
    q_mix = _qmul(_qconj(q_red), q_sp)
    if q_mix[0] < 0.0:
        q_mix = (-q_mix[0], -q_mix[1], -q_mix[2], -q_mix[3])
    mw, mz = _clamp(q_mix[0], -1.0, 1.0), _clamp(q_mix[3], -1.0, 1.0)
    qd = _qmul(q_red, (math.cos(yaw_w * math.acos(mw)), 0.0, 0.0, math.sin(yaw_w * math.asin(mz))))
    qe = _qmul(_qconj(q), qd)
    sgn = 2.0 if qe[0] >= 0.0 else -2.0
    gains = (cfg.roll_p, cfg.pitch_p, cfg.yaw_p)
    lim = cfg.rate_max_rad_s
    return tuple(_clamp(sgn * qe[i + 1] * gains[i], -lim[i], lim[i]) for i in range(3))  # type: ignore[return-value]


def velocity_setpoint(
    cfg: PosControlConfig, est: Estimate, sp: PositionSetpoint, takeoff_ramp_progress: float = 1.0
) -> Vec3:
    """Stage 1: position P with the speed limits; LAND descends at the landing speed; TAKEOFF
    climbs at most at :func:`takeoff_speed_limit` (the MPC_TKO_RAMP_T ramp)."""
    p, t = est.p_ned_m, sp.target_ned_m
    vx, vy = cfg.xy_p * (t[0] - p[0]), cfg.xy_p * (t[1] - p[1])
    vh = math.hypot(vx, vy)
    if vh > cfg.xy_vel_max_m_s:
        vx, vy = vx * cfg.xy_vel_max_m_s / vh, vy * cfg.xy_vel_max_m_s / vh
    if sp.mode is PosMode.LAND:
        vz = cfg.land_speed_m_s
        h = est.dist_bottom_m
        if h is not None and math.isfinite(h) and h > cfg.land_alt2_m:
            span = cfg.land_alt1_m - cfg.land_alt2_m
            frac = 1.0 if span <= 0.0 else _clamp((h - cfg.land_alt2_m) / span, 0.0, 1.0)
            vz = cfg.land_speed_m_s + frac * (cfg.z_vel_max_dn_m_s - cfg.land_speed_m_s)
    else:
        if sp.mode is PosMode.TAKEOFF:
            up = takeoff_speed_limit(cfg, takeoff_ramp_progress)
        else:
            up = cfg.z_vel_max_up_m_s
        vz = max(min(cfg.z_p * (t[2] - p[2]), cfg.z_vel_max_dn_m_s), -up)
    return (vx, vy, vz)


def thrust_setpoint_ned(
    cfg: PosControlConfig, params: DynamicsParams, a_sp_ned_m_s2: Vec3
) -> tuple[Vec3, float]:
    """Stage 3: F = m (a_sp - g e3) (N, NED), vertical first within [thr_min, thr_max] T_max, then the
    horizontal part limited to the tilt limit and the remaining thrust.  Also returns the vertical
    saturation: +1 at the maximum thrust, -1 at the minimum, 0 inside."""
    m = params.mass_kg
    t_max = params.thrust_max_n
    fx, fy = m * a_sp_ned_m_s2[0], m * a_sp_ned_m_s2[1]
    demanded_fz = m * (a_sp_ned_m_s2[2] - params.gravity_m_s2)
    f_min, f_max = cfg.thrust_min_norm * t_max, cfg.thrust_max_norm * t_max
    fz = _clamp(demanded_fz, -f_max, -f_min)
    fh = math.hypot(fx, fy)
    fh_max = min(-fz * math.tan(math.radians(cfg.tilt_max_deg)), math.sqrt(max(f_max * f_max - fz * fz, 0.0)))
    if fh > fh_max:
        fx, fy = fx * fh_max / fh, fy * fh_max / fh
    sat = 1.0 if demanded_fz < -f_max else (-1.0 if demanded_fz > -f_min else 0.0)
    return (fx, fy, fz), sat


def update(
    cfg: PosControlConfig,
    params: DynamicsParams,
    est: Estimate,
    sp: PositionSetpoint,
    st: PosControlState,
    dt_s: float,
) -> tuple[PosControlState, Vec3, float]:
    """One position-control tick: (new state, body-rate setpoint FRD rad/s, thrust 0..1)."""
    for x in (*est.p_ned_m, *est.v_ned_m_s, *est.q, *sp.target_ned_m, sp.yaw_rad, dt_s):
        if not math.isfinite(x):
            raise ValueError(
                f"position controller input is not finite (estimate {est}, setpoint {sp}, dt_s {dt_s})"
            )
    if dt_s <= 0.0:
        raise ValueError(f"dt_s must be > 0 (got {dt_s})")
    progress = st.takeoff_ramp_progress
    if sp.mode is PosMode.TAKEOFF and progress < 1.0:
        progress = min(1.0, progress + dt_s / cfg.takeoff_ramp_s)
    v_sp = velocity_setpoint(cfg, est, sp, progress)
    v = est.v_ned_m_s
    prev = st.prev_v_ned_m_s if st.prev_v_ned_m_s is not None else v
    kp = (cfg.xy_vel_p, cfg.xy_vel_p, cfg.z_vel_p)
    ki = (cfg.xy_vel_i, cfg.xy_vel_i, cfg.z_vel_i)
    kd = (cfg.xy_vel_d, cfg.xy_vel_d, cfg.z_vel_d)
    integ = list(st.vel_integral_m_s2)
    a_sp = [0.0, 0.0, 0.0]
    for i in range(3):
        e = v_sp[i] - v[i]
        # vertical anti-windup: no integration further into a saturated thrust
        frozen = i == 2 and (
            (st.thrust_saturation > 0.0 and e < 0.0) or (st.thrust_saturation < 0.0 and e > 0.0)
        )
        if not frozen:
            integ[i] = _clamp(integ[i] + ki[i] * e * dt_s, -cfg.vel_i_limit_m_s2, cfg.vel_i_limit_m_s2)
        a_sp[i] = kp[i] * e + integ[i] - kd[i] * (v[i] - prev[i]) / dt_s
    (fx, fy, fz), sat = thrust_setpoint_ned(cfg, params, (a_sp[0], a_sp[1], a_sp[2]))
    t_max = params.thrust_max_n
    f = math.sqrt(fx * fx + fy * fy + fz * fz)
    body_z = (-fx / f, -fy / f, -fz / f)
    q_sp = attitude_from_body_z(body_z, sp.yaw_rad)
    rates = attitude_rates(cfg, est.q, q_sp)
    new = PosControlState(
        vel_integral_m_s2=(integ[0], integ[1], integ[2]),
        prev_v_ned_m_s=v,
        thrust_saturation=sat,
        takeoff_ramp_progress=progress,
    )
    return new, rates, f / t_max


def hover_thrust_norm(params: DynamicsParams) -> float:
    """Normalised thrust that holds the weight (1 / thrust_to_weight)."""
    return params.weight_n / params.thrust_max_n


def detect_landed(
    cfg: PosControlConfig,
    params: DynamicsParams,
    st: LandDetectorState,
    thrust_norm: float,
    v_ned_m_s: Vec3,
    dt_s: float,
) -> LandDetectorState:
    """Landed once the thrust stayed below ``land_thrust_frac`` of hover and the vertical speed
    below ``land_vz_max_m_s`` for ``land_detect_s``; any violation resets (and un-lands)."""
    quiet = (
        thrust_norm < cfg.land_thrust_frac * hover_thrust_norm(params)
        and abs(v_ned_m_s[2]) < cfg.land_vz_max_m_s
    )
    if not quiet:
        return LandDetectorState(0.0, False)
    held = st.low_since_s + dt_s
    return LandDetectorState(held, st.landed or held >= cfg.land_detect_s)
