"""Sphere guidance: the virtual target p_t = p_R + p_rt on the safety sphere around the platform.

Two forms, both NED, p = p_R - p_Q (platform relative to the vehicle):

* Homing, (2)/(3) with the near-side sign (docs/PAPER-MAP.md D1): p_rt = -ell p/|p|, the point of the
  sphere on the line to the vehicle, with its inclination from the platform's vertical clamped to
  ``max_homing_inclination_deg`` (the upper cap: approaching from the equator would put the vehicle
  beside the platform).
* Spherical, (48) in NED (D2): p_rt = ell [s(rho) c(lambda + psi_t), s(rho) s(lambda + psi_t), -c(rho)]
  with the guidance states (ell, lambda_t, rho_t) driven by (52)-(54) with the corrected signs (D5,
  D9): before authorisation (chi = 0) lambda_t follows lambda_d = w_orb t, and (our addition) rho_t
  and ell relax to an explicit orbit inclination and the sphere radius; with chi = 1 lambda_t stops,
  rho_t -> rho_d, then ell -> ell_d gated by eta_rho. The docking range ell_d defaults to 0: the
  target lies on the deck surface, so the feet touch (at ell = feet_below_cog) while the target is
  still moving: touchdown is reached, not approached asymptotically.

dp_rt/dt comes analytically from the chain rule through the state rates; d2p_rt/dt2 likewise,
treating the state rates as locally constant (it is then exact on a steady orbit or descent).

Departure for speed (issue 10.1): the view pole. The paper's sphere has its pole on the
platform's vertical: rho_t is the inclination from "up". A downward camera looks along the body
down axis, which is where the thrust points away from; a vehicle following a platform that turns,
accelerates or drives against the drag leans by the tilt that the specific force
f = a_R + (c_1 + c_2 |v_R|) v_R / m - g e3 needs (e.g. 25 deg at 10 m/s in a 0.3 rad/s turn), so
on the paper's sphere the pad sits that far off the optical axis and leaves the image (a 37 deg
half field of view across the narrow side). With ``align_with_thrust`` the sphere's pole is the
direction of -f instead (:func:`view_pole`): p_rt = R_pole (48), with R_pole the rotation taking
"up" onto the pole. rho_t = 0 is then the point from which the pad is in the image centre while
the vehicle holds the needed tilt; the orbit (52) circles the pole at orbit_inclination; the
descent (53) runs down the pole's line into the pad. The states (ell, lambda_t, rho_t) and their
laws (52)-(54) are unchanged; with the platform at rest or at constant slow speed the pole is
"up" within a degree and this is the paper's sphere. The pole is expressed in the platform's
heading frame (it turns with psi_t in a steady turn, which the chain rule below carries) and
low-passed by the flight core (``pole_tau_s``: the observer's acceleration is noisy).

The orbit's geometry at speed, :func:`view_geometry`: the pad (radius r) must stay within the
camera's narrow half field of view ``camera_half_fov_deg`` (less a margin) with the expected
tracking error e on top of the orbit's inclination: rho + atan((r + e) / ell) <= half_fov - margin.
First the inclination gives way (down to hover-follow, rho = 0, Remark 3.6), then the range grows:
ell = (r + e) / tan(half_fov - margin) (:func:`view_range_m`). The homing, search and climb
target (the near side, up to max_homing_inclination from the pole) gets the range from which
that inclination plus e still fits. e is the larger of the low-passed tracking error while
following on the sphere (orbit, descent, re-acquisition, hold; ``view_error_tau_s``) and a
model, ``view_error_per_accel_s2`` times the platform's acceleration, floored at
``view_error_floor_m``; on the paper's mission (e ~ 3 cm) this leaves the configured 25 deg orbit
at 1 m and the homing at 1 m as they were.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from companion.mathutil import Vec3, clamp, sat_d, wrap_pi


class YawMode(enum.Enum):
    HOLD = "hold"  # keep the heading at OFFBOARD entry
    PLATFORM = "platform"  # follow the platform's heading psi_t


class SphereMode(enum.Enum):
    ORBIT = "orbit"  # chi = 0: (52), rho -> orbit inclination, ell -> sphere radius
    DESCEND = "descend"  # chi = 1: (53)
    CLIMB = "climb"  # back to the top of the sphere (rho -> 0, ell -> sphere radius), lambda frozen
    FREEZE = "freeze"  # states held (touchdown)


@dataclass(frozen=True, slots=True)
class GuidanceConfig:
    """The working set (docs/PAPER-MAP.md, section 4); angles in degrees at the edge, radians inside."""

    sphere_radius_m: float = 1.0  # ell(0)
    # homing/search target at most this far from the platform's vertical: with the camera's 37 deg
    # half-FOV along the body x axis and ~10-15 deg of tilt when chasing, 20 deg keeps the pad in view
    max_homing_inclination_deg: float = 20.0
    orbit_inclination_deg: float = 25.0  # explicit orbit inclination (docs/PAPER-MAP.md D28)
    w_orb_rad_s: float = 0.5  # dlambda_d/dt; 0 = hover-follow (Remark 3.6)
    w_lam_rad_s: float = 0.5
    d_lam_rad: float = 0.5
    w_rho_rad_s: float = 0.5
    d_rho_tilde_rad: float = 0.3  # width of sat in (53)
    v_l_m_s: float = 0.6
    d_l_m: float = 0.5
    d_pe_m: float = 0.3  # eta_l width (54)
    d_rho_rad: float = 0.1  # eta_rho width (54)
    rho_d_deg: float = 0.0
    # ell_d: 0 = the deck surface (contact happens at ell = feet_below_cog); < 0 aims below it
    docking_range_m: float = 0.0
    heading_min_speed_m_s: float = 0.2  # psi_t is held below this platform speed
    yaw_mode: YawMode = YawMode.HOLD  # the yaw reference (an atan2(mu*) reference swings at hover)
    # issue 10.1, the view pole and the view range (module docstring)
    align_with_thrust: bool = True  # the sphere's pole along the thrust the platform's motion needs
    pole_tau_s: float = 0.5  # low-pass of the pole (the observer's acceleration is noisy)
    max_pole_tilt_deg: float = 35.0  # the pole is not tilted further than the airframe can lean
    camera_half_fov_deg: float = 36.87  # narrow half field of view (640 x 480 at 90 deg: atan(240/320))
    view_margin_deg: float = 3.0  # attitude jitter at the image edge
    view_marker_radius_m: float = 0.1  # the part of the pad that must stay in view (inner marker)
    view_error_floor_m: float = 0.05
    view_error_tau_s: float = 2.0  # low-pass of |p_e| while following on the sphere
    # the tracking error expected per m/s^2 of the platform's acceleration (before any is measured):
    # measured 0.45 m at 3 m/s^2 (10 m/s, 0.3 rad/s), 0.03 m at 0.1 m/s^2 (the paper's platform)
    view_error_per_accel_s2: float = 0.15
    max_view_range_m: float = 4.0

    def __post_init__(self) -> None:
        for name in ("sphere_radius_m", "w_lam_rad_s", "d_lam_rad", "w_rho_rad_s", "d_rho_tilde_rad"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0 (got {getattr(self, name)})")
        for name in ("v_l_m_s", "d_l_m", "d_pe_m", "d_rho_rad"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0 (got {getattr(self, name)})")
        if not 0.0 < self.max_homing_inclination_deg < 90.0:
            raise ValueError(
                f"max_homing_inclination_deg must be in (0, 90) (got {self.max_homing_inclination_deg})"
            )
        if not 0.0 <= self.orbit_inclination_deg < 90.0:
            raise ValueError(f"orbit_inclination_deg must be in [0, 90) (got {self.orbit_inclination_deg})")
        if not 0.0 <= self.rho_d_deg < 90.0:
            raise ValueError(f"rho_d_deg must be in [0, 90) (got {self.rho_d_deg})")
        if not -0.5 <= self.docking_range_m < self.sphere_radius_m:
            raise ValueError(
                f"docking_range_m must be in [-0.5, sphere_radius_m) (got {self.docking_range_m}, "
                f"sphere_radius_m = {self.sphere_radius_m})"
            )
        for name in (
            "pole_tau_s",
            "view_error_tau_s",
            "view_marker_radius_m",
            "view_error_floor_m",
            "view_error_per_accel_s2",
        ):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0 (got {getattr(self, name)})")
        if not 0.0 <= self.max_pole_tilt_deg < 90.0:
            raise ValueError(f"max_pole_tilt_deg must be in [0, 90) (got {self.max_pole_tilt_deg})")
        if not 0.0 < self.view_margin_deg < self.camera_half_fov_deg < 90.0:
            raise ValueError(
                f"need 0 < view_margin_deg < camera_half_fov_deg < 90 (got {self.view_margin_deg}, "
                f"{self.camera_half_fov_deg})"
            )
        if not self.max_view_range_m >= self.sphere_radius_m:
            raise ValueError(
                f"max_view_range_m ({self.max_view_range_m}) must be >= sphere_radius_m ({self.sphere_radius_m})"
            )
        if self.heading_min_speed_m_s < 0.0:
            raise ValueError(f"heading_min_speed_m_s must be >= 0 (got {self.heading_min_speed_m_s})")


@dataclass(frozen=True, slots=True)
class GuidanceState:
    """Spherical guidance states: range ell (m), azimuth lambda_t, its reference lambda_d, inclination rho_t."""

    ell_m: float
    lam_rad: float
    lam_d_rad: float
    rho_rad: float


@dataclass(frozen=True, slots=True)
class TargetMotion:
    """The target relative to the platform and its first two time derivatives (NED)."""

    p_rt_ned_m: Vec3
    v_rt_ned_m_s: Vec3
    a_rt_ned_m_s2: Vec3


_ZERO: Vec3 = (0.0, 0.0, 0.0)


def near_side_target(p_rel_ned_m: Vec3, ell_m: float, max_inclination_rad: float) -> Vec3:
    """Eq. (2)/(3) corrected: p_rt = -ell p/|p|, inclination from the platform's up axis clamped.

    p_rel = p_R - p_Q. The direction from the platform to the vehicle is -p/|p|; its inclination
    from "up" (-z in NED) is limited to max_inclination_rad while its azimuth is kept. A vehicle
    right above the platform gets the top of the sphere; a vehicle below the deck plane gets the
    cap's rim on its side.
    """
    dx, dy, dz = -p_rel_ned_m[0], -p_rel_ned_m[1], -p_rel_ned_m[2]
    horiz = math.hypot(dx, dy)
    incl = math.atan2(horiz, -dz)  # 0 = straight up, pi/2 = level with the deck
    if incl > max_inclination_rad:
        incl = max_inclination_rad
    if horiz > 1e-9:
        cx, cy = dx / horiz, dy / horiz
    else:
        cx, cy = 1.0, 0.0
    s = math.sin(incl)
    return (ell_m * s * cx, ell_m * s * cy, -ell_m * math.cos(incl))


def sphere_point(ell_m: float, rho_rad: float, azimuth_rad: float) -> Vec3:
    """Eq. (48)/(49) in NED (docs/PAPER-MAP.md D2, beta_t = 0): ell [s rho c az, s rho s az, -c rho], az = lambda + psi_t."""
    sr = math.sin(rho_rad)
    return (
        ell_m * sr * math.cos(azimuth_rad),
        ell_m * sr * math.sin(azimuth_rad),
        -ell_m * math.cos(rho_rad),
    )


def docking_point(cfg: GuidanceConfig, lam_rad: float, psi_t_rad: float) -> Vec3:
    """Eq. (49): p_D = ell_d [s(rho_d) c(lambda_d + psi_t), s(rho_d) s(lambda_d + psi_t), -c(rho_d)] (NED).

    With the defaults (ell_d = 0, rho_d = 0) it is the deck top centre itself.
    """
    return sphere_point(cfg.docking_range_m, math.radians(cfg.rho_d_deg), lam_rad + psi_t_rad)


def sphere_start(p_rt_ned_m: Vec3, psi_t_rad: float) -> GuidanceState:
    """Spherical states reproducing a given p_rt (continuity when homing hands over to the orbit)."""
    x, y, z = p_rt_ned_m
    ell = math.sqrt(x * x + y * y + z * z)
    horiz = math.hypot(x, y)
    rho = math.atan2(horiz, -z)
    lam = wrap_pi(math.atan2(y, x) - psi_t_rad) if horiz > 1e-9 else 0.0
    return GuidanceState(ell_m=ell, lam_rad=lam, lam_d_rad=lam, rho_rad=rho)


def gate_eta_l(cfg: GuidanceConfig, p_e_norm_m: float) -> float:
    """Eq. (54): eta_l = 1 - |p_e| / sqrt(|p_e|^2 + D_pe^2): the target waits while the vehicle lags."""
    return 1.0 - p_e_norm_m / math.sqrt(p_e_norm_m * p_e_norm_m + cfg.d_pe_m * cfg.d_pe_m)


def sphere_rates(
    cfg: GuidanceConfig, st: GuidanceState, mode: SphereMode, p_e_norm_m: float
) -> tuple[float, float, float, float]:
    """(dell, dlambda_t, dlambda_d, drho_t) of (52)-(54) (corrected signs; gating by (1 - chi))."""
    if mode is SphereMode.FREEZE:
        return 0.0, 0.0, 0.0, 0.0
    eta_l = gate_eta_l(cfg, p_e_norm_m)
    radius = cfg.sphere_radius_m
    if mode is SphereMode.ORBIT:
        dlam_d = cfg.w_orb_rad_s
        dlam = -cfg.w_lam_rad_s * sat_d(wrap_pi(st.lam_rad - st.lam_d_rad), cfg.d_lam_rad) * eta_l + dlam_d
        rho_goal = math.radians(cfg.orbit_inclination_deg)
        drho = -cfg.w_rho_rad_s * sat_d(st.rho_rad - rho_goal, cfg.d_rho_tilde_rad) * eta_l
        dell = -cfg.v_l_m_s * sat_d(st.ell_m - radius, cfg.d_l_m) * eta_l
        return dell, dlam, dlam_d, drho
    if mode is SphereMode.CLIMB:
        drho = -cfg.w_rho_rad_s * sat_d(st.rho_rad, cfg.d_rho_tilde_rad) * eta_l
        dell = -cfg.v_l_m_s * sat_d(st.ell_m - radius, cfg.d_l_m) * eta_l
        return dell, 0.0, 0.0, drho
    # DESCEND (chi = 1): (53), lambda stops (its whole right-hand side is gated by 1 - chi)
    rho_tilde = st.rho_rad - math.radians(cfg.rho_d_deg)
    drho = -cfg.w_rho_rad_s * sat_d(rho_tilde, cfg.d_rho_tilde_rad) * eta_l
    eta_rho = 1.0 - abs(rho_tilde) / math.sqrt(rho_tilde * rho_tilde + cfg.d_rho_rad * cfg.d_rho_rad)
    dell = -cfg.v_l_m_s * sat_d(st.ell_m - cfg.docking_range_m, cfg.d_l_m) * eta_l * eta_rho
    return dell, 0.0, 0.0, drho


def sphere_target(
    cfg: GuidanceConfig,
    st: GuidanceState,
    mode: SphereMode,
    p_e_norm_m: float,
    psi_t_rad: float,
    dpsi_t_rad_s: float,
) -> tuple[TargetMotion, tuple[float, float, float, float]]:
    """p_rt of (48) at the current states, with dp_rt/dt and d2p_rt/dt2; also the state rates."""
    rates = sphere_rates(cfg, st, mode, p_e_norm_m)
    dell, dlam, _, drho = rates
    ell = st.ell_m
    az = st.lam_rad + psi_t_rad
    daz = dlam + dpsi_t_rad_s if mode is not SphereMode.FREEZE else 0.0
    sr, cr = math.sin(st.rho_rad), math.cos(st.rho_rad)
    sa, ca = math.sin(az), math.cos(az)
    # u = [sr ca, sr sa, -cr]; partial derivatives by rho (r) and azimuth (a), unrolled
    ux, uy, uz = sr * ca, sr * sa, -cr
    urx, ury, urz = cr * ca, cr * sa, sr  # du/drho
    uax, uay = -sr * sa, sr * ca  # du/daz (z: 0)
    # d2u: rr = [-sr ca, -sr sa, cr], ra = [-cr sa, cr ca, 0], aa = [-sr ca, -sr sa, 0]
    p = (ell * ux, ell * uy, ell * uz)
    v = (
        dell * ux + ell * (drho * urx + daz * uax),
        dell * uy + ell * (drho * ury + daz * uay),
        dell * uz + ell * drho * urz,
    )
    rr, ra, aa = drho * drho, 2.0 * drho * daz, daz * daz
    a = (
        2.0 * dell * (drho * urx + daz * uax) + ell * (-rr * ux - ra * cr * sa - aa * ux),
        2.0 * dell * (drho * ury + daz * uay) + ell * (-rr * uy + ra * cr * ca - aa * uy),
        2.0 * dell * drho * urz + ell * rr * cr,
    )
    return TargetMotion(p, v, a), rates


def sphere_advance(
    cfg: GuidanceConfig, st: GuidanceState, rates: tuple[float, float, float, float], dt_s: float
) -> GuidanceState:
    """Integrate the guidance states over dt (explicit Euler: the rates are bounded and slow)."""
    if not dt_s > 0.0:
        return st
    dell, dlam, dlam_d, drho = rates
    ell = clamp(st.ell_m + dell * dt_s, cfg.docking_range_m, max(cfg.sphere_radius_m, st.ell_m))
    rho = clamp(st.rho_rad + drho * dt_s, 0.0, 0.5 * math.pi)
    return GuidanceState(
        ell_m=ell,
        lam_rad=wrap_pi(st.lam_rad + dlam * dt_s),
        lam_d_rad=wrap_pi(st.lam_d_rad + dlam_d * dt_s),
        rho_rad=rho,
    )


def platform_heading(
    v_platform_ned_m_s: Vec3, a_platform_ned_m_s2: Vec3, psi_prev_rad: float, min_speed_m_s: float
) -> tuple[float, float]:
    """psi_t = atan2 of the platform's horizontal velocity and its rate (v x a)_z / |v_h|^2.

    Held (rate 0) when the platform is slower than ``min_speed_m_s``: atan2 is undefined at rest.
    """
    vx, vy = v_platform_ned_m_s[0], v_platform_ned_m_s[1]
    s2 = vx * vx + vy * vy
    if s2 < min_speed_m_s * min_speed_m_s or s2 <= 0.0:
        return psi_prev_rad, 0.0
    return math.atan2(vy, vx), (vx * a_platform_ned_m_s2[1] - vy * a_platform_ned_m_s2[0]) / s2


def zero_motion(p_rt_ned_m: Vec3) -> TargetMotion:
    """A target fixed relative to the platform (homing form: its rates are not fed forward)."""
    return TargetMotion(p_rt_ned_m, _ZERO, _ZERO)


def turning_motion(p_rt_ned_m: Vec3, dpsi_t_rad_s: float) -> TargetMotion:
    """The near-side target (2)/(3) turning with the platform's turn rate: p_rt fixed in the
    heading frame, so v_rt = dpsi e3 x p_rt and a_rt = -dpsi^2 (p_rt,x, p_rt,y, 0) (NED, e3 down).

    In a steady turn the near side (its azimuth from the vehicle's bearing, its inclination from
    the view pole, which leans with the thrust the turn needs) turns with the deck; fed forward as
    fixed (:func:`zero_motion`), a target 1.7 m off the deck's centre in a 0.3 rad/s turn moves
    0.5 m/s faster than the deck, which the homing convergence test reads as the vehicle's."""
    x, y, _ = p_rt_ned_m
    w = dpsi_t_rad_s
    return TargetMotion(p_rt_ned_m, (-w * y, w * x, 0.0), (-w * w * x, -w * w * y, 0.0))


# ------------------------------------------------------------------ the view pole (issue 10.1)
UP: Vec3 = (0.0, 0.0, -1.0)


def view_pole(cfg: GuidanceConfig, a_ned_m_s2: Vec3, drag_acc_ned_m_s2: Vec3, gravity_m_s2: float) -> Vec3:
    """The unit vector along the thrust the platform's motion needs, -f/|f| with
    f = a + drag/m - g e3 (NED, so "up" at rest), tilted at most max_pole_tilt_deg from up."""
    if not cfg.align_with_thrust:
        return UP
    fx = a_ned_m_s2[0] + drag_acc_ned_m_s2[0]
    fy = a_ned_m_s2[1] + drag_acc_ned_m_s2[1]
    fz = a_ned_m_s2[2] + drag_acc_ned_m_s2[2] - gravity_m_s2
    h = math.hypot(fx, fy)
    up = -fz if fz < 0.0 else 1e-9
    tilt = min(math.atan2(h, up), math.radians(cfg.max_pole_tilt_deg))
    if h < 1e-12:
        return UP
    s = math.sin(tilt)
    return (s * fx / h, s * fy / h, -math.cos(tilt))


def to_heading_frame(v: Vec3, psi_rad: float) -> Vec3:
    """Rz(-psi) v: a NED vector in the platform's heading frame."""
    c, s = math.cos(psi_rad), math.sin(psi_rad)
    return (c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2])


def _rz(v: Vec3, psi_rad: float) -> Vec3:
    c, s = math.cos(psi_rad), math.sin(psi_rad)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])


def _pole_rotate(pole: Vec3, v: Vec3) -> Vec3:
    """R_pole v: the rotation taking UP onto ``pole`` (about the horizontal axis UP x pole; Rodrigues)."""
    px, py, pz = pole
    # UP x pole = (0, 0, -1) x (px, py, pz) = (py, -px, 0); cos = UP . pole = -pz
    kx, ky = py, -px
    sn = math.hypot(kx, ky)
    if sn < 1e-12:
        return v
    kx, ky = kx / sn, ky / sn
    cs = -pz
    vx, vy, vz = v
    kv = kx * vx + ky * vy  # k . v (k_z = 0)
    cx, cy, cz = ky * vz, -kx * vz, kx * vy - ky * vx  # k x v
    return (
        vx * cs + cx * sn + kx * kv * (1.0 - cs),
        vy * cs + cy * sn + ky * kv * (1.0 - cs),
        vz * cs + cz * sn,
    )


def _pole_unrotate(pole: Vec3, v: Vec3) -> Vec3:
    """R_pole^T v."""
    return _pole_rotate((-pole[0], -pole[1], pole[2]), v)


def near_side_target_about(
    p_rel_ned_m: Vec3, ell_m: float, max_inclination_rad: float, pole_ned: Vec3
) -> Vec3:
    """(2)/(3) as :func:`near_side_target`, the inclination measured from the view pole."""
    local = _pole_unrotate(pole_ned, p_rel_ned_m)
    return _pole_rotate(pole_ned, near_side_target(local, ell_m, max_inclination_rad))


def sphere_target_about(
    cfg: GuidanceConfig,
    st: GuidanceState,
    mode: SphereMode,
    p_e_norm_m: float,
    psi_t_rad: float,
    dpsi_t_rad_s: float,
    pole_heading: Vec3,
) -> tuple[TargetMotion, tuple[float, float, float, float]]:
    """(48) about the view pole: p_rt = Rz(psi_t) R_pole q(ell, rho_t, lambda_t), the pole given in
    the heading frame (held constant over the step). With the pole up this is :func:`sphere_target`.

    v = Rz (R q' + dpsi e3 x R q); a = Rz (R q'' + 2 dpsi e3 x R q' + dpsi^2 e3 x (e3 x R q)).
    """
    motion, rates = sphere_target(cfg, st, mode, p_e_norm_m, 0.0, 0.0)
    dpsi = dpsi_t_rad_s if mode is not SphereMode.FREEZE else 0.0
    q = _pole_rotate(pole_heading, motion.p_rt_ned_m)
    dq = _pole_rotate(pole_heading, motion.v_rt_ned_m_s)
    ddq = _pole_rotate(pole_heading, motion.a_rt_ned_m_s2)
    v = (dq[0] - dpsi * q[1], dq[1] + dpsi * q[0], dq[2])
    a = (
        ddq[0] - 2.0 * dpsi * dq[1] - dpsi * dpsi * q[0],
        ddq[1] + 2.0 * dpsi * dq[0] - dpsi * dpsi * q[1],
        ddq[2],
    )
    return TargetMotion(_rz(q, psi_t_rad), _rz(v, psi_t_rad), _rz(a, psi_t_rad)), rates


def sphere_start_about(p_rt_ned_m: Vec3, psi_t_rad: float, pole_heading: Vec3) -> GuidanceState:
    """:func:`sphere_start` in the pole's frame (continuity at the homing -> orbit hand-over)."""
    local = _pole_unrotate(pole_heading, to_heading_frame(p_rt_ned_m, psi_t_rad))
    return sphere_start(local, 0.0)


def view_range_m(cfg: GuidanceConfig, error_m: float, inclination_rad: float) -> float:
    """The range from which the pad (radius view_marker_radius_m) and an error of ``error_m`` stay
    within the half field of view less the margin, seen from ``inclination_rad`` off the pole:
    (r + e) / ell <= tan(half_fov - margin - rho); at least the sphere radius, at most max_view_range_m."""
    room = math.radians(cfg.camera_half_fov_deg - cfg.view_margin_deg) - inclination_rad
    need = cfg.view_marker_radius_m + max(error_m, cfg.view_error_floor_m)
    if room <= 0.0:
        return cfg.max_view_range_m
    return clamp(need / math.tan(room), cfg.sphere_radius_m, cfg.max_view_range_m)


def view_geometry(cfg: GuidanceConfig, error_m: float) -> tuple[float, float]:
    """(sphere radius, orbit inclination in rad) keeping the pad in view with a tracking error e:
    the inclination shrinks first (to 0), then the radius grows (module docstring)."""
    room = math.radians(cfg.camera_half_fov_deg - cfg.view_margin_deg)
    need = cfg.view_marker_radius_m + max(error_m, cfg.view_error_floor_m)
    rho_max = room - math.atan2(need, cfg.sphere_radius_m)
    rho = math.radians(cfg.orbit_inclination_deg)
    if rho_max >= rho:
        return cfg.sphere_radius_m, rho
    if rho_max >= 0.0:
        return cfg.sphere_radius_m, rho_max
    return view_range_m(cfg, error_m, 0.0), 0.0
