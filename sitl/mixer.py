"""X-quadrotor mixer: collective thrust (N) + body torque (N m, FRD) -> four rotor thrusts (N).

Allocation (PX4 quad_x numbering, see ``sitl.dynamics``): with a = arm / sqrt(2) and k the
yaw moment per thrust,

    T = t1 + t2 + t3 + t4
    L = a (-t1 + t2 + t3 - t4),  M = a (t1 - t2 + t3 - t4),  N = k (t1 + t2 - t3 - t4)

whose sign vectors are orthogonal, so the inverse is t_i = T/4 + sL_i L/(4a) + sM_i M/(4a)
+ sN_i N/(4k).  Every rotor is limited to [0, T_max/4], T_max = thrust_to_weight m g.

Desaturation (PX4-like, airmode off), in priority order roll/pitch > thrust > yaw:

1. Thrust per rotor c = T/4, clamped to [0, T_max/4].
2. Roll/pitch part rp_i.  If its spread exceeds the rotor range, it is scaled to fit exactly
   and c is placed where it fits (the only feasible offset).  Otherwise, if the top rotor
   would exceed T_max/4, the thrust is *reduced* until it fits (thrust is never raised:
   airmode off); if the bottom rotor would go below 0 (low thrust), roll/pitch are scaled
   down until it reaches 0.
3. Yaw is added with the largest scale in [0, 1] that keeps every rotor in range (yaw never
   moves thrust or roll/pitch).

The result reports the achieved thrust and torque and the deficit per axis (demanded -
achieved), which the rate controller uses for directional anti-windup.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl.dynamics import DynamicsParams, Rotor4, Vec3

_SQRT_HALF = 0.7071067811865476


@dataclass(frozen=True, slots=True)
class MixerResult:
    """Four rotor thrust commands and what they achieve."""

    rotor_thrust_n: Rotor4
    thrust_n: float  # achieved collective thrust
    torque_frd_n_m: Vec3  # achieved body torque
    torque_deficit_frd_n_m: Vec3  # demanded - achieved (0 when not saturated)
    saturated: bool  # any reduction of roll/pitch/yaw/thrust took place


_SETTERS = tuple(
    getattr(MixerResult, name).__set__
    for name in ("rotor_thrust_n", "thrust_n", "torque_frd_n_m", "torque_deficit_frd_n_m", "saturated")
)


def _new_result(rotors: Rotor4, thrust: float, torque: Vec3, deficit: Vec3, saturated: bool) -> MixerResult:
    """``MixerResult(...)`` without the frozen ``__init__`` (same object, half the time; 1 kHz path)."""
    obj = object.__new__(MixerResult)
    s_r, s_t, s_q, s_d, s_s = _SETTERS
    s_r(obj, rotors)
    s_t(obj, thrust)
    s_q(obj, torque)
    s_d(obj, deficit)
    s_s(obj, saturated)
    return obj


def mix(thrust_n: float, torque_frd_n_m: Vec3, params: DynamicsParams) -> MixerResult:
    """Rotor thrusts for a collective thrust and body torque, desaturated as described above.

    Non-finite inputs raise ``ValueError`` (the caller should refuse the setpoint).  The
    arithmetic is :func:`mix_floats`'s, which the compiled tick (sitl/kernel.py) runs too.
    """
    L, M, N = torque_frd_n_m
    if (thrust_n - thrust_n) or (L - L) or (M - M) or (N - N):  # x - x is nan for nan and +-inf
        raise ValueError(f"mixer input is not finite (thrust {thrust_n!r} N, torque {torque_frd_n_m!r} N m)")
    u1, u2, u3, u4, t_ach, l_ach, m_ach, n_ach, saturated = mix_floats(
        thrust_n, L, M, N, params.rotor_max_n, params.arm_length_m, params.yaw_moment_per_thrust_m
    )
    return _new_result(
        (u1, u2, u3, u4), t_ach, (l_ach, m_ach, n_ach), (L - l_ach, M - m_ach, N - n_ach), saturated
    )


def mix_floats(
    thrust_n: float,
    L: float,
    M: float,
    N: float,
    hi: float,
    arm_length_m: float,
    yaw_moment_per_thrust_m: float,
) -> tuple[float, float, float, float, float, float, float, float, bool]:
    """:func:`mix` on plain finite floats: (u1..u4, achieved T, L, M, N, saturated); ``hi`` is
    the rotor limit T_max/4.  Interpreted by :func:`mix`, compiled unchanged by sitl/kernel.py."""
    a4 = 4.0 * arm_length_m * _SQRT_HALF
    k4 = 4.0 * yaw_moment_per_thrust_m
    lo_ = L / a4
    mo_ = M / a4
    # roll/pitch part per rotor: sL = (-1, 1, 1, -1), sM = (1, -1, 1, -1)
    r1 = -lo_ + mo_
    r2 = lo_ - mo_
    r3 = lo_ + mo_
    r4 = -lo_ - mo_
    c = 0.25 * thrust_n
    c = 0.0 if c < 0.0 else (hi if c > hi else c)
    c_dem = 0.25 * thrust_n
    rmax = max(r1, r2, r3, r4)
    rmin = min(r1, r2, r3, r4)
    spread = rmax - rmin
    s = 1.0
    if spread > hi:
        s = hi / spread
        c = -s * rmin
    elif c + rmax > hi:
        c = hi - rmax
    elif c + rmin < 0.0:
        s = c / -rmin
    u1, u2, u3, u4 = c + s * r1, c + s * r2, c + s * r3, c + s * r4
    # yaw: sN = (1, 1, -1, -1); y > 0 on rotors 1, 2 and y < 0 on rotors 3, 4
    y = N / k4
    sy = 1.0
    if y > 0.0:
        room = min(hi - u1, hi - u2, u3, u4)
        if y > room:
            sy = max(room, 0.0) / y
    elif y < 0.0:
        room = min(u1, u2, hi - u3, hi - u4)
        if -y > room:
            sy = max(room, 0.0) / -y
    ys = sy * y
    u1 += ys
    u2 += ys
    u3 -= ys
    u4 -= ys
    # numerical safety only: the steps above keep every rotor in range
    u1 = 0.0 if u1 < 0.0 else (hi if u1 > hi else u1)
    u2 = 0.0 if u2 < 0.0 else (hi if u2 > hi else u2)
    u3 = 0.0 if u3 < 0.0 else (hi if u3 > hi else u3)
    u4 = 0.0 if u4 < 0.0 else (hi if u4 > hi else u4)
    a = arm_length_m * _SQRT_HALF
    k = yaw_moment_per_thrust_m
    t_ach = u1 + u2 + u3 + u4
    l_ach = a * (-u1 + u2 + u3 - u4)
    m_ach = a * (u1 - u2 + u3 - u4)
    n_ach = k * (u1 + u2 - u3 - u4)
    saturated = s < 1.0 or sy < 1.0 or c != c_dem
    return u1, u2, u3, u4, t_ach, l_ach, m_ach, n_ach, saturated


# ------------------------------------------------------------------ PX4 control allocation
#: PX4's default quadrotor X geometry (``CA_ROTOR{i}_PX``, ``_PY`` in m, ``_KM``), the
#: recorded SIH values: rotor 0 front right CCW, 1 rear left CCW, 2 front left CW, 3 rear right CW.
PX4_QUAD_X_ROTORS: tuple[tuple[float, float, float], ...] = (
    (1.0, 1.0, 0.05),
    (-1.0, -1.0, 0.05),
    (1.0, -1.0, -0.05),
    (-1.0, 1.0, -0.05),
)


@dataclass(frozen=True, slots=True)
class Px4Allocation:
    """PX4's normalised allocation for four rotors (build with :func:`px4_allocation`).

    ``mix[i]`` = (roll, pitch, yaw, thrust) weights of rotor i: the pseudo-inverse of the
    effectiveness matrix, normalised as PX4's ``ControlAllocationPseudoInverse`` does (roll and
    pitch by the same scale sqrt(|col|^2 / (n/2)), yaw by its column maximum, thrust by its mean
    magnitude), so that a normalised torque of 1 is the largest one the rotors can give.
    ``effect[j]`` maps outputs back to the normalised (roll, pitch, yaw) they achieve.
    """

    mix: tuple[tuple[float, float, float, float], ...]
    effect: tuple[tuple[float, float, float, float], ...]


def px4_allocation(rotors: tuple[tuple[float, float, float], ...] = PX4_QUAD_X_ROTORS) -> Px4Allocation:
    """The normalised mix of four rotors at (CA_ROTOR_PX, CA_ROTOR_PY, CA_ROTOR_KM), thrust axis -z."""
    import numpy as np  # construction only (the hot path is plain floats)

    if len(rotors) != 4:
        raise ValueError(f"the px4 allocation models quadrotors: 4 rotors needed (got {len(rotors)})")
    ct = 1.0  # CA_ROTOR_CT scales every column alike and drops out of the normalised mix
    # effectiveness rows: roll, pitch, yaw torque and collective thrust (positive up) per unit output
    eff = np.array(
        [[-py * ct for _, py, _ in rotors], [px * ct for px, _, _ in rotors],
         [km * ct for _, _, km in rotors], [ct for _ in rotors]]
    )  # fmt: skip
    mix = np.linalg.pinv(eff)  # 4 outputs x (roll, pitch, yaw, thrust)
    n = mix.shape[0]
    nz_r = int(np.sum(np.abs(mix[:, 0]) > 1e-3))
    nz_p = int(np.sum(np.abs(mix[:, 1]) > 1e-3))
    s_r = math.sqrt(float(mix[:, 0] @ mix[:, 0]) / (nz_r / 2.0)) if nz_r else 1.0
    s_p = math.sqrt(float(mix[:, 1] @ mix[:, 1]) / (nz_p / 2.0)) if nz_p else 1.0
    s_rp = max(s_r, s_p)
    scale = np.array([s_rp, s_rp, float(mix[:, 2].max()), float(np.abs(mix[:, 3]).sum()) / n])
    mix = mix / scale
    mix[np.abs(mix) < 1e-6] = 0.0
    effect = np.linalg.pinv(mix)[:3]
    return Px4Allocation(
        mix=tuple(tuple(float(x) for x in row) for row in mix),  # type: ignore[misc]
        effect=tuple(tuple(float(x) for x in row) for row in effect),  # type: ignore[misc]
    )


def _desat_gain(u: Rotor4, vec: Rotor4) -> float:
    """PX4 computeDesaturationGain: k_min + k_max over the outputs outside [0, 1]."""
    k_min = 0.0
    k_max = 0.0
    for i in range(4):
        ui = u[i]
        vi = vec[i]
        if -1e-7 < vi < 1e-7:
            continue
        if ui < 0.0:
            k = -ui / vi
            k_min = k if k < k_min else k_min
            k_max = k if k > k_max else k_max
        if ui > 1.0:
            k = (1.0 - ui) / vi
            k_min = k if k < k_min else k_min
            k_max = k if k > k_max else k_max
    return k_min + k_max


def _desaturated(u: Rotor4, vec: Rotor4, reduce_only: bool, hi: float) -> Rotor4:
    """PX4 desaturateActuators: ``u`` moved along ``vec`` by the gain, then by half the rest.
    ``reduce_only`` (the thrust vector, positive up here): never raise the outputs.  ``hi`` is
    the upper bound used (PX4 lets yaw see 1.15)."""
    if hi != 1.0:
        u = (u[0] / hi, u[1] / hi, u[2] / hi, u[3] / hi)
        vec = (vec[0] / hi, vec[1] / hi, vec[2] / hi, vec[3] / hi)
    g = _desat_gain(u, vec)
    if not (reduce_only and g > 0.0):
        u = (u[0] + g * vec[0], u[1] + g * vec[1], u[2] + g * vec[2], u[3] + g * vec[3])
        g = 0.5 * _desat_gain(u, vec)
        u = (u[0] + g * vec[0], u[1] + g * vec[1], u[2] + g * vec[2], u[3] + g * vec[3])
    if hi != 1.0:
        u = (u[0] * hi, u[1] * hi, u[2] * hi, u[3] * hi)
    return u


def allocate_px4(
    alloc: Px4Allocation, thrust_norm: float, torque_norm: Vec3
) -> tuple[tuple[float, float, float, float], Vec3]:
    """PX4's ControlAllocationSequentialDesaturation with airmode off (MC_AIRMODE 0).

    Mix roll, pitch and thrust; reduce thrust (never raise it) to fit; reduce roll, then pitch;
    add yaw, reduced to fit an upper bound of 1.15 (some yaw at full thrust); reduce thrust
    again; clip to [0, 1].  Returns the outputs u_i and the unallocated normalised torque
    (setpoint - achieved), whose signs are the rate controller's saturation flags.  The
    arithmetic is :func:`allocate_px4_floats`'s, which the compiled tick (sitl/kernel.py) runs.
    """
    L, M, N = torque_norm
    if (thrust_norm - thrust_norm) or (L - L) or (M - M) or (N - N):
        raise ValueError(f"allocation input is not finite (thrust {thrust_norm!r}, torque {torque_norm!r})")
    return allocate_px4_floats(alloc.mix, alloc.effect, thrust_norm, L, M, N)


def allocate_px4_floats(
    mix: tuple[tuple[float, float, float, float], ...],
    effect: tuple[tuple[float, float, float, float], ...],
    thrust_norm: float,
    L: float,
    M: float,
    N: float,
) -> tuple[Rotor4, Vec3]:
    """:func:`allocate_px4` on plain finite floats (``mix``: 4 rows, ``effect``: 3 rows)."""
    m0, m1, m2, m3 = mix[0], mix[1], mix[2], mix[3]
    u = (
        m0[0] * L + m0[1] * M + m0[3] * thrust_norm,
        m1[0] * L + m1[1] * M + m1[3] * thrust_norm,
        m2[0] * L + m2[1] * M + m2[3] * thrust_norm,
        m3[0] * L + m3[1] * M + m3[3] * thrust_norm,
    )
    thrust_vec = (m0[3], m1[3], m2[3], m3[3])
    u = _desaturated(u, thrust_vec, True, 1.0)
    u = _desaturated(u, (m0[0], m1[0], m2[0], m3[0]), False, 1.0)
    u = _desaturated(u, (m0[1], m1[1], m2[1], m3[1]), False, 1.0)
    yaw_vec = (m0[2], m1[2], m2[2], m3[2])
    u = (u[0] + yaw_vec[0] * N, u[1] + yaw_vec[1] * N, u[2] + yaw_vec[2] * N, u[3] + yaw_vec[3] * N)
    u = _desaturated(u, yaw_vec, False, 1.15)
    u = _desaturated(u, thrust_vec, True, 1.0)
    u0 = 0.0 if u[0] < 0.0 else (1.0 if u[0] > 1.0 else u[0])
    u1 = 0.0 if u[1] < 0.0 else (1.0 if u[1] > 1.0 else u[1])
    u2 = 0.0 if u[2] < 0.0 else (1.0 if u[2] > 1.0 else u[2])
    u3 = 0.0 if u[3] < 0.0 else (1.0 if u[3] > 1.0 else u[3])
    e0, e1, e2 = effect[0], effect[1], effect[2]
    a0 = e0[0] * u0 + e0[1] * u1 + e0[2] * u2 + e0[3] * u3
    a1 = e1[0] * u0 + e1[1] * u1 + e1[2] * u2 + e1[3] * u3
    a2 = e2[0] * u0 + e2[1] * u1 + e2[2] * u2 + e2[3] * u3
    return (u0, u1, u2, u3), (L - a0, M - a1, N - a2)
