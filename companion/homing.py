"""Adaptive backstepping + dynamic-surface homing controller: translational (17)-(30), attitude (31)-(43).

Input: the tracking error p_e = p_Q - p_t (NED, m), the feed-forward velocity/acceleration of the
target (observer v_hat_R, a_hat_R plus the guidance's dp_rt/dt, d2p_rt/dt2), the vehicle's NED
velocity mu, attitude and body rates. Output: collective thrust T (N) and the body-rate setpoint
alpha_hat_g = [alpha_hat_R; alpha_hat_r] (rad/s, FRD), the DSC-filtered outputs of (35)/(42), for
the autopilot's rate loop (docs/PAPER-MAP.md D25).

Corrections and decisions (docs/PAPER-MAP.md, section 3): near-side target and corrected signs are
upstream (guidance); (19) with the derivative; (28) with +Lambda Y^T mu_e and Y sigma = R sigma_b
(f_D in {B}, sigma_b in m/s^2); DSC filter 1 runs on xi (D12); (39)/(41)/(43) with the corrected
yaw kinematics; h_p(t) = e^{-alpha t} + h_min (D21); Gamma a 9x9 (scalar) matrix (D20); every
filter discretised exactly (1 - exp(-dt/kappa)) and initialised to its input; saturations of the
tracking error, velocity feedback, zeta_3, tilt, thrust and rates are applied before use;
adaptation is gated by the tracking error, frozen while any saturation is active, and leaked.
dmu*/dt is the known target acceleration plus a dirty derivative of the feedback part of mu*.

Three departures from the printed structure, each found necessary in closed loop with a real
(lagging) rate loop, each a config key that restores the printed form:

* The (T/m) mu_e cross term of (37) (``cross_term_gain``, default 0; 1 = as printed). It exists to
  cancel a Lyapunov cross term under *perfect* rate tracking; with the autopilot's rate loop in
  between it closes a fast velocity-tilt loop (T/m ~ 10 rad/s per m/s of velocity error); what
  each gain does on the paper mission: docs/RESULTS.md, "Homing departures".
* The feedback part of mu* starts at the vehicle's own velocity relative to the target and slews
  at ``mu_star_accel_max_m_s2`` (1.5 m/s^2; ``search_accel_max_m_s2`` = 3 while searching):
  a downward camera tilts away from the pad when the vehicle accelerates toward it, so a
  bang-bang start loses the target it has just acquired.
* The k1 th_p term of (27) is capped at ``backstep_accel_max_m_s2`` (1 m/s^2): far from the
  target it adds k1^2 |e| of acceleration demand on top of K_mu mu_e.

Everything is plain floats: this runs at 100 Hz inside Python. homing_step is six stages, one per
equation group, each a pure function returning a frozen record; inside them the exact filter gain
1 - exp(-dt/kappa) (companion/mathutil.py lowpass_gain; every kappa > 0 by HomingConfig) and the
clips are written out in line, which pays for the stages' calls.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from companion.mathutil import Vec3, frozen_maker

_INF = math.inf
_PI = math.pi
_TWO_PI = 2.0 * math.pi  # as companion/mathutil.py's wrap_pi


@dataclass(frozen=True, slots=True)
class AirframeConfig:
    """What the controllers assume about the vehicle: [companion] mass_kg (shared with the daemon,
    which normalises the thrust with it) and g = 9.8 m/s^2 (the paper's value)."""

    mass_kg: float = 1.1
    gravity_m_s2: float = 9.8

    def __post_init__(self) -> None:
        if not self.mass_kg > 0.0:
            raise ValueError(f"mass_kg must be > 0 (got {self.mass_kg})")
        if not 5.0 < self.gravity_m_s2 < 15.0:
            raise ValueError(f"gravity_m_s2 must be in (5, 15) (got {self.gravity_m_s2})")


def _cap_norm(x: float, y: float, z: float, n_max: float) -> tuple[float, float, float, bool]:
    """(x, y, z) scaled to a norm of at most n_max; True when it acted."""
    n = math.sqrt(x * x + y * y + z * z)
    if n > n_max:
        s = n_max / n
        return x * s, y * s, z * s, True
    return x, y, z, False


def _cap_apart(x: float, y: float, z: float, h_max: float, v_max: float) -> tuple[float, float, float, bool]:
    """(x, y) scaled to a norm of at most h_max and z clipped to [-v_max, v_max]; True when either acted."""
    capped = False
    n = math.sqrt(x * x + y * y)
    if n > h_max:
        s = h_max / n
        x, y, capped = x * s, y * s, True
    if abs(z) > v_max:
        z, capped = math.copysign(v_max, z), True
    return x, y, z, capped


def _positive(v: float) -> bool:
    return v > 0.0


def _nonnegative(v: float) -> bool:
    return v >= 0.0


def _below_right_angle(v: float) -> bool:
    return 0.0 < v < 90.0


def _require(cfg: object, names: tuple[str, ...], ok: Callable[[float], bool], what: str) -> None:
    """ValueError naming the first of ``names`` whose value fails ``ok`` (NaN fails every test)."""
    for name in names:
        v = getattr(cfg, name)
        if not ok(v):
            raise ValueError(f"{name} must be {what} (got {v})")


@dataclass(frozen=True, slots=True)
class HomingConfig:
    """Gains and limits; defaults are the working set (docs/PAPER-MAP.md, section 4) ([companion.homing])."""

    k1_1_s: float = 1.0
    k2: float = 0.5
    k_mu_1_s: tuple[float, float, float] = (4.0, 4.0, 4.0)
    k3_1_s: float = 8.0
    k4_1_s: float = 3.0
    kappa1_s: float = 0.05  # DSC filter 1 (xi)
    kappa2_s: float = 0.02  # DSC filter 2 (alpha_R)
    kappa3_s: float = 0.2  # yaw reference filter 3
    kappa4_s: float = 0.02  # DSC filter 4 (alpha_r)
    mu_star_tau_s: float = 0.1  # dirty derivative of mu*'s feedback part
    # slew limit of mu*'s feedback part (0 = none, as printed): gentle near the platform, because a
    # downward camera tilts *away* from the pad when the vehicle accelerates toward it
    mu_star_accel_max_m_s2: float = 1.5
    search_accel_max_m_s2: float = 1.5  # the same while searching on GPS (ref.search); 3 swung the tilt by 30 deg through a PX4-slow rate loop
    backstep_accel_max_m_s2: float = 1.0  # cap of the k1 th_p term of (27)
    gamma: float = 1.0  # Gamma = gamma I9, (19)
    theta_max_m_s: float = 2.0  # projection of each Theta_hat entry
    theta_leak_1_s: float = 0.0
    lambda_sigma: float = 1.0  # Lambda = lambda I3, (28)
    sigma_max_m_s2: float = 8.0  # PX4 SIH's 1 N/(m/s) drag on 1 kg at 7 m/s is 7 m/s^2
    sigma_adapt_speed_error_m_s: float = 3.0  # sigma_hat adapts while |mu_e| is below this
    rho_max_m_s: float = 0.5
    rho_leak_1_s: float = 0.05
    h_alpha_1_s: float = 0.1  # h_p(t) = e^{-alpha t} + h_min
    h_min_m2_s2: float = 0.25
    adapt_error_m: float = 1.0  # adaptation only while |p_Q - p_t| is below this
    position_error_cap_m: float = 5.0  # |p_Q - p_t| capped inside th_p
    max_feedback_speed_m_s: float = 3.0  # |mu* - feed-forward| cap
    search_feedback_speed_m_s: float = 5.0  # the same cap while searching on GPS (ref.search)
    tilt_max_deg: float = 35.0
    search_tilt_max_deg: float = 33.0  # while searching on GPS: 2 deg below the acceptance bound of 35, for the inner loop's overshoot (docs/GAINS.md, "Drag")
    zeta3_min_g: float = 0.2
    zeta3_max_g: float = 2.0
    thrust_min_g: float = 0.05  # T in [thrust_min_g, thrust_max_g] m g
    thrust_max_g: float = 2.0
    rate_max_rad_s: float = 4.0
    cross_term_gain: float = 0.0  # scale of the (T/m) mu_e cross term in (37); 1 = as printed (see below)
    cross_term_max_rad_s: float = 1.0  # clip of that term (docs/PAPER-MAP.md D24)
    basis_w_rad_s: float = 0.2  # Pi(t): w = [sin wt, cos wt, 1]
    use_basis: bool = True  # Pi^T Theta_hat as a residual corrector
    use_observer_feedforward: bool = True  # v_hat_R + dp_rt/dt (and accelerations) in mu*
    use_xi_dot_feedforward: bool = True  # dxi_hat/dt in (37)

    def __post_init__(self) -> None:
        positive = (
            "k1_1_s",
            "k3_1_s",
            "k4_1_s",
            "kappa1_s",
            "kappa2_s",
            "kappa3_s",
            "kappa4_s",
            "mu_star_tau_s",
        )
        _require(self, positive, _positive, "> 0")
        for i, k in enumerate(self.k_mu_1_s):
            if not k > 0.0:
                raise ValueError(f"k_mu_1_s[{i}] must be > 0 (got {k})")
        nonneg = (
            "k2",
            "mu_star_accel_max_m_s2",
            "search_accel_max_m_s2",
            "gamma",
            "theta_max_m_s",
            "theta_leak_1_s",
            "lambda_sigma",
            "sigma_max_m_s2",
            "rho_max_m_s",
            "rho_leak_1_s",
            "h_alpha_1_s",
            "h_min_m2_s2",
        )
        _require(self, nonneg, _nonnegative, ">= 0")
        limits = (
            "backstep_accel_max_m_s2",
            "adapt_error_m",
            "position_error_cap_m",
            "max_feedback_speed_m_s",
            "search_feedback_speed_m_s",
            "rate_max_rad_s",
        )
        _require(self, limits, _positive, "> 0")
        _require(self, ("tilt_max_deg", "search_tilt_max_deg"), _below_right_angle, "in (0, 90)")
        _require(self, ("sigma_adapt_speed_error_m_s",), _positive, "> 0")
        if not 0.0 < self.zeta3_min_g < self.zeta3_max_g:
            raise ValueError(
                f"need 0 < zeta3_min_g < zeta3_max_g (got {self.zeta3_min_g}, {self.zeta3_max_g})"
            )
        if not 0.0 <= self.thrust_min_g < self.thrust_max_g:
            raise ValueError(
                f"need 0 <= thrust_min_g < thrust_max_g (got {self.thrust_min_g}, {self.thrust_max_g})"
            )
        _require(self, ("cross_term_gain", "cross_term_max_rad_s"), _nonnegative, ">= 0")


def paper_literal_homing() -> HomingConfig:
    """The printed gains of Section IV (k1..k4 = 2, 2, 10, 10; kappa_i = 5 s; K_mu = 10; Gamma = 100;
    h_p -> 0; no bound or leakage on rho_hat; no gating; no feed-forward but the basis; the (37)
    cross term unclipped). Only the equations' typo fixes stay. It does not fly (docs/PAPER-MAP.md, section 4)."""
    return HomingConfig(
        k1_1_s=2.0,
        k2=2.0,
        k_mu_1_s=(10.0, 10.0, 10.0),
        k3_1_s=10.0,
        k4_1_s=10.0,
        kappa1_s=5.0,
        kappa2_s=5.0,
        kappa3_s=5.0,
        kappa4_s=5.0,
        gamma=100.0,
        theta_max_m_s=1e9,
        rho_max_m_s=1e9,
        rho_leak_1_s=0.0,
        h_min_m2_s2=0.0,
        adapt_error_m=1e9,
        position_error_cap_m=1e9,
        max_feedback_speed_m_s=1e9,
        search_feedback_speed_m_s=1e9,
        cross_term_gain=1.0,
        cross_term_max_rad_s=_INF,
        sigma_adapt_speed_error_m_s=_INF,
        mu_star_accel_max_m_s2=0.0,
        search_accel_max_m_s2=0.0,
        backstep_accel_max_m_s2=_INF,
        use_observer_feedforward=False,
    )


@dataclass(frozen=True, slots=True)
class VehicleSample:
    """The vehicle as the autopilot reports it: NED velocity mu, ZYX Euler angles, FRD body rates,
    and R_B^I (row-major 9-tuple, computed once per step from the angles)."""

    mu_ned_m_s: Vec3
    euler_rad: Vec3
    rate_frd_rad_s: Vec3
    r_b_i: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class TrackingReference:
    """What to track: p_e = p_Q - p_t (NED), target velocity/acceleration feed-forward, yaw reference.

    ``adapt``: the path adaptation (rho_hat (18), Theta_hat (19)) allowed (the supervisor's say: it
    winds up while homing); the disturbance estimate sigma_hat (28) adapts in every phase, within the
    same error/saturation gate. ``level``: hold the attitude level and ignore the translational
    loop (landed). ``search``: far from the platform on GPS (the faster speed cap applies)."""

    p_e_ned_m: Vec3
    v_ff_ned_m_s: Vec3
    a_ff_ned_m_s2: Vec3
    yaw_ref_rad: float
    adapt: bool = True
    level: bool = False
    search: bool = False
    envelope: float = 1.0  # (E1) of companion/entry.py: scales tan(tilt_max), rate, slew and speed limits


@dataclass(frozen=True, slots=True)
class HomingState:
    """Filter and adaptive states. ``fresh``: the next step initialises every filter to its input."""

    t0_s: float
    fresh: bool
    xi_hat: tuple[float, float]
    alpha_hat: Vec3
    psi_hat_c_rad: float
    fb_s: Vec3  # feedback part of mu* after the acceleration (slew) limit
    fb_f: Vec3  # its low-pass (dirty derivative)
    rho_hat_m_s: float
    theta_hat: tuple[float, ...]  # 9 entries: [w1 axis x,y,z, w2 x,y,z, w3 x,y,z]
    sigma_hat_frd_m_s2: Vec3


@dataclass(frozen=True, slots=True)
class ControlCommand:
    """Controller output plus the internal signals the paper plots (Figs. 5, 7, 8)."""

    thrust_n: float
    rate_frd_rad_s: Vec3
    th_p_m_s: Vec3
    mu_star_ned_m_s: Vec3
    mu_e_ned_m_s: Vec3
    rb3e: tuple[float, float]
    psi_e_rad: float
    alpha_cmd_rad_s: Vec3  # before filters 2/4
    saturated: bool


def homing_start(t_s: float, yaw_rad: float, previous: HomingState | None = None) -> HomingState:
    """A controller whose filters initialise on the next step; adaptive estimates carry over if given."""
    if previous is not None:
        return HomingState(
            t_s,
            True,
            previous.xi_hat,
            previous.alpha_hat,
            previous.psi_hat_c_rad,
            previous.fb_s,
            previous.fb_f,
            previous.rho_hat_m_s,
            previous.theta_hat,
            previous.sigma_hat_frd_m_s2,
        )
    z3 = (0.0, 0.0, 0.0)
    return HomingState(t_s, True, (0.0, 0.0), z3, yaw_rad, z3, z3, 0.0, (0.0,) * 9, z3)


@dataclass(frozen=True, slots=True)
class VelocityReference:
    """Stage (17)-(19): th_p, the feedback part of mu* (after its caps and slew limit), mu* and dmu*/dt."""

    th_p_m_s: Vec3
    th_p_sq_m2_s2: float  # |th_p|^2
    den_m_s: float  # sqrt(h_p + |th_p|^2), the robust term's denominator (17)/(18)
    basis: tuple[float, float]  # w1, w2 of Pi(t) (w3 = 1)
    fb_s: Vec3  # feedback part of mu* after the slew limit (the next state's fb_s)
    fb_f: Vec3  # its low-pass (the next state's fb_f)
    mu_star_ned_m_s: Vec3
    dmu_star_ned_m_s2: Vec3
    capped: bool  # the position error or the feedback speed cap acted
    slewed: bool  # the slew limit of mu*'s feedback part acted


@dataclass(frozen=True, slots=True)
class ThrustDemand:
    """Stage (23)/(27)/(29)-(30): mu_e, the clamped zeta turned into T and xi."""

    mu_e_ned_m_s: Vec3
    thrust_n: float
    xi: tuple[float, float]  # desired [R13, R23]
    act_sat: bool  # zeta_3, tilt or thrust limit acted


@dataclass(frozen=True, slots=True)
class TiltRates:
    """Stage (26)/(33)/(37): DSC filter 1 on xi, Rb3e and alpha_R (before the rate limit)."""

    xi_hat: tuple[float, float]
    rb3e: tuple[float, float]
    alpha_rp_rad_s: tuple[float, float]  # alpha_R = [p, q] demand


@dataclass(frozen=True, slots=True)
class YawRate:
    """Stage (40)-(43): filter 3's output psi_hat_c, psi_e and alpha_r (before the rate limit)."""

    psi_hat_c_rad: float
    psi_e_rad: float
    alpha_r_rad_s: float


@dataclass(frozen=True, slots=True)
class RateSetpoint:
    """Stage (35)/(42): the rate-limited demand and its DSC filters 2 and 4 (the setpoint)."""

    alpha_cmd_rad_s: Vec3  # before filters 2/4
    alpha_hat_rad_s: Vec3


@dataclass(frozen=True, slots=True)
class Adaptation:
    """Stage (18), (19), (28): the advanced adaptive estimates."""

    rho_hat_m_s: float
    theta_hat: tuple[float, ...]
    sigma_hat_frd_m_s2: Vec3


def velocity_reference(
    cfg: HomingConfig, st: HomingState, t_s: float, dt_s: float, ref: TrackingReference, mu: Vec3
) -> VelocityReference:
    """(17): th_p = k1 (p_Q - p_t), |p_Q - p_t| capped; mu* = feed-forward - th_p
    - rho_hat th_p / sqrt(h_p + |th_p|^2) + Pi^T Theta_hat, its feedback part capped and slewed;
    dmu*/dt = target acceleration + a dirty derivative of the feedback part."""
    mux, muy, muz = mu
    fresh = st.fresh
    slewed = False
    ex, ey, ez = ref.p_e_ned_m
    # while searching, the cap lets k1 |e| reach the search speed cap (a low k1, from the gain rule,
    # would otherwise cap the closing speed at k1 position_error_cap_m). While searching, horizontal
    # and vertical are capped apart, as PX4's position controller limits them: a chase tens of metres
    # away must not scale the height error down with the horizontal one (it flew the vehicle down to
    # 0.65 m). Near the target (HOMING on) the norm is capped: the approach stays on the straight
    # line to the target, along which the camera sees the pad (a faster climb lost it).
    if ref.search:
        cap = max(cfg.position_error_cap_m, cfg.search_feedback_speed_m_s / cfg.k1_1_s)
        ex, ey, ez, capped = _cap_apart(ex, ey, ez, cap, cfg.position_error_cap_m)
    else:
        ex, ey, ez, capped = _cap_norm(ex, ey, ez, cfg.position_error_cap_m)
    k1 = cfg.k1_1_s
    thx, thy, thz = k1 * ex, k1 * ey, k1 * ez
    th2 = thx * thx + thy * thy + thz * thz
    hp = math.exp(-cfg.h_alpha_1_s * max(t_s - st.t0_s, 0.0)) + cfg.h_min_m2_s2
    den = math.sqrt(hp + th2)
    rob = st.rho_hat_m_s / den if den > 0.0 else 0.0
    # feedback part of mu*: -th_p - rho_hat th_p / sqrt(h_p + |th_p|^2) + Pi^T Theta_hat
    fx, fy, fz = -(1.0 + rob) * thx, -(1.0 + rob) * thy, -(1.0 + rob) * thz
    env = ref.envelope
    vcap = (cfg.search_feedback_speed_m_s if ref.search else cfg.max_feedback_speed_m_s) * env
    if ref.search:
        fx, fy, fz, fcapped = _cap_apart(fx, fy, fz, vcap, cfg.max_feedback_speed_m_s * env)
    else:
        fx, fy, fz, fcapped = _cap_norm(fx, fy, fz, vcap)
    wt = cfg.basis_w_rad_s * t_s
    w1, w2 = math.sin(wt), math.cos(wt)
    if cfg.use_basis:
        th9 = st.theta_hat
        fx += w1 * th9[0] + w2 * th9[3] + th9[6]
        fy += w1 * th9[1] + w2 * th9[4] + th9[7]
        fz += w1 * th9[2] + w2 * th9[5] + th9[8]
    if cfg.use_observer_feedforward:
        vfx, vfy, vfz = ref.v_ff_ned_m_s
        afx, afy, afz = ref.a_ff_ned_m_s2
    else:
        vfx = vfy = vfz = afx = afy = afz = 0.0
    # acceleration limit on the feedback part (a reference that starts at the vehicle's own velocity
    # relative to the target and slews toward mu*: no bang-bang tilt when starting metres away)
    amax = (cfg.search_accel_max_m_s2 if ref.search else cfg.mu_star_accel_max_m_s2) * env
    if amax > 0.0:
        if fresh:
            sx, sy, sz = mux - vfx, muy - vfy, muz - vfz
        else:
            sx, sy, sz = st.fb_s
        dx_, dy_, dz_ = fx - sx, fy - sy, fz - sz
        dn = math.sqrt(dx_ * dx_ + dy_ * dy_ + dz_ * dz_)
        step = amax * dt_s
        if dn > step:
            slewed = True
            k = step / dn
            fx, fy, fz = sx + dx_ * k, sy + dy_ * k, sz + dz_ * k
    # dmu*/dt = target acceleration + dirty derivative of the feedback part
    if fresh:
        bfx, bfy, bfz = fx, fy, fz
    else:
        gd = 1.0 - math.exp(-dt_s / cfg.mu_star_tau_s)
        bx, by, bz = st.fb_f
        bfx, bfy, bfz = bx + (fx - bx) * gd, by + (fy - by) * gd, bz + (fz - bz) * gd
    itau = 1.0 / cfg.mu_star_tau_s
    return _make_vref(
        th_p_m_s=(thx, thy, thz),
        th_p_sq_m2_s2=th2,
        den_m_s=den,
        basis=(w1, w2),
        fb_s=(fx, fy, fz),
        fb_f=(bfx, bfy, bfz),
        mu_star_ned_m_s=(vfx + fx, vfy + fy, vfz + fz),
        dmu_star_ned_m_s2=(afx + (fx - bfx) * itau, afy + (fy - bfy) * itau, afz + (fz - bfz) * itau),
        capped=capped or fcapped,
        slewed=slewed,
    )


def thrust_demand(
    cfg: HomingConfig,
    air: AirframeConfig,
    st: HomingState,
    ref: TrackingReference,
    veh: VehicleSample,
    vr: VelocityReference,
) -> ThrustDemand:
    """(23): mu_e = mu - mu*; (27): zeta = K_mu mu_e + Y sigma_hat + k1 th_p + g e3 with
    Y sigma = R sigma_b - dmu*/dt, zeta_3 and the tilt clamped (docs/PAPER-MAP.md D17);
    (29): T = m zeta_3 / (c_phi c_theta), measured angles, clamped; (30): xi = c_phi c_theta
    [zeta_1, zeta_2] / zeta_3 (the desired R13, R23)."""
    m, g = air.mass_kg, air.gravity_m_s2
    r11, r12, r13, r21, r22, r23, r31, r32, r33 = veh.r_b_i
    mux, muy, muz = veh.mu_ned_m_s
    msx, msy, msz = vr.mu_star_ned_m_s
    act_sat = False
    mex, mey, mez = mux - msx, muy - msy, muz - msz
    if ref.level:
        zx, zy, zz = 0.0, 0.0, g
    else:
        sbx, sby, sbz = st.sigma_hat_frd_m_s2
        kmx, kmy, kmz = cfg.k_mu_1_s
        dmsx, dmsy, dmsz = vr.dmu_star_ned_m_s2
        k1 = cfg.k1_1_s
        thx, thy, thz = vr.th_p_m_s
        # the backstepping term k1 th_p, capped (far from the target it would add k1^2 |e| m/s^2)
        bsx, bsy, bsz, _ = _cap_norm(k1 * thx, k1 * thy, k1 * thz, cfg.backstep_accel_max_m_s2)
        zx = kmx * mex + (r11 * sbx + r12 * sby + r13 * sbz) - dmsx + bsx
        zy = kmy * mey + (r21 * sbx + r22 * sby + r23 * sbz) - dmsy + bsy
        zz = kmz * mez + (r31 * sbx + r32 * sby + r33 * sbz) - dmsz + bsz + g
    # zeta_3 in [zeta3_min, zeta3_max] g, then |zeta_h| <= zeta_3 tan(tilt_max) (docs/PAPER-MAP.md D17)
    z3min, z3max = cfg.zeta3_min_g * g, cfg.zeta3_max_g * g
    if zz < z3min:
        zz, act_sat = z3min, True
    elif zz > z3max:
        zz, act_sat = z3max, True
    zh = math.sqrt(zx * zx + zy * zy)
    tilt_max = cfg.search_tilt_max_deg if ref.search else cfg.tilt_max_deg
    zh_max = zz * math.tan(math.radians(tilt_max)) * ref.envelope
    if zh > zh_max:
        s = zh_max / zh
        zx, zy, act_sat = zx * s, zy * s, True
    # (29), with c_phi c_theta = R33 kept away from 0
    c = r33 if r33 > 0.2 else 0.2
    thrust = m * zz / c
    tmin, tmax = cfg.thrust_min_g * m * g, cfg.thrust_max_g * m * g
    if thrust < tmin:
        thrust, act_sat = tmin, True
    elif thrust > tmax:
        thrust, act_sat = tmax, True
    return _make_thrust(
        mu_e_ned_m_s=(mex, mey, mez),
        thrust_n=thrust,
        xi=(c * zx / zz, c * zy / zz),  # (30)
        act_sat=act_sat,
    )


def tilt_rates(
    cfg: HomingConfig,
    air: AirframeConfig,
    st: HomingState,
    dt_s: float,
    ref: TrackingReference,
    veh: VehicleSample,
    td: ThrustDemand,
) -> TiltRates:
    """(26) on xi (docs/PAPER-MAP.md D12): kappa1 dxi_hat/dt + xi_hat = xi; (33): Rb3e = [R13, R23]
    - xi_hat; (37): alpha_R = R_hat^-1 (-k3 Rb3e + dxi_hat/dt + (T/m) mu_e_h), the cross term scaled
    and clipped (D24), R_hat^-1 by its cofactors with det R_hat = R33 (32)."""
    r11, r12, r13, r21, r22, r23 = veh.r_b_i[:6]
    xix, xiy = td.xi
    if st.fresh:
        xhx, xhy = xix, xiy
    else:
        g1 = 1.0 - math.exp(-dt_s / cfg.kappa1_s)
        xhx, xhy = st.xi_hat[0] + (xix - st.xi_hat[0]) * g1, st.xi_hat[1] + (xiy - st.xi_hat[1]) * g1
    if cfg.use_xi_dot_feedforward:
        dxhx, dxhy = (xix - xhx) / cfg.kappa1_s, (xiy - xhy) / cfg.kappa1_s
    else:
        dxhx = dxhy = 0.0
    ebx, eby = r13 - xhx, r23 - xhy
    if ref.level:
        crx = cry = 0.0
    else:
        tm = cfg.cross_term_gain * td.thrust_n / air.mass_kg
        cmax = cfg.cross_term_max_rad_s
        crx, cry = tm * td.mu_e_ned_m_s[0], tm * td.mu_e_ned_m_s[1]
        crx = -cmax if crx < -cmax else cmax if crx > cmax else crx
        cry = -cmax if cry < -cmax else cmax if cry > cmax else cry
    k3 = cfg.k3_1_s
    bx_, by_ = -k3 * ebx + dxhx + crx, -k3 * eby + dxhy + cry
    det = r11 * r22 - r12 * r21  # = R33 (cofactor), (32)
    if abs(det) < 0.2:
        det = 0.2 if det >= 0.0 else -0.2
    # R_hat = [[-R12, R11], [-R22, R21]] -> inverse = [[R21, -R11], [R22, -R12]] / det
    return _make_tilt(
        xi_hat=(xhx, xhy),
        rb3e=(ebx, eby),
        alpha_rp_rad_s=((r21 * bx_ - r11 * by_) / det, (r22 * bx_ - r12 * by_) / det),
    )


def yaw_rate(
    cfg: HomingConfig, st: HomingState, dt_s: float, ref: TrackingReference, veh: VehicleSample
) -> YawRate:
    """(40): psi_d through filter 3, kappa3 dpsi_hat_c/dt + psi_hat_c = psi_d (wrapped); (41):
    psi_e = psi - psi_hat_c (wrapped); (43): alpha_r = -(s_phi / c_phi) q + (c_theta / c_phi)
    (-k4 psi_e + dpsi_hat_c/dt), the corrected yaw kinematics (D14), c_phi kept away from 0."""
    phi, theta, psi = veh.euler_rad
    psi_d = ref.yaw_ref_rad
    if st.fresh:
        psc = psi_d
    else:
        g3 = 1.0 - math.exp(-dt_s / cfg.kappa3_s)
        psc = st.psi_hat_c_rad + ((psi_d - st.psi_hat_c_rad + _PI) % _TWO_PI - _PI) * g3
        psc = (psc + _PI) % _TWO_PI - _PI
    # wrap_pi (companion/mathutil.py) written out: (a + pi) mod 2 pi - pi
    dpsc = ((psi_d - psc + _PI) % _TWO_PI - _PI) / cfg.kappa3_s
    psi_e = (psi - psc + _PI) % _TWO_PI - _PI
    sf, cf = math.sin(phi), math.cos(phi)
    ct = math.cos(theta)
    if abs(cf) < 0.2:
        cf = 0.2 if cf >= 0.0 else -0.2
    apz = -(sf / cf) * veh.rate_frd_rad_s[1] + (ct / cf) * (-cfg.k4_1_s * psi_e + dpsc)
    return _make_yaw(psi_hat_c_rad=psc, psi_e_rad=psi_e, alpha_r_rad_s=apz)


def rate_setpoint(
    cfg: HomingConfig, st: HomingState, dt_s: float, ref: TrackingReference, tr: TiltRates, yr: YawRate
) -> RateSetpoint:
    """(35)/(42): [alpha_R; alpha_r] clipped to the rate limit, then DSC filters 2 (kappa2, roll and
    pitch) and 4 (kappa4, yaw), kappa dalpha_hat/dt + alpha_hat = alpha: the setpoint alpha_hat_g."""
    rmax = cfg.rate_max_rad_s * ref.envelope
    apx, apy = tr.alpha_rp_rad_s
    apz = yr.alpha_r_rad_s
    apx = -rmax if apx < -rmax else rmax if apx > rmax else apx
    apy = -rmax if apy < -rmax else rmax if apy > rmax else apy
    apz = -rmax if apz < -rmax else rmax if apz > rmax else apz
    if st.fresh:
        ahx, ahy, ahz = apx, apy, apz
    else:
        g2 = 1.0 - math.exp(-dt_s / cfg.kappa2_s)
        g4 = 1.0 - math.exp(-dt_s / cfg.kappa4_s)
        a0, a1, a2 = st.alpha_hat
        ahx, ahy, ahz = a0 + (apx - a0) * g2, a1 + (apy - a1) * g2, a2 + (apz - a2) * g4
    return _make_rates(alpha_cmd_rad_s=(apx, apy, apz), alpha_hat_rad_s=(ahx, ahy, ahz))


def adaptation(
    cfg: HomingConfig,
    st: HomingState,
    dt_s: float,
    ref: TrackingReference,
    veh: VehicleSample,
    vr: VelocityReference,
    td: ThrustDemand,
) -> Adaptation:
    """(18), (19), (28): gated by the tracking error, frozen while saturated, leaked, projected."""
    ex, ey, ez = ref.p_e_ned_m
    en = math.sqrt(ex * ex + ey * ey + ez * ez)  # the raw error gates the adaptation
    saturated = vr.capped or td.act_sat
    gate = not ref.level and not saturated and en < cfg.adapt_error_m and dt_s > 0.0
    rho, th_new = st.rho_hat_m_s, st.theta_hat
    if gate and ref.adapt:
        # (18): drho_hat/dt = k1 k2 |th_p|^2 / sqrt(h_p + |th_p|^2) - leak rho_hat, in [0, rho_max]
        k1 = cfg.k1_1_s
        den = vr.den_m_s
        drho = k1 * cfg.k2 * vr.th_p_sq_m2_s2 / den - cfg.rho_leak_1_s * rho if den > 0.0 else 0.0
        rho = min(max(rho + drho * dt_s, 0.0), cfg.rho_max_m_s)
        if cfg.use_basis and cfg.gamma > 0.0:
            # (19): dTheta_hat/dt = -k1 Gamma Pi th_p - leak Theta_hat (D19, D20), each entry
            # projected onto [-theta_max, theta_max] (written out: this runs at 100 Hz)
            th9 = th_new
            thx, thy, thz = vr.th_p_m_s
            w1, w2 = vr.basis
            kg = -k1 * cfg.gamma * dt_s
            lk = 1.0 - cfg.theta_leak_1_s * dt_s
            ga, gb = kg * w1, kg * w2
            v0, v1, v2 = th9[0] * lk + ga * thx, th9[1] * lk + ga * thy, th9[2] * lk + ga * thz
            v3, v4, v5 = th9[3] * lk + gb * thx, th9[4] * lk + gb * thy, th9[5] * lk + gb * thz
            v6, v7, v8 = th9[6] * lk + kg * thx, th9[7] * lk + kg * thy, th9[8] * lk + kg * thz
            m_ = cfg.theta_max_m_s
            th_new = (
                -m_ if v0 < -m_ else m_ if v0 > m_ else v0,
                -m_ if v1 < -m_ else m_ if v1 > m_ else v1,
                -m_ if v2 < -m_ else m_ if v2 > m_ else v2,
                -m_ if v3 < -m_ else m_ if v3 > m_ else v3,
                -m_ if v4 < -m_ else m_ if v4 > m_ else v4,
                -m_ if v5 < -m_ else m_ if v5 > m_ else v5,
                -m_ if v6 < -m_ else m_ if v6 > m_ else v6,
                -m_ if v7 < -m_ else m_ if v7 > m_ else v7,
                -m_ if v8 < -m_ else m_ if v8 > m_ else v8,
            )
    # sigma_hat (28) integrates a disturbance (drag, wind). Near the target: the same gate as the
    # path adaptation. Searching far away: a steady chase (the speed cap holding, mu* not slewing)
    # with a lasting velocity error is drag, so there it adapts within the actuator limits too
    if ref.search:
        mex, mey, mez = td.mu_e_ned_m_s
        gate_sigma = (
            not ref.level
            and not td.act_sat
            and not vr.slewed
            and mex * mex + mey * mey + mez * mez < cfg.sigma_adapt_speed_error_m_s**2
            and dt_s > 0.0
        )
    else:
        gate_sigma = gate
    sig = st.sigma_hat_frd_m_s2
    if gate_sigma and cfg.lambda_sigma > 0.0:
        # (28): d sigma_b/dt = Lambda Y^T mu_e with Y = R (body-frame disturbance, m/s^2; D10), in
        # every phase; the norm capped at sigma_max
        r11, r12, r13, r21, r22, r23, r31, r32, r33 = veh.r_b_i
        sbx, sby, sbz = sig
        mex, mey, mez = td.mu_e_ned_m_s
        ls = cfg.lambda_sigma * dt_s
        s0 = sbx + ls * (r11 * mex + r21 * mey + r31 * mez)
        s1 = sby + ls * (r12 * mex + r22 * mey + r32 * mez)
        s2 = sbz + ls * (r13 * mex + r23 * mey + r33 * mez)
        sn = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
        if sn > cfg.sigma_max_m_s2:
            s = cfg.sigma_max_m_s2 / sn
            s0, s1, s2 = s0 * s, s1 * s, s2 * s
        sig = (s0, s1, s2)
    return _make_adapt(rho_hat_m_s=rho, theta_hat=th_new, sigma_hat_frd_m_s2=sig)


def homing_step(
    cfg: HomingConfig,
    air: AirframeConfig,
    st: HomingState,
    t_s: float,
    dt_s: float,
    ref: TrackingReference,
    veh: VehicleSample,
) -> tuple[HomingState, ControlCommand]:
    """One control update: outputs from the current states, then the filters and adaptive laws advance.

    The stages, in order: velocity_reference (17)-(19), thrust_demand (23)/(27)/(29)-(30),
    tilt_rates (26)/(33)/(37), yaw_rate (40)-(43), rate_setpoint (35)/(42) and adaptation
    (18)/(19)/(28)."""
    vr = velocity_reference(cfg, st, t_s, dt_s, ref, veh.mu_ned_m_s)
    td = thrust_demand(cfg, air, st, ref, veh, vr)
    tr = tilt_rates(cfg, air, st, dt_s, ref, veh, td)
    yr = yaw_rate(cfg, st, dt_s, ref, veh)
    rs = rate_setpoint(cfg, st, dt_s, ref, tr, yr)
    ad = adaptation(cfg, st, dt_s, ref, veh, vr, td)
    new = _make_state(  # HomingState
        st.t0_s,
        False,
        tr.xi_hat,
        rs.alpha_hat_rad_s,
        yr.psi_hat_c_rad,
        vr.fb_s,
        vr.fb_f,
        ad.rho_hat_m_s,
        ad.theta_hat,
        ad.sigma_hat_frd_m_s2,
    )
    cmd = _make_cmd(  # ControlCommand
        td.thrust_n,
        rs.alpha_hat_rad_s,
        vr.th_p_m_s,
        vr.mu_star_ned_m_s,
        td.mu_e_ned_m_s,
        tr.rb3e,
        yr.psi_e_rad,
        rs.alpha_cmd_rad_s,
        vr.capped or td.act_sat,
    )
    return new, cmd


_make_state = frozen_maker(HomingState)
_make_cmd = frozen_maker(ControlCommand)
_make_vref = frozen_maker(VelocityReference, keywords=True)
_make_thrust = frozen_maker(ThrustDemand, keywords=True)
_make_tilt = frozen_maker(TiltRates, keywords=True)
_make_yaw = frozen_maker(YawRate, keywords=True)
_make_rates = frozen_maker(RateSetpoint, keywords=True)
_make_adapt = frozen_maker(Adaptation, keywords=True)
