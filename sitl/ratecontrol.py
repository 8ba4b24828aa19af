"""Body-rate controllers: body-rate setpoint (FRD rad/s) + measured rates -> body torque (N m).

Three laws behind one interface (:class:`RateController`, built by :func:`make_rate_controller`;
``[autopilot] rate_controller = "px4" | "pid" | "paper46"`` selects one):

**px4** (the default): PX4 1.16's multicopter rate controller as PX4 structures it, with PX4's
parameters by name and unit (:class:`Px4RateConfig`), run at the gyro rate, followed by PX4's
control allocation (``sitl.mixer.allocate_px4``); see :func:`px4_rate_step` and
docs/PX4-INNER-LOOP.md.  Its output is the *normalised* torque in [-1, 1], not N m.

**PID** (PX4-like, the previous default), two degrees of freedom.  Per axis, with the setpoint passed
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
import functools
import math
from dataclasses import dataclass, field, replace
from typing import Any

Vec3 = tuple[float, float, float]
_ZERO3: Vec3 = (0.0, 0.0, 0.0)


class RateLaw(enum.Enum):
    PX4 = "px4"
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
    px4: Px4LoopState | None = None  # the px4 law's memory (sitl.world.advance_px4 keeps it)


_STATE_SETTERS = tuple(
    getattr(RateControlState, name).__set__
    for name in ("integral_rad", "d_filt_rad_s2", "prev_meas_rad_s", "sp_filt_rad_s", "tau_hat_n_m")
)


_PX4_SETTER = getattr(RateControlState, "px4").__set__  # noqa: B009 (the slot's descriptor, typed Any)


def _new_state(integral: Vec3, d_filt: Vec3, prev: Vec3, sp_filt: Vec3, tau_hat: float) -> RateControlState:
    """``RateControlState(...)`` without the frozen ``__init__`` (same object, half the time)."""
    obj = object.__new__(RateControlState)
    s_i, s_d, s_p, s_f, s_t = _STATE_SETTERS
    s_i(obj, integral)
    s_d(obj, d_filt)
    s_p(obj, prev)
    s_f(obj, sp_filt)
    s_t(obj, tau_hat)
    _PX4_SETTER(obj, None)
    return obj


@dataclass(frozen=True, slots=True)
class RateController:
    """One interface for both laws: ``update(state, sp, meas, dt_s, deficit) -> (state, torque)``."""

    law: RateLaw
    inertia_kg_m2: Vec3
    pid: PidRateConfig = field(default_factory=PidRateConfig)
    paper46: Paper46Config = field(default_factory=Paper46Config)
    px4: Px4RateConfig = field(default_factory=lambda: Px4RateConfig())

    def initial_state(self) -> RateControlState:
        return RateControlState(px4=Px4LoopState() if self.law is RateLaw.PX4 else None)

    def update(
        self,
        st: RateControlState,
        rate_sp_frd_rad_s: Vec3,
        rate_frd_rad_s: Vec3,
        dt_s: float,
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
        if not (dt_s > 0.0 and dt_s - dt_s == 0.0):
            raise ValueError(f"dt_s must be > 0 (got {dt_s!r})")
        if self.law is RateLaw.PX4:
            raise ValueError(
                "the px4 law runs at the gyro rate with its own allocation: use sitl.world.advance_px4 "
                "(or px4_rate_step), not RateController.update"
            )
        if self.law is RateLaw.PID:
            return _pid(self, st, rate_sp_frd_rad_s, rate_frd_rad_s, dt_s, torque_deficit_frd_n_m)
        return _paper46(self, st, rate_sp_frd_rad_s, rate_frd_rad_s, dt_s, h_gamma_frd)


def make_rate_controller(
    law: RateLaw | str | enum.Enum,
    inertia_kg_m2: Vec3,
    pid: PidRateConfig | None = None,
    paper46: Paper46Config | None = None,
    px4: Px4RateConfig | None = None,
) -> RateController:
    """The controller for ``law`` ("px4" / "pid" / "paper46", or any enum with that value)."""
    value = law.value if isinstance(law, enum.Enum) else law
    try:
        kind = RateLaw(value)
    except ValueError:
        raise ValueError(
            f"rate_controller must be one of {[k.value for k in RateLaw]} (got {value!r})"
        ) from None
    return RateController(
        kind, inertia_kg_m2, pid or PidRateConfig(), paper46 or Paper46Config(), px4 or Px4RateConfig()
    )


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
    """The PID law: :func:`pid_floats` (which the compiled tick, sitl/kernel.py, runs too)."""
    cfg = ctl.pid
    sp_filt = st.sp_filt_rad_s
    integral, d_filt, f, torque = pid_floats(
        cfg.kp_s, cfg.ki_s2, cfg.kd_s, cfg.kff, cfg.integrator_limit_n_m, cfg.d_cutoff_hz, cfg.ff_tau_s,
        cfg.gyroscopic, ctl.inertia_kg_m2, st.integral_rad, st.d_filt_rad_s2,
        st.prev_meas_rad_s if st.prev_meas_rad_s is not None else meas,
        sp_filt is not None, sp_filt if sp_filt is not None else _ZERO3, sp, meas, dt, deficit,
    )  # fmt: skip
    return _new_state(integral, d_filt, meas, f, st.tau_hat_n_m), torque


def pid_floats(
    kp: Vec3,
    ki_s2: Vec3,
    kd: Vec3,
    kff: Vec3,
    i_lim: Vec3,
    d_cutoff_hz: float,
    ff_tau_s: float,
    gyroscopic: bool,
    inertia_kg_m2: Vec3,
    st_i: Vec3,
    st_d: Vec3,
    prev: Vec3,
    has_filt: bool,
    sp_filt: Vec3,
    sp: Vec3,
    meas: Vec3,
    dt: float,
    deficit: Vec3,
) -> tuple[Vec3, Vec3, Vec3, Vec3]:
    """One step of the PID law on plain floats: (integral, filtered derivative, filtered
    setpoint, torque).  ``prev`` is the previous measured rate (``meas`` on the first step);
    ``sp_filt`` the reference model's state, used when ``has_filt``.  Unrolled over the three
    axes (this runs at 1 kHz); interpreted by :func:`_pid`, compiled unchanged by sitl/kernel.py.
    """
    j0, j1, j2 = inertia_kg_m2
    m0, m1, m2 = meas
    p0, p1, p2 = prev
    inv_dt = 1.0 / dt
    tau = ff_tau_s
    inv_tau = 1.0 / tau
    if not has_filt:
        f0, f1, f2 = sp
    else:
        a = 1.0 - math.exp(-dt * inv_tau)
        q0, q1, q2 = sp_filt
        f0, f1, f2 = q0 + a * (sp[0] - q0), q1 + a * (sp[1] - q1), q2 + a * (sp[2] - q2)
    alpha = 1.0 - math.exp(-2.0 * math.pi * d_cutoff_hz * dt)
    if gyroscopic:
        g0, g1, g2 = (j2 - j1) * m1 * m2, (j0 - j2) * m2 * m0, (j1 - j0) * m0 * m1
    else:
        g0 = g1 = g2 = 0.0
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
    return (i0, i1, i2), (d0, d1, d2), (f0, f1, f2), (t0, t1, t2)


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


# --------------------------------------------------------------------------------- px4
@dataclass(frozen=True, slots=True)
class Px4RateConfig:
    """PX4 1.16's rate-loop parameters, by PX4's names and in PX4's units.

    Gains act on rad/s and give a *normalised* torque (roughly [-1, 1]; PX4's allocation maps
    it to actuator outputs): ``MC_*RATE_P`` per rad/s, ``_I`` per rad, ``_D`` per rad/s^2,
    ``_FF`` per rad/s, each multiplied by ``_K`` (PX4's "parallel form" factor).  ``MC_*R_INT_LIM``
    bound the integrator (normalised torque).  ``MC_YAW_TQ_CUTOFF`` (Hz) low-passes the yaw
    torque, ``IMU_GYRO_CUTOFF`` (Hz) is the second-order Butterworth on the gyro,
    ``IMU_DGYRO_CUTOFF`` (Hz) the first-order filter on the D-term (the derivative of the
    filtered rate); 0 disables a filter, as in PX4.  The loop runs at every gyro sample,
    ``min(sensor_rate_hz, IMU_GYRO_RATEMAX)``: SIH publishes its gyro at its 250 Hz physics
    rate, so 250 Hz.  Defaults: PX4 1.16's (docs/PX4-INNER-LOOP.md).
    """

    MC_ROLLRATE_P: float = 0.15
    MC_ROLLRATE_I: float = 0.2
    MC_ROLLRATE_D: float = 0.003
    MC_ROLLRATE_K: float = 1.0
    MC_ROLLRATE_FF: float = 0.0
    MC_PITCHRATE_P: float = 0.15
    MC_PITCHRATE_I: float = 0.2
    MC_PITCHRATE_D: float = 0.003
    MC_PITCHRATE_K: float = 1.0
    MC_PITCHRATE_FF: float = 0.0
    MC_YAWRATE_P: float = 0.2
    MC_YAWRATE_I: float = 0.1
    MC_YAWRATE_D: float = 0.0
    MC_YAWRATE_K: float = 1.0
    MC_YAWRATE_FF: float = 0.0
    MC_RR_INT_LIM: float = 0.3
    MC_PR_INT_LIM: float = 0.3
    MC_YR_INT_LIM: float = 0.3
    MC_YAW_TQ_CUTOFF: float = 2.0
    IMU_GYRO_CUTOFF: float = 40.0
    IMU_DGYRO_CUTOFF: float = 30.0
    IMU_GYRO_RATEMAX: int = 800
    sensor_rate_hz: float = 250.0  # the simulator's gyro rate (SIH: its physics rate)

    def __post_init__(self) -> None:
        for name in PX4_RATE_PARAM_NAMES:
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be >= 0 and finite (got {v!r})")
        for name in ("MC_ROLLRATE_K", "MC_PITCHRATE_K", "MC_YAWRATE_K"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0 (got {getattr(self, name)!r})")
        if not 50 <= self.IMU_GYRO_RATEMAX <= 8000:
            raise ValueError(f"IMU_GYRO_RATEMAX must be in [50, 8000] Hz (got {self.IMU_GYRO_RATEMAX})")
        _check_pos("sensor_rate_hz", self.sensor_rate_hz)

    @property
    def loop_rate_hz(self) -> float:
        return min(self.sensor_rate_hz, float(self.IMU_GYRO_RATEMAX))


#: The PX4 parameters of :class:`Px4RateConfig` (all REAL32 but IMU_GYRO_RATEMAX).
PX4_RATE_PARAM_NAMES: tuple[str, ...] = (
    *(f"MC_{a}RATE_{g}" for a in ("ROLL", "PITCH", "YAW") for g in ("P", "I", "D", "K", "FF")),
    "MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM", "MC_YAW_TQ_CUTOFF",
    "IMU_GYRO_CUTOFF", "IMU_DGYRO_CUTOFF", "IMU_GYRO_RATEMAX",
)  # fmt: skip


@dataclass(frozen=True, slots=True)
class Px4Coeffs:
    """Everything :func:`px4_rate_step` needs, derived once from a config and the loop period."""

    dt_s: float
    kp: Vec3
    ki: Vec3
    kd: Vec3
    kff: Vec3
    int_lim: Vec3
    lpf: tuple[float, float, float, float, float] | None  # b0, b1, b2, a1, a2 (None: off)
    alpha_d: float  # D-term filter gain per sample (1: off)
    alpha_yaw: float  # yaw torque filter gain per sample (1: off)


def lpf2p_coeffs(sample_hz: float, cutoff_hz: float) -> tuple[float, float, float, float, float] | None:
    """PX4 ``math::LowPassFilter2p``: 2nd-order Butterworth by the prewarped bilinear transform
    (b0, b1, b2, a1, a2); None (pass-through) when the cutoff is 0 or not below Nyquist."""
    if cutoff_hz <= 0.0 or cutoff_hz >= 0.5 * sample_hz:
        return None
    ohm = math.tan(math.pi * cutoff_hz / sample_hz)
    k = 2.0 * math.cos(math.pi / 4.0) * ohm
    c = 1.0 + k + ohm * ohm
    b0 = ohm * ohm / c
    return (b0, 2.0 * b0, b0, 2.0 * (ohm * ohm - 1.0) / c, (1.0 - k + ohm * ohm) / c)


def alpha_filter_gain(dt_s: float, cutoff_hz: float) -> float:
    """PX4 ``AlphaFilter``: y += alpha (x - y), alpha = dt / (dt + 1 / (2 pi f_c)); 1 when off."""
    if cutoff_hz <= 0.0:
        return 1.0
    return dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz))


def px4_coeffs(cfg: Px4RateConfig) -> Px4Coeffs:
    """The loop's gains and filter coefficients at ``cfg.loop_rate_hz`` (K folded into P, I, D)."""
    return _px4_coeffs_cached(cfg)


@functools.lru_cache(maxsize=32)
def _px4_coeffs_cached(cfg: Px4RateConfig) -> Px4Coeffs:
    fs = cfg.loop_rate_hz
    dt = 1.0 / fs
    k = (cfg.MC_ROLLRATE_K, cfg.MC_PITCHRATE_K, cfg.MC_YAWRATE_K)
    p = (cfg.MC_ROLLRATE_P, cfg.MC_PITCHRATE_P, cfg.MC_YAWRATE_P)
    i = (cfg.MC_ROLLRATE_I, cfg.MC_PITCHRATE_I, cfg.MC_YAWRATE_I)
    d = (cfg.MC_ROLLRATE_D, cfg.MC_PITCHRATE_D, cfg.MC_YAWRATE_D)
    return Px4Coeffs(
        dt_s=dt,
        kp=(k[0] * p[0], k[1] * p[1], k[2] * p[2]),
        ki=(k[0] * i[0], k[1] * i[1], k[2] * i[2]),
        kd=(k[0] * d[0], k[1] * d[1], k[2] * d[2]),
        kff=(cfg.MC_ROLLRATE_FF, cfg.MC_PITCHRATE_FF, cfg.MC_YAWRATE_FF),
        int_lim=(cfg.MC_RR_INT_LIM, cfg.MC_PR_INT_LIM, cfg.MC_YR_INT_LIM),
        lpf=lpf2p_coeffs(fs, cfg.IMU_GYRO_CUTOFF),
        alpha_d=alpha_filter_gain(dt, cfg.IMU_DGYRO_CUTOFF),
        alpha_yaw=alpha_filter_gain(dt, cfg.MC_YAW_TQ_CUTOFF),
    )


_NO_SAT = (False, False, False)


@dataclass(frozen=True, slots=True)
class Px4LoopState:
    """Memory of the px4 loop: filters, integrator, allocator feedback and held outputs."""

    lpf_delay: tuple[float, ...] = (0.0,) * 6  # LowPassFilter2p delay elements d1, d2 per axis
    rate_filt_rad_s: Vec3 = _ZERO3  # vehicle_angular_velocity: the filtered gyro
    accel_filt_rad_s2: Vec3 = _ZERO3  # vehicle_angular_acceleration: D-term input
    integral: Vec3 = _ZERO3  # normalised torque, already times I
    yaw_torque: float = 0.0  # low-passed yaw torque
    sat_positive: tuple[bool, bool, bool] = _NO_SAT  # allocator could not give more torque
    sat_negative: tuple[bool, bool, bool] = _NO_SAT
    actuator: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # outputs u_i in [0, 1], held
    steps_to_sample: int = 0  # physics steps until the next gyro sample
    started: bool = False  # filters initialised from a first sample
    motor: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # SIH's lagged rotor outputs in [0, 1]


_I_FACTOR_RATE = math.radians(400.0)


def px4_rate_step(
    k: Px4Coeffs, st: Px4LoopState, sp: Vec3, gyro: Vec3, landed: bool
) -> tuple[Px4LoopState, Vec3]:
    """One gyro sample of PX4's sensors + mc_rate_control: (state, normalised torque).

    1. ``VehicleAngularVelocity``: the gyro through LowPassFilter2p (IMU_GYRO_CUTOFF) is the
       published rate; its backward difference over one sample through an AlphaFilter
       (IMU_DGYRO_CUTOFF) is the angular acceleration.
    2. ``RateControl::update``: torque = P e + I_int - D accel + FF sp, e = sp - rate; the
       integral grows (not when landed) by i_factor I e dt, i_factor = max(0, 1 - (e/400deg)^2),
       with e clipped to 0 in a direction the allocator reported as saturated, and is bounded
       by MC_*R_INT_LIM.
    3. ``MulticopterRateControl``: the yaw torque through an AlphaFilter (MC_YAW_TQ_CUTOFF).

    The state's allocator fields (saturation, actuator, steps) are carried over unchanged.
    tests/sitl/test_px4_loop.py holds a readable per-axis restatement that this must equal.
    """
    lpf = k.lpf
    d, rate, acc, integral, yaw, torque = px4_rate_floats(
        k.dt_s, lpf is not None, lpf if lpf is not None else _NO_LPF, k.alpha_d, k.alpha_yaw, k.kp, k.ki, k.kd,
        k.kff, k.int_lim, st.lpf_delay, st.rate_filt_rad_s, st.accel_filt_rad_s2, st.integral, st.yaw_torque,
        st.sat_positive, st.sat_negative, st.started, sp, gyro, landed,
    )  # fmt: skip
    new = Px4LoopState(
        d, rate, acc, integral, yaw, st.sat_positive, st.sat_negative, st.actuator, st.steps_to_sample, True,
        st.motor,
    )  # fmt: skip
    return new, torque


_NO_LPF = (0.0, 0.0, 0.0, 0.0, 0.0)


def _px4_integrated(
    i: float, e: float, sat_pos: bool, sat_neg: bool, ki: float, lim: float, dt: float
) -> float:
    """One axis of RateControl's integrator: e clipped to 0 towards a saturated side, the
    i_factor, the bound MC_*R_INT_LIM."""
    if sat_pos and e > 0.0:
        e = 0.0
    if sat_neg and e < 0.0:
        e = 0.0
    f = e / _I_FACTOR_RATE
    f = 1.0 - f * f
    v = i + (f if f > 0.0 else 0.0) * ki * e * dt
    return -lim if v < -lim else (lim if v > lim else v)


def px4_rate_floats(
    dt: float,
    has_lpf: bool,
    lpf: tuple[float, float, float, float, float],
    alpha_d: float,
    alpha_yaw: float,
    kp: Vec3,
    ki: Vec3,
    kd: Vec3,
    kff: Vec3,
    int_lim: Vec3,
    d: tuple[float, ...],
    prev: Vec3,
    accel_prev: Vec3,
    integral: Vec3,
    yaw_prev: float,
    sat_pos: tuple[bool, bool, bool],
    sat_neg: tuple[bool, bool, bool],
    started: bool,
    sp: Vec3,
    gyro: Vec3,
    landed: bool,
) -> tuple[tuple[float, ...], Vec3, Vec3, Vec3, float, Vec3]:
    """:func:`px4_rate_step` on plain floats: (filter delays, filtered rate, angular acceleration,
    integral, filtered yaw torque, normalised torque).  Interpreted by px4_rate_step, compiled
    unchanged by sitl/kernel.py."""
    if not started:  # reset the filters to this sample (PX4 ResetFilters)
        if has_lpf:
            b0, b1, b2 = lpf[0], lpf[1], lpf[2]
            s = b0 + b1 + b2
            d = (gyro[0] / s, gyro[0] / s, gyro[1] / s, gyro[1] / s, gyro[2] / s, gyro[2] / s)
        prev = gyro
    if has_lpf:
        b0, b1, b2, a1, a2 = lpf
        x0 = gyro[0] - d[0] * a1 - d[1] * a2
        x1 = gyro[1] - d[2] * a1 - d[3] * a2
        x2 = gyro[2] - d[4] * a1 - d[5] * a2
        r0 = x0 * b0 + d[0] * b1 + d[1] * b2
        r1 = x1 * b0 + d[2] * b1 + d[3] * b2
        r2 = x2 * b0 + d[4] * b1 + d[5] * b2
        d = (x0, d[0], x1, d[2], x2, d[4])
    else:
        r0, r1, r2 = gyro
    ad = alpha_d
    inv_dt = 1.0 / dt
    a0p, a1p, a2p = accel_prev
    acc0 = a0p + ad * ((r0 - prev[0]) * inv_dt - a0p)
    acc1 = a1p + ad * ((r1 - prev[1]) * inv_dt - a1p)
    acc2 = a2p + ad * ((r2 - prev[2]) * inv_dt - a2p)
    e0, e1, e2 = sp[0] - r0, sp[1] - r1, sp[2] - r2
    i0, i1, i2 = integral
    t0 = kp[0] * e0 + i0 - kd[0] * acc0 + kff[0] * sp[0]
    t1 = kp[1] * e1 + i1 - kd[1] * acc1 + kff[1] * sp[1]
    t2 = kp[2] * e2 + i2 - kd[2] * acc2 + kff[2] * sp[2]
    if not landed:
        i0 = _px4_integrated(i0, e0, sat_pos[0], sat_neg[0], ki[0], int_lim[0], dt)
        i1 = _px4_integrated(i1, e1, sat_pos[1], sat_neg[1], ki[1], int_lim[1], dt)
        i2 = _px4_integrated(i2, e2, sat_pos[2], sat_neg[2], ki[2], int_lim[2], dt)
    yaw = yaw_prev + alpha_yaw * (t2 - yaw_prev) if started else t2
    return d, (r0, r1, r2), (acc0, acc1, acc2), (i0, i1, i2), yaw, (t0, t1, yaw)


#: Angular acceleration (rad/s^2) that a normalised torque of 1 gives on PX4 SIH's default
#: airframe (roll/pitch 4 x 0.707 x L_ROLL T_MAX / I = 2.83 N m / 0.025; yaw 4 x Q_MAX / I_ZZ).
SIH_ACCEL_PER_UNIT_TORQUE: Vec3 = (4.0 * math.sqrt(0.5) * 0.2 * 5.0 / 0.025,) * 2 + (4.0 * 0.1 / 0.030,)


def _sig3(x: float) -> float:
    return float(f"{x:.3g}")


def px4_rate_config_scaled(accel_per_unit_torque: Vec3) -> Px4RateConfig:
    """PX4's default gains carried to another airframe: P, I, D per axis scaled by SIH's
    acceleration per unit torque over this airframe's (3 significant digits), so that the rate
    loop has SIH's loop gain (the same crossover, PX4-like) on any inertia and rotor authority.
    Filters, K, FF, integrator limits stay PX4's."""
    base = Px4RateConfig()
    values: dict[str, Any] = {}
    for ax, name in enumerate(("ROLL", "PITCH", "YAW")):
        ratio = SIH_ACCEL_PER_UNIT_TORQUE[ax] / accel_per_unit_torque[ax]
        for g in ("P", "I", "D"):
            key = f"MC_{name}RATE_{g}"
            values[key] = _sig3(getattr(base, key) * ratio)
    return replace(base, **values)
