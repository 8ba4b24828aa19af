"""Platform observer (9): relative position p_hat and platform velocity v_hat_R from measurements of p.

The paper's observer (9) on the relative kinematics (7)-(8), dp/dt = v_R - mu (mu = R_B^I v, the
vehicle's NED velocity):

    dp_hat/dt   = -mu + v_hat_R + K_p (p - p_hat)
    dv_hat_R/dt =  K_v (p - p_hat)                       [+ a_hat_R in the constant-acceleration model]
    da_hat_R/dt =  K_a (p - p_hat)                       [constant-acceleration model only]

with error dynamics (10) s^2 + K_p s + K_v (constant velocity) or s^3 + K_p s^2 + K_v s + K_a
(constant acceleration; 3 w0, 3 w0^2, w0^3 puts a triple pole at -w0). The constant-velocity model
is biased by a_R K_p / K_v in turns (docs/PAPER-MAP.md D23), hence the default.

Discretisation: between measurements the model is integrated exactly (polynomial motion). A
measurement of p is an innovation e = p - p_hat applied as K e T, where T is the time it stands for
(the interval since the previous measurement of the same source, capped so that K_p T <= 1): the
Euler step of (9) with the innovation held over the interval. Continuous sources (GPS difference,
given every step) use T = dt. A vision fix is taken at its exposure time: its innovation is formed
against p_hat propagated back to that time (the vehicle's displacement since then is its
velocity integrated over the recorded steps: smooth, unlike differences of noisy GPS positions),
then applied now (delay compensation). The platform's broadcast GPS velocity, when fresh, pulls v_hat_R
toward it with a first-order time constant (fusion).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

from companion.mathutil import Vec3, frozen_maker, lowpass_gain

_HISTORY_LEN = 32


class ObserverModel(enum.Enum):
    CONSTANT_VELOCITY = "constant-velocity"
    CONSTANT_ACCELERATION = "constant-acceleration"


@dataclass(frozen=True, slots=True)
class ObserverConfig:
    """Gains of (9); defaults: constant-acceleration model with a triple pole at w0 = 2.5 rad/s (the
    upper end of the working set's 2-2.5; why: docs/PAPER-MAP.md D23, docs/RESULTS.md "Observer")."""

    model: ObserverModel = ObserverModel.CONSTANT_ACCELERATION
    k_p_1_s: float = 7.5
    k_v_1_s2: float = 18.75
    k_a_1_s3: float = 15.625
    platform_velocity_tau_s: float = 0.2  # fusion of the platform's broadcast velocity; 0 = ignore it
    max_latency_s: float = 0.25  # older fixes are refused
    max_hold_s: float = 0.1  # the longest interval one measurement's innovation stands for
    innovation_gate_m: float = 3.0  # a larger innovation is refused as an outlier ...
    outliers_before_reset: int = 3  # ... unless this many come in a row: then p_hat jumps to them
    max_platform_accel_m_s2: float = 5.0
    max_platform_speed_m_s: float = 40.0
    # GPS difference (observer_correct_gps): its noise is learnt from the innovations (O1); the
    # correction's poles move from w0 to f w0, f = min(1, gps_full_gain_sigma_m / sigma) (O2); an
    # innovation beyond max(gps_gate_min_m, gps_gate_sigmas sigma) is refused (O3), unless refused
    # innovations persist for gps_reset_s (the platform is elsewhere: p_hat jumps to it)
    gps_noise_tau_s: float = 1.0
    gps_sigma_prior_m: float = (
        0.5  # per receiver, until learnt: plain GPS (pessimistic; RTK is learnt in ~4 s)
    )
    gps_full_gain_sigma_m: float = 0.1
    gps_gate_sigmas: float = 4.0
    gps_gate_min_m: float = 2.0
    gps_reset_s: float = 1.0
    platform_velocity_gate_m_s: float = 3.0  # a broadcast velocity this far from v_hat_R is refused

    def __post_init__(self) -> None:
        for name in ("k_p_1_s", "k_v_1_s2", "innovation_gate_m", "max_platform_accel_m_s2"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0 (got {getattr(self, name)})")
        if self.model is ObserverModel.CONSTANT_ACCELERATION and not self.k_a_1_s3 > 0.0:
            raise ValueError(
                f"k_a_1_s3 must be > 0 for the constant-acceleration model (got {self.k_a_1_s3})"
            )
        if self.k_a_1_s3 < 0.0:
            raise ValueError(f"k_a_1_s3 must be >= 0 (got {self.k_a_1_s3})")
        # Routh-Hurwitz for s^3 + Kp s^2 + Kv s + Ka: Kp Kv > Ka.
        if (
            self.model is ObserverModel.CONSTANT_ACCELERATION
            and not self.k_p_1_s * self.k_v_1_s2 > self.k_a_1_s3
        ):
            raise ValueError(
                f"unstable gains: need k_p_1_s * k_v_1_s2 > k_a_1_s3 (got {self.k_p_1_s} * {self.k_v_1_s2} "
                f"<= {self.k_a_1_s3})"
            )
        if self.platform_velocity_tau_s < 0.0:
            raise ValueError(f"platform_velocity_tau_s must be >= 0 (got {self.platform_velocity_tau_s})")
        if self.outliers_before_reset < 1:
            raise ValueError(f"outliers_before_reset must be >= 1 (got {self.outliers_before_reset})")
        if not 0.0 < self.max_hold_s <= 1.0:
            raise ValueError(f"max_hold_s must be in (0, 1] s (got {self.max_hold_s})")
        if not 0.0 < self.max_latency_s <= 1.0:
            raise ValueError(f"max_latency_s must be in (0, 1] s (got {self.max_latency_s})")

    @staticmethod
    def from_bandwidth(
        w0_rad_s: float, model: ObserverModel = ObserverModel.CONSTANT_ACCELERATION
    ) -> ObserverConfig:
        """Gains placing all poles of (10) at -w0 (CV: critically damped s^2 + 2 w0 s + w0^2)."""
        if model is ObserverModel.CONSTANT_VELOCITY:
            return ObserverConfig(model=model, k_p_1_s=2 * w0_rad_s, k_v_1_s2=w0_rad_s**2, k_a_1_s3=0.0)
        return ObserverConfig(
            model=model, k_p_1_s=3 * w0_rad_s, k_v_1_s2=3 * w0_rad_s**2, k_a_1_s3=w0_rad_s**3
        )


@dataclass(frozen=True, slots=True)
class ObserverState:
    """Estimates p_hat (m), v_hat_R, a_hat_R (NED), and the bookkeeping for the measurements."""

    t_s: float
    p_hat_ned_m: Vec3
    v_hat_r_ned_m_s: Vec3
    a_hat_r_ned_m_s2: Vec3
    t_last_fix_s: float  # exposure time of the last accepted vision fix (-inf: none yet)
    # the vehicle's recent dead-reckoned displacement (t, n, e, d) = integral of mu, newest last
    history: tuple[tuple[float, float, float, float], ...]
    resets: int = 0  # re-initialisations by the innovation gate
    outliers: int = 0  # measurements refused in a row
    gps_noise_m2: float = 0.0  # running mean of the GPS innovations' squared norm (observer_correct_gps)
    gps_outlier_since_s: float | None = None  # GPS innovations beyond the gate since then
    gps_refused: int = 0  # GPS samples refused by the gate (steps)


_make_state = frozen_maker(ObserverState)  # ObserverState(...) without the frozen __init__'s cost


def observer_start(t_s: float, p_rel_ned_m: Vec3, v_platform_ned_m_s: Vec3 | None = None) -> ObserverState:
    """Start the observer at a measurement of p (v_hat_R from the platform's velocity if known, else 0)."""
    v = v_platform_ned_m_s if v_platform_ned_m_s is not None else (0.0, 0.0, 0.0)
    return ObserverState(
        t_s=t_s,
        p_hat_ned_m=p_rel_ned_m,
        v_hat_r_ned_m_s=v,
        a_hat_r_ned_m_s2=(0.0, 0.0, 0.0),
        t_last_fix_s=-math.inf,
        history=((t_s, 0.0, 0.0, 0.0),),
    )


def observer_predict(cfg: ObserverConfig, st: ObserverState, t_s: float, mu_ned_m_s: Vec3) -> ObserverState:
    """Integrate the model part of (9) from st.t_s to t_s: dp = v_R - mu, dv_R = a_R, da_R = 0.

    The vehicle velocity mu is held over the step (zero-order hold). A non-increasing t_s leaves the
    estimate unchanged (repeated samples).
    """
    dt = t_s - st.t_s
    if not dt > 0.0:
        return st
    px, py, pz = st.p_hat_ned_m
    vx, vy, vz = st.v_hat_r_ned_m_s
    ax, ay, az = st.a_hat_r_ned_m_s2
    if cfg.model is ObserverModel.CONSTANT_ACCELERATION:
        h2 = 0.5 * dt * dt
        px += (vx - mu_ned_m_s[0]) * dt + ax * h2
        py += (vy - mu_ned_m_s[1]) * dt + ay * h2
        pz += (vz - mu_ned_m_s[2]) * dt + az * h2
        vx += ax * dt
        vy += ay * dt
        vz += az * dt
    else:
        px += (vx - mu_ned_m_s[0]) * dt
        py += (vy - mu_ned_m_s[1]) * dt
        pz += (vz - mu_ned_m_s[2]) * dt
    hist = st.history
    _, sx, sy, sz = hist[-1]
    if len(hist) >= _HISTORY_LEN:
        hist = hist[1:]
    hist = (*hist, (t_s, sx + mu_ned_m_s[0] * dt, sy + mu_ned_m_s[1] * dt, sz + mu_ned_m_s[2] * dt))
    return _make_state(
        t_s,
        (px, py, pz),
        _cap_speed(cfg, (vx, vy, vz)),
        st.a_hat_r_ned_m_s2,
        st.t_last_fix_s,
        hist,
        st.resets,
        st.outliers,
        st.gps_noise_m2,
        st.gps_outlier_since_s,
        st.gps_refused,
    )


def observer_correct(
    cfg: ObserverConfig, st: ObserverState, p_meas_ned_m: Vec3, hold_s: float
) -> ObserverState:
    """Apply the innovation of a measurement of p taken now (st.t_s), held over ``hold_s`` seconds."""
    e = (
        p_meas_ned_m[0] - st.p_hat_ned_m[0],
        p_meas_ned_m[1] - st.p_hat_ned_m[1],
        p_meas_ned_m[2] - st.p_hat_ned_m[2],
    )
    return _apply_innovation(cfg, st, e, hold_s, p_meas_ned_m)


def observer_correct_delayed(
    cfg: ObserverConfig, st: ObserverState, t_meas_s: float, p_meas_ned_m: Vec3
) -> ObserverState:
    """Apply a vision fix taken at exposure time ``t_meas_s`` <= st.t_s (delay compensation).

    p_hat at t_meas is reconstructed as p_hat(now) - [p_R(now) - p_R(t_meas)] + [p_Q(now) - p_Q(t_meas)]
    with the platform's displacement from the model and the vehicle's from its recorded positions.
    Fixes older than ``max_latency_s``, from the future, or not newer than the last one are refused
    (returned unchanged).
    """
    lag = st.t_s - t_meas_s
    if not (-1e-9 <= lag <= cfg.max_latency_s) or not t_meas_s > st.t_last_fix_s:
        return st
    lag = max(lag, 0.0)
    qx, qy, qz = _vehicle_position_at(st.history, t_meas_s)
    nx, ny, nz = st.history[-1][1:]
    vx, vy, vz = st.v_hat_r_ned_m_s
    ax, ay, az = st.a_hat_r_ned_m_s2 if cfg.model is ObserverModel.CONSTANT_ACCELERATION else (0.0, 0.0, 0.0)
    h2 = 0.5 * lag * lag
    # p_R(now) - p_R(t_meas) ~ v_now lag - a lag^2 / 2 (v_now is the velocity at the end of the interval)
    back = (
        st.p_hat_ned_m[0] - (vx * lag - ax * h2) + (nx - qx),
        st.p_hat_ned_m[1] - (vy * lag - ay * h2) + (ny - qy),
        st.p_hat_ned_m[2] - (vz * lag - az * h2) + (nz - qz),
    )
    e = (p_meas_ned_m[0] - back[0], p_meas_ned_m[1] - back[1], p_meas_ned_m[2] - back[2])
    hold = t_meas_s - st.t_last_fix_s
    # the measurement propagated to now, used only when the gate re-initialises p_hat
    now_meas = (st.p_hat_ned_m[0] + e[0], st.p_hat_ned_m[1] + e[1], st.p_hat_ned_m[2] + e[2])
    if not math.isfinite(hold):
        # first fix of this source: take its position, keep the velocity (hand-over from GPS),
        # unless it is an outlier (the same gate as every other measurement)
        far = e[0] * e[0] + e[1] * e[1] + e[2] * e[2] > cfg.innovation_gate_m**2
        if far and st.outliers + 1 < cfg.outliers_before_reset:
            return replace(st, outliers=st.outliers + 1)
        return replace(st, p_hat_ned_m=now_meas, t_last_fix_s=t_meas_s, outliers=0)
    out = _apply_innovation(cfg, st, e, hold, now_meas)
    return replace(out, t_last_fix_s=t_meas_s)


def observer_correct_gps(
    cfg: ObserverConfig, st: ObserverState, p_meas_ned_m: Vec3, dt_s: float
) -> ObserverState:
    """Apply the GPS difference p = p_R - p_Q (given every step, held between GPS samples).

    (O1) sigma^2 = running mean of |e|^2 / 3 over gps_noise_tau_s (innovations inside the gate);
    (O2) the correction of (9) with its poles at f w0: K_p f, K_v f^2, K_a f^3,
         f = min(1, gps_full_gain_sigma_m / sigma) (plain GPS is 0.5-2 m: a full-gain observer
         passes that noise on to v_hat_R and a_hat_R, i.e. to the controller's feed-forward);
    (O3) |e| > max(gps_gate_min_m, gps_gate_sigmas sqrt(3) sigma): refused, unless refusals have
         lasted gps_reset_s (then p_hat jumps to the measurement, as the vision gate does).
    """
    e = (
        p_meas_ned_m[0] - st.p_hat_ned_m[0],
        p_meas_ned_m[1] - st.p_hat_ned_m[1],
        p_meas_ned_m[2] - st.p_hat_ned_m[2],
    )
    e2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    if st.gps_noise_m2 == 0.0:  # not learnt yet: the prior, two receivers in three axes
        st = replace(st, gps_noise_m2=6.0 * cfg.gps_sigma_prior_m**2)
    sigma2 = st.gps_noise_m2 / 3.0
    gate = max(cfg.gps_gate_min_m, cfg.gps_gate_sigmas * math.sqrt(st.gps_noise_m2))
    t = st.t_s
    if e2 > gate * gate:
        since = st.gps_outlier_since_s if st.gps_outlier_since_s is not None else t
        if t - since < cfg.gps_reset_s:
            return replace(st, gps_outlier_since_s=since, gps_refused=st.gps_refused + 1)
        return replace(
            st, p_hat_ned_m=p_meas_ned_m, a_hat_r_ned_m_s2=(0.0, 0.0, 0.0), resets=st.resets + 1,
            gps_outlier_since_s=None, gps_noise_m2=e2,
        )  # fmt: skip
    noise = st.gps_noise_m2 + (e2 - st.gps_noise_m2) * lowpass_gain(dt_s, cfg.gps_noise_tau_s)
    sigma = math.sqrt(sigma2) if sigma2 > 0.0 else 0.0
    f = 1.0 if sigma <= cfg.gps_full_gain_sigma_m else cfg.gps_full_gain_sigma_m / sigma
    scaled = (
        replace(cfg, k_p_1_s=cfg.k_p_1_s * f, k_v_1_s2=cfg.k_v_1_s2 * f * f, k_a_1_s3=cfg.k_a_1_s3 * f**3)
        if f < 1.0
        else cfg
    )
    out = _apply_innovation(
        scaled, replace(st, gps_noise_m2=noise, gps_outlier_since_s=None), e, dt_s, p_meas_ned_m
    )
    return out


def observer_fuse_platform_velocity(
    cfg: ObserverConfig, st: ObserverState, v_platform_ned_m_s: Vec3, dt_s: float
) -> ObserverState:
    """Pull v_hat_R toward the platform's broadcast GPS velocity with time constant platform_velocity_tau_s."""
    if cfg.platform_velocity_tau_s <= 0.0 or not dt_s > 0.0:
        return st
    v0 = st.v_hat_r_ned_m_s
    dvx, dvy, dvz = (
        v_platform_ned_m_s[0] - v0[0],
        v_platform_ned_m_s[1] - v0[1],
        v_platform_ned_m_s[2] - v0[2],
    )
    if dvx * dvx + dvy * dvy + dvz * dvz > cfg.platform_velocity_gate_m_s**2:
        return st  # an implausible broadcast velocity: refused (the innovation gate on velocity)
    g = lowpass_gain(dt_s, cfg.platform_velocity_tau_s)
    v = st.v_hat_r_ned_m_s
    v_new = (
        v[0] + (v_platform_ned_m_s[0] - v[0]) * g,
        v[1] + (v_platform_ned_m_s[1] - v[1]) * g,
        v[2] + (v_platform_ned_m_s[2] - v[2]) * g,
    )
    return _make_state(
        st.t_s, st.p_hat_ned_m, v_new, st.a_hat_r_ned_m_s2, st.t_last_fix_s, st.history, st.resets, st.outliers,
        st.gps_noise_m2, st.gps_outlier_since_s, st.gps_refused,
    )  # fmt: skip


def _apply_innovation(
    cfg: ObserverConfig, st: ObserverState, e: Vec3, hold_s: float, p_now: Vec3
) -> ObserverState:
    if e[0] * e[0] + e[1] * e[1] + e[2] * e[2] > cfg.innovation_gate_m**2:
        if st.outliers + 1 < cfg.outliers_before_reset:
            return replace(st, outliers=st.outliers + 1)  # refused
        return replace(
            st, p_hat_ned_m=p_now, a_hat_r_ned_m_s2=(0.0, 0.0, 0.0), resets=st.resets + 1, outliers=0
        )
    # K_p T <= 1 keeps the held-innovation update a contraction after a long gap.
    t = min(max(hold_s, 0.0), cfg.max_hold_s, 1.0 / cfg.k_p_1_s)
    kp, kv = cfg.k_p_1_s * t, cfg.k_v_1_s2 * t
    p, v, a = st.p_hat_ned_m, st.v_hat_r_ned_m_s, st.a_hat_r_ned_m_s2
    p_new = (p[0] + kp * e[0], p[1] + kp * e[1], p[2] + kp * e[2])
    v_new = _cap_speed(cfg, (v[0] + kv * e[0], v[1] + kv * e[1], v[2] + kv * e[2]))
    if cfg.model is ObserverModel.CONSTANT_ACCELERATION:
        ka = cfg.k_a_1_s3 * t
        a_new = (a[0] + ka * e[0], a[1] + ka * e[1], a[2] + ka * e[2])
        n = math.sqrt(a_new[0] ** 2 + a_new[1] ** 2 + a_new[2] ** 2)
        if n > cfg.max_platform_accel_m_s2:
            s = cfg.max_platform_accel_m_s2 / n
            a_new = (a_new[0] * s, a_new[1] * s, a_new[2] * s)
    else:
        a_new = a
    return _make_state(
        st.t_s, p_new, v_new, a_new, st.t_last_fix_s, st.history, st.resets, 0,
        st.gps_noise_m2, st.gps_outlier_since_s, st.gps_refused,
    )  # fmt: skip


def _cap_speed(cfg: ObserverConfig, v: Vec3) -> Vec3:
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if n <= cfg.max_platform_speed_m_s:
        return v
    s = cfg.max_platform_speed_m_s / n
    return (v[0] * s, v[1] * s, v[2] * s)


def _vehicle_position_at(history: tuple[tuple[float, float, float, float], ...], t_s: float) -> Vec3:
    """Linear interpolation of the recorded vehicle position at t_s (clamped to the record)."""
    if t_s <= history[0][0]:
        return history[0][1:]
    for i in range(len(history) - 1, 0, -1):
        t0 = history[i - 1][0]
        if t0 <= t_s:
            a, b = history[i - 1], history[i]
            span = b[0] - a[0]
            w = min((t_s - t0) / span, 1.0) if span > 0.0 else 1.0
            return (a[1] + (b[1] - a[1]) * w, a[2] + (b[2] - a[2]) * w, a[3] + (b[3] - a[3]) * w)
    return history[-1][1:]
