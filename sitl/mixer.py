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

    Non-finite inputs raise ``ValueError`` (the caller should refuse the setpoint).
    """
    L, M, N = torque_frd_n_m
    if (thrust_n - thrust_n) or (L - L) or (M - M) or (N - N):  # x - x is nan for nan and +-inf
        raise ValueError(f"mixer input is not finite (thrust {thrust_n!r} N, torque {torque_frd_n_m!r} N m)")
    hi = params.rotor_max_n
    a4 = 4.0 * params.arm_length_m * _SQRT_HALF
    k4 = 4.0 * params.yaw_moment_per_thrust_m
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
    a = params.arm_length_m * _SQRT_HALF
    k = params.yaw_moment_per_thrust_m
    t_ach = u1 + u2 + u3 + u4
    l_ach = a * (-u1 + u2 + u3 - u4)
    m_ach = a * (u1 - u2 + u3 - u4)
    n_ach = k * (u1 + u2 - u3 - u4)
    saturated = s < 1.0 or sy < 1.0 or c != c_dem
    return _new_result(
        (u1, u2, u3, u4), t_ach, (l_ach, m_ach, n_ach), (L - l_ach, M - m_ach, N - n_ach), saturated
    )
