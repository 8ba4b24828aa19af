"""companion.homing: each stage of homing_step alone, against the numpy reference and analytic values.

Every stage is fed the reference's own upstream signals (not the fast code's), so a stage is
checked by itself: velocity_reference (17)-(19), thrust_demand (23)/(27)/(29)-(30), tilt_rates
(26)/(33)/(37), yaw_rate (40)-(43), rate_setpoint (35)/(42), adaptation (18)/(19)/(28).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings

from companion.homing import (
    AirframeConfig,
    HomingConfig,
    ThrustDemand,
    TiltRates,
    TrackingReference,
    VehicleSample,
    VelocityReference,
    YawRate,
    adaptation,
    homing_start,
    rate_setpoint,
    thrust_demand,
    tilt_rates,
    velocity_reference,
    yaw_rate,
)
from companion.mathutil import rotation_zyx
from tests.companion.test_homing_reference import _close, cases, reference_homing

pytestmark = pytest.mark.timeout(120)

CFG = HomingConfig()
AIR = AirframeConfig()


def _run_reference(case):
    inner: dict = {}
    state, cmd = reference_homing(*case, inner=inner)
    return state, cmd, inner


def _t(v) -> tuple[float, ...]:
    return tuple(float(x) for x in v)


def _vref(state, cmd, inner) -> VelocityReference:
    """The reference's (17)-(19) signals as the stage's output type."""
    return VelocityReference(
        th_p_m_s=_t(cmd["th_p_m_s"]),  # type: ignore[arg-type]
        th_p_sq_m2_s2=inner["th2"],
        den_m_s=inner["den"],
        basis=_t(inner["basis"]),  # type: ignore[arg-type]
        fb_s=_t(state["fb_s"]),  # type: ignore[arg-type]
        fb_f=_t(state["fb_f"]),  # type: ignore[arg-type]
        mu_star_ned_m_s=_t(cmd["mu_star_ned_m_s"]),  # type: ignore[arg-type]
        dmu_star_ned_m_s2=_t(inner["dmu_star"]),  # type: ignore[arg-type]
        capped=bool(inner["capped"]),
        slewed=bool(inner["slewed"]),
    )


def _demand(cmd, inner) -> ThrustDemand:
    return ThrustDemand(
        mu_e_ned_m_s=_t(cmd["mu_e_ned_m_s"]),  # type: ignore[arg-type]
        thrust_n=float(cmd["thrust_n"]),
        xi=_t(inner["xi"]),  # type: ignore[arg-type]
        act_sat=bool(inner["act_sat"]),
    )


SETTINGS = settings(max_examples=200, deadline=None, derandomize=True)


@SETTINGS
@given(cases())
def test_velocity_reference_is_eq17_to_19_of_the_reference(case):
    cfg, _air, s, t, dt, ref, veh = case
    state, cmd, inner = _run_reference(case)
    vr = velocity_reference(cfg, s, t, dt, ref, veh.mu_ned_m_s)
    want = _vref(state, cmd, inner)
    for name in ("th_p_m_s", "th_p_sq_m2_s2", "den_m_s", "basis", "fb_s", "fb_f", "mu_star_ned_m_s", "dmu_star_ned_m_s2"):  # fmt: skip
        assert _close(getattr(vr, name), getattr(want, name)), name
    assert (vr.capped, vr.slewed) == (want.capped, want.slewed)


@SETTINGS
@given(cases())
def test_thrust_demand_is_eq23_27_29_30_of_the_reference(case):
    cfg, air, s, _t0, _dt, ref, veh = case
    state, cmd, inner = _run_reference(case)
    td = thrust_demand(cfg, air, s, ref, veh, _vref(state, cmd, inner))
    want = _demand(cmd, inner)
    assert _close(td.mu_e_ned_m_s, want.mu_e_ned_m_s)
    assert _close(td.thrust_n, want.thrust_n)
    assert _close(td.xi, want.xi)
    assert td.act_sat is want.act_sat


@SETTINGS
@given(cases())
def test_tilt_rates_is_eq26_33_37_of_the_reference(case):
    cfg, air, s, _t0, dt, ref, veh = case
    state, cmd, inner = _run_reference(case)
    tr = tilt_rates(cfg, air, s, dt, ref, veh, _demand(cmd, inner))
    assert _close(tr.xi_hat, state["xi_hat"])
    assert _close(tr.rb3e, cmd["rb3e"])
    assert _close(tr.alpha_rp_rad_s, inner["alpha_R"])


@SETTINGS
@given(cases())
def test_yaw_rate_is_eq40_to_43_of_the_reference(case):
    cfg, _air, s, _t0, dt, ref, veh = case
    state, cmd, inner = _run_reference(case)
    yr = yaw_rate(cfg, s, dt, ref, veh)
    assert _close(yr.psi_hat_c_rad, state["psi_hat_c_rad"])
    assert _close(yr.psi_e_rad, cmd["psi_e_rad"])
    assert _close(yr.alpha_r_rad_s, inner["alpha_r"])


@SETTINGS
@given(cases())
def test_rate_setpoint_is_the_rate_limit_and_dsc_filters_2_and_4_of_the_reference(case):
    cfg, _air, s, _t0, dt, ref, _veh = case
    state, cmd, inner = _run_reference(case)
    tr = TiltRates(xi_hat=(0.0, 0.0), rb3e=(0.0, 0.0), alpha_rp_rad_s=_t(inner["alpha_R"]))  # type: ignore[arg-type]
    yr = YawRate(psi_hat_c_rad=0.0, psi_e_rad=0.0, alpha_r_rad_s=float(inner["alpha_r"]))
    rs = rate_setpoint(cfg, s, dt, ref, tr, yr)
    assert _close(rs.alpha_cmd_rad_s, cmd["alpha_cmd_rad_s"])
    assert _close(rs.alpha_hat_rad_s, state["alpha_hat"])


@SETTINGS
@given(cases())
def test_adaptation_is_eq18_19_28_of_the_reference(case):
    cfg, _air, s, _t0, dt, ref, veh = case
    state, cmd, inner = _run_reference(case)
    ad = adaptation(cfg, s, dt, ref, veh, _vref(state, cmd, inner), _demand(cmd, inner))
    assert _close(ad.rho_hat_m_s, state["rho_hat_m_s"])
    assert _close(ad.theta_hat, state["theta_hat"])
    assert _close(ad.sigma_hat_frd_m_s2, state["sigma_hat_frd_m_s2"])


# ------------------------------------------------------------------ analytic values
def _veh(mu=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)):
    return VehicleSample(mu, euler, rates, rotation_zyx(*euler))


def _ref(p_e=(0.0, 0.0, 0.0), yaw=0.0, **kw):
    return TrackingReference(p_e, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), yaw, **kw)


def test_velocity_reference_is_minus_th_p_when_nothing_limits_it():
    """(17) with rho_hat = 0, Theta_hat = 0, no slew limit: mu* = -th_p = -k1 (p_Q - p_t), dmu*/dt = 0 (fresh)."""
    cfg = replace(CFG, mu_star_accel_max_m_s2=0.0)
    vr = velocity_reference(
        cfg, homing_start(0.0, 0.0), 0.0, 0.01, _ref(p_e=(0.4, -0.2, 0.1)), (0.0, 0.0, 0.0)
    )
    assert vr.th_p_m_s == pytest.approx((0.4, -0.2, 0.1))
    assert vr.mu_star_ned_m_s == pytest.approx((-0.4, 0.2, -0.1))
    assert vr.dmu_star_ned_m_s2 == (0.0, 0.0, 0.0)
    assert vr.th_p_sq_m2_s2 == pytest.approx(0.21)
    assert vr.den_m_s == pytest.approx(math.sqrt(1.0 + CFG.h_min_m2_s2 + 0.21))  # h_p(0) = 1 + h_min
    assert not vr.capped and not vr.slewed


def test_thrust_demand_in_hover_is_the_weight_and_a_level_xi():
    """(27) with mu_e = 0 and nothing else: zeta = g e3, (29) T = m g, (30) xi = 0."""
    vr = velocity_reference(CFG, homing_start(0.0, 0.0), 0.0, 0.0, _ref(), (0.0, 0.0, 0.0))
    td = thrust_demand(CFG, AIR, homing_start(0.0, 0.0), _ref(), _veh(), vr)
    assert td.thrust_n == pytest.approx(AIR.mass_kg * AIR.gravity_m_s2)
    assert td.xi == pytest.approx((0.0, 0.0), abs=1e-15) and td.mu_e_ned_m_s == (0.0, 0.0, 0.0)
    assert not td.act_sat


def test_tilt_rates_level_and_fresh_is_minus_k3_rb3e_through_r_hat_inverse():
    """(26) fresh: xi_hat = xi, dxi_hat/dt = 0; (33) at level Rb3e = -xi; (37) at level and yaw 0,
    R_hat^-1 b = (-b2, b1) with b = -k3 Rb3e."""
    td = ThrustDemand(mu_e_ned_m_s=(0.0, 0.0, 0.0), thrust_n=10.0, xi=(0.1, -0.05), act_sat=False)
    tr = tilt_rates(CFG, AIR, homing_start(0.0, 0.0), 0.01, _ref(), _veh(), td)
    k3 = CFG.k3_1_s
    assert tr.xi_hat == (0.1, -0.05) and tr.rb3e == pytest.approx((-0.1, 0.05))
    # b = -k3 Rb3e = (0.1 k3, -0.05 k3); R_hat^-1 b = (R21 b1 - R11 b2, R22 b1 - R12 b2) / R33 = (-b2, b1)
    assert tr.alpha_rp_rad_s == pytest.approx((0.05 * k3, 0.1 * k3))


def test_yaw_rate_level_and_fresh_is_minus_k4_psi_e():
    """(40) fresh: psi_hat_c = psi_d, dpsi_hat_c/dt = 0; (41) psi_e = psi - psi_d; (43) at level: -k4 psi_e."""
    yr = yaw_rate(CFG, homing_start(0.0, 0.0), 0.01, _ref(yaw=0.3), _veh(euler=(0.0, 0.0, 0.5)))
    assert yr.psi_hat_c_rad == 0.3
    assert yr.psi_e_rad == pytest.approx(0.2)
    assert yr.alpha_r_rad_s == pytest.approx(-CFG.k4_1_s * 0.2)


def test_rate_setpoint_clips_then_filters_exactly():
    """(35)/(42): alpha clipped to rate_max, then alpha_hat += (alpha - alpha_hat)(1 - e^{-dt/kappa})."""
    s = replace(homing_start(0.0, 0.0), fresh=False, alpha_hat=(0.0, 1.0, 0.0))
    tr = TiltRates(xi_hat=(0.0, 0.0), rb3e=(0.0, 0.0), alpha_rp_rad_s=(10.0, 0.0))
    yr = YawRate(psi_hat_c_rad=0.0, psi_e_rad=0.0, alpha_r_rad_s=-0.5)
    rs = rate_setpoint(CFG, s, 0.01, _ref(), tr, yr)
    g2, g4 = 1.0 - math.exp(-0.01 / CFG.kappa2_s), 1.0 - math.exp(-0.01 / CFG.kappa4_s)
    assert rs.alpha_cmd_rad_s == (CFG.rate_max_rad_s, 0.0, -0.5)
    assert rs.alpha_hat_rad_s == pytest.approx((CFG.rate_max_rad_s * g2, 1.0 - g2, -0.5 * g4))


def test_adaptation_is_frozen_while_saturated_and_integrates_eq28_otherwise():
    s = replace(homing_start(0.0, 0.0), fresh=False, rho_hat_m_s=0.1)
    vr = velocity_reference(CFG, s, 1.0, 0.01, _ref(p_e=(0.2, 0.0, 0.0)), (0.0, 0.0, 0.0))
    td = ThrustDemand(mu_e_ned_m_s=(0.5, 0.0, 0.0), thrust_n=10.0, xi=(0.0, 0.0), act_sat=False)
    ad = adaptation(CFG, s, 0.01, _ref(p_e=(0.2, 0.0, 0.0)), _veh(), vr, td)
    # (28) at level: sigma_b += lambda dt mu_e
    assert ad.sigma_hat_frd_m_s2 == pytest.approx((CFG.lambda_sigma * 0.01 * 0.5, 0.0, 0.0))
    assert ad.rho_hat_m_s > 0.1  # (18): k1 k2 |th_p|^2 / den outweighs the leak here
    frozen = adaptation(CFG, s, 0.01, _ref(p_e=(0.2, 0.0, 0.0)), _veh(), vr, replace(td, act_sat=True))
    assert (frozen.rho_hat_m_s, frozen.theta_hat, frozen.sigma_hat_frd_m_s2) == (
        s.rho_hat_m_s,
        s.theta_hat,
        s.sigma_hat_frd_m_s2,
    )
    assert np.all(np.abs(ad.theta_hat) <= CFG.theta_max_m_s)
