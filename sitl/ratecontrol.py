"""Body-rate controllers: body-rate setpoint (FRD rad/s) + measured rates -> body torque (N m).

Two laws behind one interface (:class:`RateController`, built by :func:`make_rate_controller`;
``[autopilot] rate_controller = "pid" | "paper46"`` selects one):

**PID** (PX4-like, the default), two degrees of freedom.  Per axis, with the setpoint passed
through a first-order reference model omega_ref (time constant ``ff_tau_s`` = 40 ms, because
setpoints arrive in 100 Hz steps) and e = omega_ref - omega_meas:

    tau = J (kp e + ki integral(e) - kd d(omega_meas)/dt + kff d(omega_ref)/dt) + omega x J omega

All gains are normalised by the inertia J, so one set of numbers serves any airframe: kp is
the rate-loop crossover (rad/s) and ki/kp the integral corner.  Defaults: roll/pitch kp = 35
s^-1, ki = 175 s^-2, kd = 0.003 s (derivative on the measurement, low-passed at 40 Hz); yaw
kp = 20, ki = 100, kd = 0: well damped at 1 kHz and at 500 Hz with a 15 ms motor lag (crossover,
phase margins and step responses: docs/RESULTS.md, "Rate loop"; tests/sitl/test_ratecontrol.py
holds the step and disturbance-rejection limits).  Anti-windup: the integrator is clamped to
``integrator_limit_n_m`` (as torque) and frozen on an axis while the mixer reports a torque
deficit in the direction the error would push it (conditional integration).

**paper46**: the paper's torque law (46), with omega_e = omega - alpha_hat_g and the setpoint
as alpha_hat_g:

    m_ext = -k5 omega_e + omega x J omega + J d(alpha_hat_g)/dt - H gamma_e
            - tau_hat Tanh(tau_hat omega_e / delta1)
    d(tau_hat)/dt = delta2 Proj(||omega_e||, tau_hat)

H gamma_e is the companion's attitude cross-term; it does not travel over MAVLink, so it is
passed in (``h_gamma_frd``, default zero: "left out", docs/PAPER-MAP.md D11).  Proj is the
Pomet-Praly projection onto [0, tau_bar], smoothed over a 5 % boundary layer (docs/PAPER-MAP.md D25).
The printed k5 = 10 N m s gives 270-770 rad/s of bandwidth, unstable against a 15 ms motor
lag (docs/PAPER-MAP.md D25), so the default k5 = 30 J (per axis, N m s); delta1 = 100, delta2 = 0.5,
tau_bar = 1 N m.  The setpoint is taken as alpha_hat_g itself (the companion sends its
filtered rate command); d(alpha_hat_g)/dt comes from a 20 ms dirty derivative.  Without integral
action a constant disturbance tau_w leaves a rate error tau_w / k5: that is the law as published
(docs/RESULTS.md, "Rate loop").
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

Vec3 = tuple[float, float, float]
_ZERO3: Vec3 = (0.0, 0.0, 0.0)


class RateLaw(enum.Enum):
    PID = "pid"
    PAPER46 = "paper46"


def _check_vec(name: str, v: Vec3, *, positive: bool = False) -> None:
    for i, x in enumerate(v):
        if not math.isfinite(x) or x < 0.0 or (positive and x == 0.0):
            raise ValueError(f"{name}[{i}] must be {'> 0' if positive else '>= 0'} and finite (got {x!r})")


def _check_pos(name: str, x: float) -> None:
    if not (math.isfinite(x) and x > 0.0):
        raise ValueError(f"{name} must be > 0 and finite (got {x!r})")


@dataclass(frozen=True, slots=True)
class PidRateConfig:
    """Gains of the PID rate loop, normalised by J (torque = J * gain * signal)."""

    kp_s: Vec3 = (35.0, 35.0, 20.0)
    ki_s2: Vec3 = (175.0, 175.0, 100.0)
    kd_s: Vec3 = (0.003, 0.003, 0.0)  # derivative gain (on the measured rate)
    kff: Vec3 = (1.0, 1.0, 1.0)  # feed-forward of the reference derivative (1 = J d omega_ref/dt)
    d_cutoff_hz: float = 40.0
    ff_tau_s: float = 0.04  # reference model time constant
    integrator_limit_n_m: Vec3 = (0.5, 0.5, 0.3)
    gyroscopic: bool = True  # add omega x J omega

    def __post_init__(self) -> None:
        _check_vec("kp_s", self.kp_s, positive=True)
        _check_vec("ki_s2", self.ki_s2)
        _check_vec("kd_s", self.kd_s)
        _check_vec("kff", self.kff)
        _check_pos("d_cutoff_hz", self.d_cutoff_hz)
        _check_pos("ff_tau_s", self.ff_tau_s)
        _check_vec("integrator_limit_n_m", self.integrator_limit_n_m)


@dataclass(frozen=True, slots=True)
class Paper46Config:
    """Gains of the paper's torque law (46); ``k5_per_inertia_s`` * J gives k5 in N m s."""

    k5_per_inertia_s: Vec3 = (30.0, 30.0, 30.0)
    delta1: float = 100.0
    delta2: float = 0.5
    tau_bar_n_m: float = 1.0
    ff_tau_s: float = 0.02  # filter giving d(alpha_hat_g)/dt from the stepwise setpoint

    def __post_init__(self) -> None:
        _check_vec("k5_per_inertia_s", self.k5_per_inertia_s, positive=True)
        _check_pos("delta1", self.delta1)
        if not (math.isfinite(self.delta2) and self.delta2 >= 0.0):
            raise ValueError(f"delta2 must be >= 0 and finite (got {self.delta2!r})")
        _check_pos("tau_bar_n_m", self.tau_bar_n_m)
        _check_pos("ff_tau_s", self.ff_tau_s)


@dataclass(frozen=True, slots=True)
class RateControlState:
    """Memory of a rate controller (start from :meth:`RateController.initial_state`)."""

    integral_rad: Vec3 = _ZERO3  # integral of the rate error (PID)
    d_filt_rad_s2: Vec3 = _ZERO3  # low-passed derivative of the measured rate (PID)
    prev_meas_rad_s: Vec3 | None = None
    sp_filt_rad_s: Vec3 | None = None  # filtered setpoint; (sp - sp_filt) / tau is its derivative
    tau_hat_n_m: float = 0.0  # (46) adaptive robust gain


_STATE_SETTERS = tuple(
    getattr(RateControlState, name).__set__
    for name in ("integral_rad", "d_filt_rad_s2", "prev_meas_rad_s", "sp_filt_rad_s", "tau_hat_n_m")
)


def _new_state(integral: Vec3, d_filt: Vec3, prev: Vec3, sp_filt: Vec3, tau_hat: float) -> RateControlState:
    """``RateControlState(...)`` without the frozen ``__init__`` (same object, half the time)."""
    obj = object.__new__(RateControlState)
    s_i, s_d, s_p, s_f, s_t = _STATE_SETTERS
    s_i(obj, integral)
    s_d(obj, d_filt)
    s_p(obj, prev)
    s_f(obj, sp_filt)
    s_t(obj, tau_hat)
    return obj


@dataclass(frozen=True, slots=True)
class RateController:
    """One interface for both laws: ``update(state, sp, meas, dt, deficit) -> (state, torque)``."""

    law: RateLaw
    inertia_kg_m2: Vec3
    pid: PidRateConfig = field(default_factory=PidRateConfig)
    paper46: Paper46Config = field(default_factory=Paper46Config)

    def initial_state(self) -> RateControlState:
        return RateControlState()

    def update(
        self,
        st: RateControlState,
        rate_sp_frd_rad_s: Vec3,
        rate_frd_rad_s: Vec3,
        dt: float,
        torque_deficit_frd_n_m: Vec3 = _ZERO3,
        h_gamma_frd: Vec3 = _ZERO3,
    ) -> tuple[RateControlState, Vec3]:
        """Torque for this step.  ``torque_deficit_frd_n_m`` is the last mixer result's
        demanded - achieved torque (anti-windup); ``h_gamma_frd`` is (46)'s H gamma_e (paper46)."""
        a0, a1, a2 = rate_sp_frd_rad_s
        b0, b1, b2 = rate_frd_rad_s
        if (a0 - a0) or (a1 - a1) or (a2 - a2) or (b0 - b0) or (b1 - b1) or (b2 - b2):  # nan or inf
            raise ValueError(
                f"rate controller input is not finite (sp {rate_sp_frd_rad_s}, meas {rate_frd_rad_s})"
            )
        if not (dt > 0.0 and dt - dt == 0.0):
            raise ValueError(f"dt must be > 0 (got {dt!r})")
        if self.law is RateLaw.PID:
            return _pid(self, st, rate_sp_frd_rad_s, rate_frd_rad_s, dt, torque_deficit_frd_n_m)
        return _paper46(self, st, rate_sp_frd_rad_s, rate_frd_rad_s, dt, h_gamma_frd)


def make_rate_controller(
    law: RateLaw | str | enum.Enum,
    inertia_kg_m2: Vec3,
    pid: PidRateConfig | None = None,
    paper46: Paper46Config | None = None,
) -> RateController:
    """The controller for ``law`` ("pid" / "paper46", or any enum with that value)."""
    value = law.value if isinstance(law, enum.Enum) else law
    try:
        kind = RateLaw(value)
    except ValueError:
        raise ValueError(
            f"rate_controller must be one of {[k.value for k in RateLaw]} (got {value!r})"
        ) from None
    return RateController(kind, inertia_kg_m2, pid or PidRateConfig(), paper46 or Paper46Config())


def _gyro_term(j: Vec3, w: Vec3) -> Vec3:
    """omega x J omega (FRD, N m)."""
    jx, jy, jz = j
    wx, wy, wz = w
    return ((jz - jy) * wy * wz, (jx - jz) * wz * wx, (jy - jx) * wx * wy)


def _sp_derivative(sp: Vec3, sp_filt: Vec3 | None, tau: float, dt: float) -> tuple[Vec3, Vec3]:
    """(filtered setpoint, its derivative): exact first-order filter, derivative (sp - f) / tau."""
    if sp_filt is None:
        return sp, _ZERO3
    a = 1.0 - math.exp(-dt / tau)
    f = (
        sp_filt[0] + a * (sp[0] - sp_filt[0]),
        sp_filt[1] + a * (sp[1] - sp_filt[1]),
        sp_filt[2] + a * (sp[2] - sp_filt[2]),
    )
    return f, ((sp[0] - f[0]) / tau, (sp[1] - f[1]) / tau, (sp[2] - f[2]) / tau)


def _pid(
    ctl: RateController, st: RateControlState, sp: Vec3, meas: Vec3, dt: float, deficit: Vec3
) -> tuple[RateControlState, Vec3]:
    """The PID law (unrolled over the three axes: this runs at 1 kHz)."""
    cfg = ctl.pid
    j0, j1, j2 = ctl.inertia_kg_m2
    m0, m1, m2 = meas
    p0, p1, p2 = st.prev_meas_rad_s if st.prev_meas_rad_s is not None else meas
    inv_dt = 1.0 / dt
    tau = cfg.ff_tau_s
    inv_tau = 1.0 / tau
    if st.sp_filt_rad_s is None:
        f0, f1, f2 = sp
    else:
        a = 1.0 - math.exp(-dt * inv_tau)
        q0, q1, q2 = st.sp_filt_rad_s
        f0, f1, f2 = q0 + a * (sp[0] - q0), q1 + a * (sp[1] - q1), q2 + a * (sp[2] - q2)
    alpha = 1.0 - math.exp(-2.0 * math.pi * cfg.d_cutoff_hz * dt)
    if cfg.gyroscopic:
        g0, g1, g2 = (j2 - j1) * m1 * m2, (j0 - j2) * m2 * m0, (j1 - j0) * m0 * m1
    else:
        g0 = g1 = g2 = 0.0
    st_i = st.integral_rad
    st_d = st.d_filt_rad_s2
    kp, ki_s2, kd, kff, i_lim = cfg.kp_s, cfg.ki_s2, cfg.kd_s, cfg.kff, cfg.integrator_limit_n_m
    # axis 0
    e0 = f0 - m0  # error against the reference model (the filtered setpoint)
    d0 = st_d[0] + alpha * ((m0 - p0) * inv_dt - st_d[0])
    i0 = st_i[0]
    ki = ki_s2[0]
    if ki > 0.0:
        if not (deficit[0] * e0 > 0.0):  # conditional integration (anti-windup)
            i0 += e0 * dt
        lim = i_lim[0] / (j0 * ki)
        i0 = -lim if i0 < -lim else (lim if i0 > lim else i0)
    t0 = j0 * (kp[0] * e0 + ki * i0 - kd[0] * d0 + kff[0] * (sp[0] - f0) * inv_tau) + g0
    # axis 1
    e1 = f1 - m1  # error against the reference model (the filtered setpoint)
    d1 = st_d[1] + alpha * ((m1 - p1) * inv_dt - st_d[1])
    i1 = st_i[1]
    ki = ki_s2[1]
    if ki > 0.0:
        if not (deficit[1] * e1 > 0.0):  # conditional integration (anti-windup)
            i1 += e1 * dt
        lim = i_lim[1] / (j1 * ki)
        i1 = -lim if i1 < -lim else (lim if i1 > lim else i1)
    t1 = j1 * (kp[1] * e1 + ki * i1 - kd[1] * d1 + kff[1] * (sp[1] - f1) * inv_tau) + g1
    # axis 2
    e2 = f2 - m2  # error against the reference model (the filtered setpoint)
    d2 = st_d[2] + alpha * ((m2 - p2) * inv_dt - st_d[2])
    i2 = st_i[2]
    ki = ki_s2[2]
    if ki > 0.0:
        if not (deficit[2] * e2 > 0.0):  # conditional integration (anti-windup)
            i2 += e2 * dt
        lim = i_lim[2] / (j2 * ki)
        i2 = -lim if i2 < -lim else (lim if i2 > lim else i2)
    t2 = j2 * (kp[2] * e2 + ki * i2 - kd[2] * d2 + kff[2] * (sp[2] - f2) * inv_tau) + g2
    return _new_state((i0, i1, i2), (d0, d1, d2), meas, (f0, f1, f2), st.tau_hat_n_m), (t0, t1, t2)


def _paper46(
    ctl: RateController, st: RateControlState, sp: Vec3, meas: Vec3, dt: float, h_gamma: Vec3
) -> tuple[RateControlState, Vec3]:
    """Eq. (46) with the tau_hat projection law (docs/PAPER-MAP.md D25)."""
    cfg = ctl.paper46
    j = ctl.inertia_kg_m2
    sp_f, sp_dot = _sp_derivative(sp, st.sp_filt_rad_s, cfg.ff_tau_s, dt)
    gyro = _gyro_term(j, meas)
    we = (meas[0] - sp[0], meas[1] - sp[1], meas[2] - sp[2])
    th = st.tau_hat_n_m
    torque = tuple(
        -cfg.k5_per_inertia_s[i] * j[i] * we[i]
        + gyro[i]
        + j[i] * sp_dot[i]
        - h_gamma[i]
        - th * math.tanh(th * we[i] / cfg.delta1)
        for i in range(3)
    )
    # Proj: grow at delta2 ||omega_e|| inside [0, tau_bar), fading to 0 over the top 5 %
    fade = min(1.0, max(0.0, (cfg.tau_bar_n_m - th) / (0.05 * cfg.tau_bar_n_m)))
    th = min(
        cfg.tau_bar_n_m,
        max(0.0, th + dt * cfg.delta2 * math.sqrt(we[0] ** 2 + we[1] ** 2 + we[2] ** 2) * fade),
    )
    new = RateControlState(
        integral_rad=st.integral_rad,
        d_filt_rad_s2=st.d_filt_rad_s2,
        prev_meas_rad_s=meas,
        sp_filt_rad_s=sp_f,
        tau_hat_n_m=th,
    )
    return new, (torque[0], torque[1], torque[2])
