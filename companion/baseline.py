"""The controller users would pick instead: a PX4-style cascade, for side-by-side comparison.

Position P -> velocity PID (with the same feed-forwards as the paper controller: target velocity
and acceleration) -> thrust vector with a tilt limit that keeps the vertical component
(PX4's tilt prioritisation) -> thrust-axis (reduced) attitude P with yaw handled separately and
weighted less -> body rates. Same inputs (TrackingReference, VehicleSample) and outputs
(ControlCommand) as homing.py, so the flight core can swap them.

Gains follow PX4's multicopter defaults (MPC_XY_P 0.95, MPC_Z_P 1, MPC_XY_VEL_P/I/D_ACC 1.8/0.4/0.2,
MPC_Z_VEL_P/I_ACC 4/2, MC_ROLL_P = MC_PITCH_P 6.5, MC_YAW_P 2.8, MPC_TILTMAX_AIR 35 deg here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.homing import AirframeConfig, ControlCommand, TrackingReference, VehicleSample
from companion.mathutil import Vec3, lowpass_gain, wrap_pi


@dataclass(frozen=True, slots=True)
class BaselineConfig:
    """[companion.baseline]"""

    pos_p_xy_1_s: float = 0.95
    pos_p_z_1_s: float = 1.0
    vel_p_xy_1_s: float = 1.8
    vel_i_xy_1_s2: float = 0.4
    vel_d_xy: float = 0.2
    vel_p_z_1_s: float = 4.0
    vel_i_z_1_s2: float = 2.0
    vel_d_z: float = 0.0
    vel_d_tau_s: float = 0.05  # low-pass on the velocity-error derivative
    integrator_max_m_s2: float = 3.0
    integrate_error_m: float = 1.0  # integrate only this close to the target (as the paper's adaptation)
    max_speed_m_s: float = 3.0  # cap of the position loop's velocity correction
    search_speed_m_s: float = 5.0  # the same cap while searching on GPS
    tilt_max_deg: float = 35.0
    att_p_rp_1_s: float = 6.5
    att_p_yaw_1_s: float = 2.8
    thrust_min_g: float = 0.05
    thrust_max_g: float = 2.0
    rate_max_rad_s: float = 4.0

    def __post_init__(self) -> None:
        for name in (
            "pos_p_xy_1_s",
            "pos_p_z_1_s",
            "vel_p_xy_1_s",
            "vel_p_z_1_s",
            "att_p_rp_1_s",
            "att_p_yaw_1_s",
        ):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0 (got {getattr(self, name)})")
        for name in (
            "vel_i_xy_1_s2",
            "vel_d_xy",
            "vel_i_z_1_s2",
            "vel_d_z",
            "vel_d_tau_s",
            "integrator_max_m_s2",
        ):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0 (got {getattr(self, name)})")
        for name in ("max_speed_m_s", "search_speed_m_s", "rate_max_rad_s", "integrate_error_m"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0 (got {getattr(self, name)})")
        if not 0.0 < self.tilt_max_deg < 90.0:
            raise ValueError(f"tilt_max_deg must be in (0, 90) (got {self.tilt_max_deg})")
        if not 0.0 <= self.thrust_min_g < self.thrust_max_g:
            raise ValueError(
                f"need 0 <= thrust_min_g < thrust_max_g (got {self.thrust_min_g}, {self.thrust_max_g})"
            )


@dataclass(frozen=True, slots=True)
class BaselineState:
    fresh: bool
    integ: Vec3  # velocity-loop integrator (m/s^2)
    ev_f: Vec3  # filtered velocity error for the D term


def baseline_start() -> BaselineState:
    return BaselineState(True, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def baseline_step(
    cfg: BaselineConfig,
    air: AirframeConfig,
    st: BaselineState,
    t_s: float,
    dt_s: float,
    ref: TrackingReference,
    veh: VehicleSample,
) -> tuple[BaselineState, ControlCommand]:
    del t_s  # time-invariant
    m, g = air.mass_kg, air.gravity_m_s2
    r = veh.r_b_i
    ex, ey, ez = ref.p_e_ned_m
    # position P -> velocity setpoint (correction capped), plus the target's velocity
    cx, cy, cz = -cfg.pos_p_xy_1_s * ex, -cfg.pos_p_xy_1_s * ey, -cfg.pos_p_z_1_s * ez
    cn = math.sqrt(cx * cx + cy * cy + cz * cz)
    saturated = False
    env = ref.envelope  # (E1), companion/entry.py
    vcap = (cfg.search_speed_m_s if ref.search else cfg.max_speed_m_s) * env
    if cn > vcap:
        s = vcap / cn
        cx, cy, cz, saturated = cx * s, cy * s, cz * s, True
    vf, af = ref.v_ff_ned_m_s, ref.a_ff_ned_m_s2
    vsx, vsy, vsz = vf[0] + cx, vf[1] + cy, vf[2] + cz
    mu = veh.mu_ned_m_s
    evx, evy, evz = vsx - mu[0], vsy - mu[1], vsz - mu[2]
    if st.fresh:
        efx, efy, efz = evx, evy, evz
    else:
        gd = lowpass_gain(dt_s, cfg.vel_d_tau_s)
        efx = st.ev_f[0] + (evx - st.ev_f[0]) * gd
        efy = st.ev_f[1] + (evy - st.ev_f[1]) * gd
        efz = st.ev_f[2] + (evz - st.ev_f[2]) * gd
    if cfg.vel_d_tau_s > 0.0 and not st.fresh:
        dex, dey, dez = (
            (evx - efx) / cfg.vel_d_tau_s,
            (evy - efy) / cfg.vel_d_tau_s,
            (evz - efz) / cfg.vel_d_tau_s,
        )
    else:
        dex = dey = dez = 0.0
    ix, iy, iz = st.integ
    # acceleration setpoint (NED)
    ax = af[0] + cfg.vel_p_xy_1_s * evx + ix + cfg.vel_d_xy * dex
    ay = af[1] + cfg.vel_p_xy_1_s * evy + iy + cfg.vel_d_xy * dey
    az = af[2] + cfg.vel_p_z_1_s * evz + iz + cfg.vel_d_z * dez
    if ref.level:
        ax = ay = 0.0
    # specific thrust vector f = a - g e3 must point up: f_z <= -0.2 g; tilt limit keeps f_z
    fx, fy, fz = ax, ay, az - g
    fz_min, fz_max = -cfg.thrust_max_g * g, -0.2 * g
    if fz > fz_max:
        fz, saturated = fz_max, True
    elif fz < fz_min:
        fz, saturated = fz_min, True
    fh = math.sqrt(fx * fx + fy * fy)
    fh_max = -fz * math.tan(math.radians(cfg.tilt_max_deg)) * env
    if fh > fh_max:
        s = fh_max / fh
        fx, fy, saturated = fx * s, fy * s, True
    fn = math.sqrt(fx * fx + fy * fy + fz * fz)
    # desired body down-axis and collective thrust projected on the current axis (as PX4)
    dx, dy, dz = -fx / fn, -fy / fn, -fz / fn
    r13, r23, r33 = r[2], r[5], r[8]
    thrust = -m * (fx * r13 + fy * r23 + fz * r33)
    tmin, tmax = cfg.thrust_min_g * m * g, cfg.thrust_max_g * m * g
    if thrust < tmin:
        thrust, saturated = tmin, True
    elif thrust > tmax:
        thrust, saturated = tmax, True
    # integrator with anti-windup (frozen while saturated or far from the target)
    near = ex * ex + ey * ey + ez * ez < cfg.integrate_error_m * cfg.integrate_error_m
    if near and not saturated and not ref.level and dt_s > 0.0:
        lim = cfg.integrator_max_m_s2

        def _c(x: float) -> float:
            return -lim if x < -lim else lim if x > lim else x

        ix = _c(ix + cfg.vel_i_xy_1_s2 * evx * dt_s)
        iy = _c(iy + cfg.vel_i_xy_1_s2 * evy * dt_s)
        iz = _c(iz + cfg.vel_i_z_1_s2 * evz * dt_s)
    # reduced attitude: omega_I = k (R3 x R3d), body rates = R^T omega_I (x, y only)
    wx = r23 * dz - r33 * dy
    wy = r33 * dx - r13 * dz
    wz = r13 * dy - r23 * dx
    k = cfg.att_p_rp_1_s
    p_cmd = k * (r[0] * wx + r[3] * wy + r[6] * wz)
    q_cmd = k * (r[1] * wx + r[4] * wy + r[7] * wz)
    # yaw: exact inverse of psi_dot = (s_phi q + c_phi r) / c_theta for psi_dot = k_yaw (psi_d - psi)
    phi, theta, psi = veh.euler_rad
    psi_e = wrap_pi(psi - ref.yaw_ref_rad)
    cf = math.cos(phi)
    if abs(cf) < 0.2:
        cf = 0.2 if cf >= 0.0 else -0.2
    r_cmd = (math.cos(theta) * (-cfg.att_p_yaw_1_s * psi_e) - math.sin(phi) * q_cmd) / cf
    rm = cfg.rate_max_rad_s * env
    p_cmd = -rm if p_cmd < -rm else rm if p_cmd > rm else p_cmd
    q_cmd = -rm if q_cmd < -rm else rm if q_cmd > rm else q_cmd
    r_cmd = -rm if r_cmd < -rm else rm if r_cmd > rm else r_cmd
    new = BaselineState(False, (ix, iy, iz), (efx, efy, efz))
    nan = math.nan
    cmd = ControlCommand(
        thrust,
        (p_cmd, q_cmd, r_cmd),
        (nan, nan, nan),
        (vsx, vsy, vsz),
        (mu[0] - vsx, mu[1] - vsy, mu[2] - vsz),
        (r13 - (-fx / fn), r23 - (-fy / fn)),
        psi_e,
        (p_cmd, q_cmd, r_cmd),
        saturated,
    )
    return new, cmd
