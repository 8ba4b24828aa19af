"""Rigid-body quadrotor: the paper's plant (11)-(12) in NED/FRD, integrated by fixed-step RK4.

State (:class:`VehicleState`): position and *inertial* velocity of the CoG in NED, attitude
quaternion ``q = (w, x, y, z)`` rotating body FRD vectors into NED (the MAVLink
ATTITUDE_QUATERNION convention), body rates in FRD and the four rotor thrusts.

Equations (paper (11)-(12), written with the inertial velocity mu = R v as in (15)-(16)):

    dp/dt   = v_ned
    dv/dt   = g e3 + (1/m) R (-T e3 + f_D) + (1/m) (f_D,ned + f_drag)
    dq/dt   = 1/2 q ⊗ (0, omega)                (the quaternion form of dR/dt = R S(omega))
    J domega/dt = -omega x J omega + m_ext + tau_w - K_dw omega   (K_dw: PX4 SIH_KDW)
    dT_i/dt = (T_i,cmd - T_i) / tau_motor        (first-order motor lag)

T = sum T_i acts along -z_B; m_ext comes from the rotor thrusts through the X geometry
(PX4 numbering, see :data:`ROTOR_POSITION_FRD_UNIT`) and the rotor drag torque
``spin_i * yaw_moment_per_thrust_m * T_i``.  Drag is ``-(c1 + c2 |v_air|) v_air`` on the
air-relative velocity v_air = v_ned - wind.  Gravity g = 9.8 m/s^2 as in the paper.

Integration: classic RK4 on (p, v, q, omega) with the rotor thrusts taken from the *exact*
solution of the lag ODE at the RK4 stage times (0, dt/2, dt), so the lag is integrated
exactly and the command is held over the step (zero-order hold).  The hot path is plain
Python floats (no numpy; timings in docs/RESULTS.md, "Performance"); tests/sitl/
test_dynamics_reference.py checks it against a generic RK4 over :func:`_derivative`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from missionfile import fields_from
from sitl.config import VehicleConfig, WorldConfig

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Rotor4 = tuple[float, float, float, float]

PHYSICS_DT_S = 0.001  # 1 kHz

# PX4 "Generic Quadcopter" (quad_x) geometry: motor 1 front right, 2 rear left, 3 front left,
# 4 rear right; positions in FRD in units of the arm length; spin +1 = CCW seen from above.
ROTOR_POSITION_FRD_UNIT: tuple[tuple[float, float], ...] = (
    (math.sqrt(0.5), math.sqrt(0.5)),
    (-math.sqrt(0.5), -math.sqrt(0.5)),
    (math.sqrt(0.5), -math.sqrt(0.5)),
    (-math.sqrt(0.5), math.sqrt(0.5)),
)
ROTOR_SPIN: Rotor4 = (1.0, 1.0, -1.0, -1.0)
"""A CCW rotor's drag reaction turns the body clockwise seen from above: +yaw in FRD."""


@dataclass(frozen=True, slots=True)
class Wrench:
    """External disturbance on the vehicle: f_D and tau_w in {B} (paper (11)-(12)), plus an
    optional inertial force (docs/PAPER-MAP.md D13's "f_D in {I}" reading)."""

    force_frd_n: Vec3 = (0.0, 0.0, 0.0)
    torque_frd_n_m: Vec3 = (0.0, 0.0, 0.0)
    force_ned_n: Vec3 = (0.0, 0.0, 0.0)


ZERO_WRENCH = Wrench()


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Rigid-body state of the quadrotor (all tuples of floats)."""

    p_ned_m: Vec3
    v_ned_m_s: Vec3
    q: Quat  # (w, x, y, z), body FRD -> NED
    rate_frd_rad_s: Vec3
    rotor_thrust_n: Rotor4


# the slots' member descriptors (getattr: on the class they are descriptors, not the annotated types)
_SET_P, _SET_V, _SET_Q, _SET_W, _SET_T = (
    getattr(VehicleState, name).__set__
    for name in ("p_ned_m", "v_ned_m_s", "q", "rate_frd_rad_s", "rotor_thrust_n")
)


def _new_state(p: Vec3, v: Vec3, q: Quat, w: Vec3, t: Rotor4) -> VehicleState:
    """``VehicleState(p, v, q, w, t)`` without the frozen ``__init__`` (which sets every field
    through ``object.__setattr__``): the same object in half the time, for the 1 kHz path."""
    obj = object.__new__(VehicleState)
    _SET_P(obj, p)
    _SET_V(obj, v)
    _SET_Q(obj, q)
    _SET_W(obj, w)
    _SET_T(obj, t)
    return obj


@dataclass(frozen=True, slots=True)
class DynamicsParams:
    """Precomputed constants of the hot path (build with :func:`dynamics_params`)."""

    mass_kg: float
    inertia_kg_m2: Vec3
    gravity_m_s2: float
    arm_length_m: float
    yaw_moment_per_thrust_m: float
    drag_linear_n_per_m_s: float
    drag_quadratic_n_per_m2_s2: float
    wind_ned_m_s: Vec3
    motor_time_constant_s: float
    rotor_max_n: float
    rotational_drag_n_m_s: float = 0.0  # K_dw: torque -K_dw omega (PX4 SIH_KDW)
    hot: tuple[float, ...] = field(init=False, repr=False, compare=False)  # derived constants of step()

    def __post_init__(self) -> None:
        jx, jy, jz = self.inertia_kg_m2
        object.__setattr__(
            self,
            "hot",
            (
                1.0 / self.mass_kg,
                self.gravity_m_s2,
                jz - jy,
                jx - jz,
                jy - jx,
                1.0 / jx,
                1.0 / jy,
                1.0 / jz,
                *self.wind_ned_m_s,
                self.drag_linear_n_per_m_s,
                self.drag_quadratic_n_per_m2_s2,
                self.arm_length_m * 0.7071067811865476,
                self.yaw_moment_per_thrust_m,
                self.rotor_max_n,
                self.motor_time_constant_s,
                self.rotational_drag_n_m_s,
            ),
        )

    @property
    def thrust_max_n(self) -> float:
        """T_max = thrust_to_weight * m * g (all four rotors at their limit)."""
        return 4.0 * self.rotor_max_n

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.gravity_m_s2


def dynamics_params(vehicle: VehicleConfig, world: WorldConfig) -> DynamicsParams:
    """Constants of the hot path from the ``[vehicle]`` and ``[world]`` tables (same names)."""
    rotor_max_n = vehicle.thrust_to_weight * vehicle.mass_kg * world.gravity_m_s2 / 4.0
    return fields_from(DynamicsParams, vehicle, world, rotor_max_n=rotor_max_n)


# ------------------------------------------------------------------ attitude helpers
def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """ZYX (yaw-pitch-roll) Euler angles -> quaternion (w, x, y, z), body FRD -> NED."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quat(q: Quat) -> Vec3:
    """Quaternion -> ZYX Euler (roll, pitch, yaw) in rad; pitch clamped at +-90 deg."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll, pitch, yaw)


def rotation_ned_from_frd(q: Quat) -> tuple[Vec3, Vec3, Vec3]:
    """R_B^I as three rows (the paper's R; R[2] is the third row used in (5)/(6))."""
    w, x, y, z = q
    return (
        (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
        (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
        (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)),
    )


def body_z_ned(q: Quat) -> Vec3:
    """R3 = R e3: the body down-axis written in NED (third column of R)."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def tilt_rad(q: Quat) -> float:
    """Angle between the body down-axis and the NED down-axis (acos R33)."""
    _, x, y, _ = q
    r33 = 1.0 - 2.0 * (x * x + y * y)
    return math.acos(1.0 if r33 > 1.0 else (-1.0 if r33 < -1.0 else r33))


# ------------------------------------------------------------------------ construction
def initial_state(vehicle: VehicleConfig) -> VehicleState:
    """At rest at ``initial_position_ned_m``, level, heading ``initial_yaw_deg``, motors off."""
    return VehicleState(
        p_ned_m=vehicle.initial_position_ned_m,
        v_ned_m_s=(0.0, 0.0, 0.0),
        q=quat_from_euler(0.0, 0.0, math.radians(vehicle.initial_yaw_deg)),
        rate_frd_rad_s=(0.0, 0.0, 0.0),
        rotor_thrust_n=(0.0, 0.0, 0.0, 0.0),
    )


def rotor_wrench(rotor_thrust_n: Rotor4, params: DynamicsParams) -> tuple[float, Vec3]:
    """Collective thrust T (N, along -z_B) and body torque m_ext (N m) of four rotor thrusts."""
    t1, t2, t3, t4 = rotor_thrust_n
    a = params.arm_length_m * math.sqrt(0.5)
    k = params.yaw_moment_per_thrust_m
    return (
        t1 + t2 + t3 + t4,
        (a * (-t1 + t2 + t3 - t4), a * (t1 - t2 + t3 - t4), k * (t1 + t2 - t3 - t4)),
    )


def acceleration_ned(state: VehicleState, wrench: Wrench, params: DynamicsParams) -> Vec3:
    """dv/dt of (16) with drag, at the state's current rotor thrusts (for the accelerometer)."""
    d = _derivative(state.v_ned_m_s, state.q, state.rate_frd_rad_s, sum(state.rotor_thrust_n), 0.0, 0.0, 0.0,
                    wrench, params)  # fmt: skip
    return (d[0], d[1], d[2])


def _derivative(
    v: Vec3, q: Quat, w: Vec3, thrust: float, tl: float, tm: float, tn: float, wr: Wrench, prm: DynamicsParams
) -> tuple[float, ...]:
    """(dv, dq, domega) of (11)-(12); reference form of the inlined RK4 stages below."""
    vx, vy, vz = v
    qw, qx, qy, qz = q
    wx, wy, wz = w
    fx, fy, fz = wr.force_frd_n
    fz -= thrust
    m = prm.mass_kg
    ax = (
        (1.0 - 2.0 * (qy * qy + qz * qz)) * fx
        + 2.0 * (qx * qy - qw * qz) * fy
        + 2.0 * (qx * qz + qw * qy) * fz
    )
    ay = (
        2.0 * (qx * qy + qw * qz) * fx
        + (1.0 - 2.0 * (qx * qx + qz * qz)) * fy
        + 2.0 * (qy * qz - qw * qx) * fz
    )
    az = (
        2.0 * (qx * qz - qw * qy) * fx
        + 2.0 * (qy * qz + qw * qx) * fy
        + (1.0 - 2.0 * (qx * qx + qy * qy)) * fz
    )
    wnx, wny, wnz = prm.wind_ned_m_s
    gx, gy, gz = wr.force_ned_n
    ux, uy, uz = vx - wnx, vy - wny, vz - wnz
    c = prm.drag_linear_n_per_m_s + prm.drag_quadratic_n_per_m2_s2 * math.sqrt(ux * ux + uy * uy + uz * uz)
    jx, jy, jz = prm.inertia_kg_m2
    dx, dy, dz = wr.torque_frd_n_m
    kdw = prm.rotational_drag_n_m_s
    dx, dy, dz = dx - kdw * wx, dy - kdw * wy, dz - kdw * wz
    return (
        (ax + gx - c * ux) / m,
        (ay + gy - c * uy) / m,
        (az + gz - c * uz) / m + prm.gravity_m_s2,
        0.5 * (-qx * wx - qy * wy - qz * wz),
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy - qx * wz + qz * wx),
        0.5 * (qw * wz + qx * wy - qy * wx),
        (tl + dx - (jz - jy) * wy * wz) / jx,
        (tm + dy - (jx - jz) * wz * wx) / jy,
        (tn + dz - (jy - jx) * wx * wy) / jz,
    )


def clamp_rotor_command(rotor_cmd_n: Rotor4, params: DynamicsParams) -> Rotor4:
    """Clamp each rotor command to [0, T_max/4]; a non-finite command is refused (ValueError)."""
    hi = params.rotor_max_n
    out = []
    for i, c in enumerate(rotor_cmd_n):
        if not math.isfinite(c):
            raise ValueError(f"rotor command {i + 1} is not finite ({c!r}): refusing to integrate")
        out.append(0.0 if c < 0.0 else (hi if c > hi else c))
    return (out[0], out[1], out[2], out[3])


def step(
    state: VehicleState,
    rotor_cmd_n: Rotor4,
    wrench: Wrench,
    params: DynamicsParams,
    dt_s: float = PHYSICS_DT_S,
) -> VehicleState:
    """Advance the rigid body by ``dt_s`` with the rotor command held (RK4, exact motor lag).

    ``rotor_cmd_n`` are the per-rotor thrust commands (N), clamped to [0, T_max/4];
    ``wrench`` is the disturbance (f_D, tau_w, held over the step).  The arithmetic is
    :func:`rk4_step`'s, which the compiled tick (sitl/kernel.py) runs too.
    """
    c1, c2, c3, c4 = rotor_cmd_n
    if (c1 - c1) or (c2 - c2) or (c3 - c3) or (c4 - c4):  # x - x is nan for nan and +-inf
        clamp_rotor_command(rotor_cmd_n, params)  # raises ValueError naming the rotor
    p, v, q, w, t = rk4_step(
        params.hot, rotor_cmd_n, state.rotor_thrust_n, wrench.force_frd_n, wrench.torque_frd_n_m,
        wrench.force_ned_n, state.p_ned_m, state.v_ned_m_s, state.q, state.rate_frd_rad_s, dt_s,
    )  # fmt: skip
    return _new_state(p, v, q, w, t)


def rk4_step(
    hot: tuple[float, ...],
    rotor_cmd_n: Rotor4,
    rotor_thrust_n: Rotor4,
    force_frd_n: Vec3,
    torque_frd_n_m: Vec3,
    force_ned_n: Vec3,
    p: Vec3,
    v: Vec3,
    q: Quat,
    w: Vec3,
    dt_s: float,
) -> tuple[Vec3, Vec3, Quat, Vec3, Rotor4]:
    """One RK4 step of (11)-(12) on plain floats: (p, v, q, omega, rotor thrusts) after ``dt_s``.

    ``hot`` is :attr:`DynamicsParams.hot`; the command is clamped to [0, T_max/4] here, and must
    be finite (:func:`step` checks).  The four stages are written out (no loops, no arrays):
    this is the 1 kHz path, interpreted by :func:`step` and compiled, unchanged, by
    sitl/kernel.py, so both give the same floats bit for bit.
    """
    c1, c2, c3, c4 = rotor_cmd_n
    (m_inv, g, kx, ky, kz, ijx, ijy, ijz, wnx, wny, wnz, cd1, cd2, a, k, hi, tau_m, kdw) = hot
    c1 = 0.0 if c1 < 0.0 else (hi if c1 > hi else c1)
    c2 = 0.0 if c2 < 0.0 else (hi if c2 > hi else c2)
    c3 = 0.0 if c3 < 0.0 else (hi if c3 > hi else c3)
    c4 = 0.0 if c4 < 0.0 else (hi if c4 > hi else c4)
    t1, t2, t3, t4 = rotor_thrust_n
    # rotor wrench of the command (the lag's target) and its offset at the start of the step
    cT = c1 + c2 + c3 + c4
    cL = a * (-c1 + c2 + c3 - c4)
    cM = a * (c1 - c2 + c3 - c4)
    cN = k * (c1 + c2 - c3 - c4)
    oT = t1 + t2 + t3 + t4 - cT
    oL = a * (-t1 + t2 + t3 - t4) - cL
    oM = a * (t1 - t2 + t3 - t4) - cM
    oN = k * (t1 + t2 - t3 - t4) - cN
    eh = math.exp(-0.5 * dt_s / tau_m)
    e1 = eh * eh
    fx, fy, fz0 = force_frd_n
    dlx, dly, dlz = torque_frd_n_m
    gnx, gny, gnz = force_ned_n

    px, py, pz = p
    vx, vy, vz = v
    qw, qx, qy, qz = q
    wx, wy, wz = w

    h = dt_s
    hh = 0.5 * dt_s
    sqrt = math.sqrt
    # stage 1 (t)
    fz = fz0 - cT - oT
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz = qx * qy, qx * qz, qy * qz
    wqx, wqy, wqz = qw * qx, qw * qy, qw * qz
    ux, uy, uz = vx - wnx, vy - wny, vz - wnz
    c = cd1 + cd2 * sqrt(ux * ux + uy * uy + uz * uz)
    d1_0 = (
        (1.0 - 2.0 * (yy + zz)) * fx + 2.0 * (xy - wqz) * fy + 2.0 * (xz + wqy) * fz + gnx - c * ux
    ) * m_inv
    d1_1 = (
        2.0 * (xy + wqz) * fx + (1.0 - 2.0 * (xx + zz)) * fy + 2.0 * (yz - wqx) * fz + gny - c * uy
    ) * m_inv
    d1_2 = (
        2.0 * (xz - wqy) * fx + 2.0 * (yz + wqx) * fy + (1.0 - 2.0 * (xx + yy)) * fz + gnz - c * uz
    ) * m_inv + g
    d1_3 = -0.5 * (qx * wx + qy * wy + qz * wz)
    d1_4 = 0.5 * (qw * wx + qy * wz - qz * wy)
    d1_5 = 0.5 * (qw * wy - qx * wz + qz * wx)
    d1_6 = 0.5 * (qw * wz + qx * wy - qy * wx)
    d1_7 = ((cL + oL) + dlx - kx * wy * wz - kdw * wx) * ijx
    d1_8 = ((cM + oM) + dly - ky * wz * wx - kdw * wy) * ijy
    d1_9 = ((cN + oN) + dlz - kz * wx * wy - kdw * wz) * ijz
    # stage 2 (t + dt_s/2)
    vx2 = vx + hh * d1_0
    vy2 = vy + hh * d1_1
    vz2 = vz + hh * d1_2
    qw2 = qw + hh * d1_3
    qx2 = qx + hh * d1_4
    qy2 = qy + hh * d1_5
    qz2 = qz + hh * d1_6
    wx2 = wx + hh * d1_7
    wy2 = wy + hh * d1_8
    wz2 = wz + hh * d1_9
    fz = fz0 - cT - oT * eh
    xx, yy, zz = qx2 * qx2, qy2 * qy2, qz2 * qz2
    xy, xz, yz = qx2 * qy2, qx2 * qz2, qy2 * qz2
    wqx, wqy, wqz = qw2 * qx2, qw2 * qy2, qw2 * qz2
    ux, uy, uz = vx2 - wnx, vy2 - wny, vz2 - wnz
    c = cd1 + cd2 * sqrt(ux * ux + uy * uy + uz * uz)
    d2_0 = (
        (1.0 - 2.0 * (yy + zz)) * fx + 2.0 * (xy - wqz) * fy + 2.0 * (xz + wqy) * fz + gnx - c * ux
    ) * m_inv
    d2_1 = (
        2.0 * (xy + wqz) * fx + (1.0 - 2.0 * (xx + zz)) * fy + 2.0 * (yz - wqx) * fz + gny - c * uy
    ) * m_inv
    d2_2 = (
        2.0 * (xz - wqy) * fx + 2.0 * (yz + wqx) * fy + (1.0 - 2.0 * (xx + yy)) * fz + gnz - c * uz
    ) * m_inv + g
    d2_3 = -0.5 * (qx2 * wx2 + qy2 * wy2 + qz2 * wz2)
    d2_4 = 0.5 * (qw2 * wx2 + qy2 * wz2 - qz2 * wy2)
    d2_5 = 0.5 * (qw2 * wy2 - qx2 * wz2 + qz2 * wx2)
    d2_6 = 0.5 * (qw2 * wz2 + qx2 * wy2 - qy2 * wx2)
    d2_7 = ((cL + oL * eh) + dlx - kx * wy2 * wz2 - kdw * wx2) * ijx
    d2_8 = ((cM + oM * eh) + dly - ky * wz2 * wx2 - kdw * wy2) * ijy
    d2_9 = ((cN + oN * eh) + dlz - kz * wx2 * wy2 - kdw * wz2) * ijz
    # stage 3 (t + dt_s/2)
    vx3 = vx + hh * d2_0
    vy3 = vy + hh * d2_1
    vz3 = vz + hh * d2_2
    qw3 = qw + hh * d2_3
    qx3 = qx + hh * d2_4
    qy3 = qy + hh * d2_5
    qz3 = qz + hh * d2_6
    wx3 = wx + hh * d2_7
    wy3 = wy + hh * d2_8
    wz3 = wz + hh * d2_9
    fz = fz0 - cT - oT * eh
    xx, yy, zz = qx3 * qx3, qy3 * qy3, qz3 * qz3
    xy, xz, yz = qx3 * qy3, qx3 * qz3, qy3 * qz3
    wqx, wqy, wqz = qw3 * qx3, qw3 * qy3, qw3 * qz3
    ux, uy, uz = vx3 - wnx, vy3 - wny, vz3 - wnz
    c = cd1 + cd2 * sqrt(ux * ux + uy * uy + uz * uz)
    d3_0 = (
        (1.0 - 2.0 * (yy + zz)) * fx + 2.0 * (xy - wqz) * fy + 2.0 * (xz + wqy) * fz + gnx - c * ux
    ) * m_inv
    d3_1 = (
        2.0 * (xy + wqz) * fx + (1.0 - 2.0 * (xx + zz)) * fy + 2.0 * (yz - wqx) * fz + gny - c * uy
    ) * m_inv
    d3_2 = (
        2.0 * (xz - wqy) * fx + 2.0 * (yz + wqx) * fy + (1.0 - 2.0 * (xx + yy)) * fz + gnz - c * uz
    ) * m_inv + g
    d3_3 = -0.5 * (qx3 * wx3 + qy3 * wy3 + qz3 * wz3)
    d3_4 = 0.5 * (qw3 * wx3 + qy3 * wz3 - qz3 * wy3)
    d3_5 = 0.5 * (qw3 * wy3 - qx3 * wz3 + qz3 * wx3)
    d3_6 = 0.5 * (qw3 * wz3 + qx3 * wy3 - qy3 * wx3)
    d3_7 = ((cL + oL * eh) + dlx - kx * wy3 * wz3 - kdw * wx3) * ijx
    d3_8 = ((cM + oM * eh) + dly - ky * wz3 * wx3 - kdw * wy3) * ijy
    d3_9 = ((cN + oN * eh) + dlz - kz * wx3 * wy3 - kdw * wz3) * ijz
    # stage 4 (t + dt_s)
    vx4 = vx + h * d3_0
    vy4 = vy + h * d3_1
    vz4 = vz + h * d3_2
    qw4 = qw + h * d3_3
    qx4 = qx + h * d3_4
    qy4 = qy + h * d3_5
    qz4 = qz + h * d3_6
    wx4 = wx + h * d3_7
    wy4 = wy + h * d3_8
    wz4 = wz + h * d3_9
    fz = fz0 - cT - oT * e1
    xx, yy, zz = qx4 * qx4, qy4 * qy4, qz4 * qz4
    xy, xz, yz = qx4 * qy4, qx4 * qz4, qy4 * qz4
    wqx, wqy, wqz = qw4 * qx4, qw4 * qy4, qw4 * qz4
    ux, uy, uz = vx4 - wnx, vy4 - wny, vz4 - wnz
    c = cd1 + cd2 * sqrt(ux * ux + uy * uy + uz * uz)
    d4_0 = (
        (1.0 - 2.0 * (yy + zz)) * fx + 2.0 * (xy - wqz) * fy + 2.0 * (xz + wqy) * fz + gnx - c * ux
    ) * m_inv
    d4_1 = (
        2.0 * (xy + wqz) * fx + (1.0 - 2.0 * (xx + zz)) * fy + 2.0 * (yz - wqx) * fz + gny - c * uy
    ) * m_inv
    d4_2 = (
        2.0 * (xz - wqy) * fx + 2.0 * (yz + wqx) * fy + (1.0 - 2.0 * (xx + yy)) * fz + gnz - c * uz
    ) * m_inv + g
    d4_3 = -0.5 * (qx4 * wx4 + qy4 * wy4 + qz4 * wz4)
    d4_4 = 0.5 * (qw4 * wx4 + qy4 * wz4 - qz4 * wy4)
    d4_5 = 0.5 * (qw4 * wy4 - qx4 * wz4 + qz4 * wx4)
    d4_6 = 0.5 * (qw4 * wz4 + qx4 * wy4 - qy4 * wx4)
    d4_7 = ((cL + oL * e1) + dlx - kx * wy4 * wz4 - kdw * wx4) * ijx
    d4_8 = ((cM + oM * e1) + dly - ky * wz4 * wx4 - kdw * wy4) * ijy
    d4_9 = ((cN + oN * e1) + dlz - kz * wx4 * wy4 - kdw * wz4) * ijz

    s = dt_s / 6.0
    # position: dp/dt = v, so p gains the RK4 average of the stage velocities
    nvx = vx + s * (d1_0 + 2.0 * (d2_0 + d3_0) + d4_0)
    nvy = vy + s * (d1_1 + 2.0 * (d2_1 + d3_1) + d4_1)
    nvz = vz + s * (d1_2 + 2.0 * (d2_2 + d3_2) + d4_2)
    npx = px + h * vx + h * s * (d1_0 + d2_0 + d3_0)
    npy = py + h * vy + h * s * (d1_1 + d2_1 + d3_1)
    npz = pz + h * vz + h * s * (d1_2 + d2_2 + d3_2)
    nqw = qw + s * (d1_3 + 2.0 * (d2_3 + d3_3) + d4_3)
    nqx = qx + s * (d1_4 + 2.0 * (d2_4 + d3_4) + d4_4)
    nqy = qy + s * (d1_5 + 2.0 * (d2_5 + d3_5) + d4_5)
    nqz = qz + s * (d1_6 + 2.0 * (d2_6 + d3_6) + d4_6)
    n = 1.0 / math.sqrt(nqw * nqw + nqx * nqx + nqy * nqy + nqz * nqz)
    return (
        (npx, npy, npz),
        (nvx, nvy, nvz),
        (nqw * n, nqx * n, nqy * n, nqz * n),
        (
            wx + s * (d1_7 + 2.0 * (d2_7 + d3_7) + d4_7),
            wy + s * (d1_8 + 2.0 * (d2_8 + d3_8) + d4_8),
            wz + s * (d1_9 + 2.0 * (d2_9 + d3_9) + d4_9),
        ),
        (c1 + (t1 - c1) * e1, c2 + (t2 - c2) * e1, c3 + (t3 - c3) * e1, c4 + (t4 - c4) * e1),
    )


def step_n(
    state: VehicleState,
    rotor_cmd_n: Rotor4,
    wrench: Wrench,
    params: DynamicsParams,
    dt_s: float = PHYSICS_DT_S,
    n: int = 10,
) -> VehicleState:
    """``n`` RK4 steps of ``dt_s`` with a constant command and disturbance (free flight only:
    the SITL loop that needs contact uses ``sitl.world.advance``, which checks it every step)."""
    for _ in range(n):
        state = step(state, rotor_cmd_n, wrench, params, dt_s)
    return state
