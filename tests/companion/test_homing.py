"""The homing controller (17)-(43): equilibria, signs, exact filters, saturations, adaptation gates."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from companion.homing import (
    AirframeConfig,
    HomingConfig,
    TrackingReference,
    VehicleSample,
    homing_start,
    homing_step,
    paper_literal_homing,
)
from companion.mathutil import rotation_zyx, wrap_pi

pytestmark = pytest.mark.timeout(60)

CFG = HomingConfig()
# the equations themselves, without the reference's slew limit and the cap on k1 th_p in (27)
LAW = replace(CFG, mu_star_accel_max_m_s2=0.0, search_accel_max_m_s2=0.0, backstep_accel_max_m_s2=1e9)
AIR = AirframeConfig()
MG = AIR.mass_kg * AIR.gravity_m_s2


def _veh(mu=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)):
    return VehicleSample(mu, euler, rates, rotation_zyx(*euler))


def _ref(p_e=(0.0, 0.0, 0.0), v_ff=(0.0, 0.0, 0.0), a_ff=(0.0, 0.0, 0.0), yaw=0.0, **kw):
    return TrackingReference(p_e, v_ff, a_ff, yaw, **kw)


def test_rotation_matches_scipy_zyx():
    e = (0.3, -0.2, 2.5)
    r = Rotation.from_euler("ZYX", [e[2], e[1], e[0]]).as_matrix()
    assert rotation_zyx(*e) == pytest.approx(tuple(r.flatten()), abs=1e-12)


def test_hover_on_target_needs_the_weight_and_no_rates():
    st0 = homing_start(0.0, 0.0)
    st1, cmd = homing_step(CFG, AIR, st0, 0.0, 0.0, _ref(), _veh())
    assert cmd.thrust_n == pytest.approx(MG)
    assert cmd.rate_frd_rad_s == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    _, cmd2 = homing_step(CFG, AIR, st1, 0.01, 0.01, _ref(), _veh())
    assert cmd2.thrust_n == pytest.approx(MG) and cmd2.rate_frd_rad_s == pytest.approx((0, 0, 0), abs=1e-12)


def test_target_ahead_pitches_the_nose_down_and_target_above_adds_thrust():
    """p_e = p_Q - p_t: a target 1 m north gives mu* north, zeta_1 < 0, xi_1 < 0: a nose-down pitch rate."""
    st0 = homing_start(0.0, 0.0)
    _, cmd = homing_step(LAW, AIR, st0, 0.0, 0.0, _ref(p_e=(-1.0, 0.0, 0.0)), _veh())
    assert cmd.mu_star_ned_m_s[0] > 0.0
    assert cmd.rate_frd_rad_s[1] < 0.0  # q < 0: pitch down, thrust tilts north
    assert abs(cmd.rate_frd_rad_s[0]) < 1e-9
    _, up = homing_step(LAW, AIR, st0, 0.0, 0.0, _ref(p_e=(0.0, 0.0, 0.5)), _veh())  # vehicle below target
    assert up.thrust_n > MG
    _, east = homing_step(LAW, AIR, st0, 0.0, 0.0, _ref(p_e=(0.0, -1.0, 0.0)), _veh())
    assert east.rate_frd_rad_s[0] > 0.0  # target east: roll right


@settings(max_examples=50, deadline=None, derandomize=True)
@given(
    roll=st.floats(-1.0, 1.0),
    pitch=st.floats(-1.0, 1.0),
    yaw=st.floats(-3.1, 3.1),
    p_e=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
)
def test_eq37_rates_move_the_thrust_axis_as_eq38_demands(roll, pitch, yaw, p_e):
    """(32) inverted in (37): flying the commanded [p, q] = alpha_R for an instant moves [R13, R23] at
    R_hat alpha_R = -k3 Rb3e (fresh filters: dxi_hat/dt = 0; no cross term), the closed loop (38).
    The attitude is propagated by scipy (dR/dt = R S(omega)), independently of the controller."""
    cfg = replace(LAW, rate_max_rad_s=1e6, use_xi_dot_feedforward=False)
    euler = (roll, pitch, yaw)
    _, cmd = homing_step(
        cfg, AIR, homing_start(0.0, yaw), 0.0, 0.0, _ref(p_e=p_e, yaw=yaw), _veh(euler=euler)
    )
    p, q, _ = cmd.alpha_cmd_rad_s
    r = Rotation.from_euler("ZYX", [yaw, pitch, roll])
    h = 1e-7
    m1, m2 = r.as_matrix(), (r * Rotation.from_rotvec(np.array([p, q, 0.0]) * h)).as_matrix()
    rate = ((m2[0, 2] - m1[0, 2]) / h, (m2[1, 2] - m1[1, 2]) / h)
    expected = (-cfg.k3_1_s * cmd.rb3e[0], -cfg.k3_1_s * cmd.rb3e[1])
    assert rate == pytest.approx(expected, rel=1e-5, abs=1e-5)
    r_hat = np.array([[-m1[0, 1], m1[0, 0]], [-m1[1, 1], m1[1, 0]]])
    assert np.linalg.det(r_hat) == pytest.approx(m1[2, 2], abs=1e-12)  # (32): det R_hat = R33


def test_yaw_reference_filter_matches_its_exact_discrete_response():
    """(40): kappa3 dpsi_hat_c/dt + psi_hat_c = psi_d, discretised exactly: 1 - exp(-k dt / kappa3)."""
    dt = 0.01
    st_ = homing_start(0.0, 0.0)
    st_, _ = homing_step(CFG, AIR, st_, 0.0, 0.0, _ref(yaw=0.0), _veh())  # initialise at 0
    for k in range(1, 40):
        st_, cmd = homing_step(CFG, AIR, st_, k * dt, dt, _ref(yaw=0.5), _veh())
        expected = 0.5 * (1.0 - math.exp(-k * dt / CFG.kappa3_s))
        assert st_.psi_hat_c_rad == pytest.approx(expected, abs=1e-12)
        assert cmd.psi_e_rad == pytest.approx(-expected, abs=1e-12)  # psi = 0


def test_dsc_filter_4_matches_its_exact_discrete_response():
    """(42): kappa4 dalpha_hat_r/dt + alpha_hat_r = alpha_r, here with alpha_r = -(s_phi/c_phi) q (43)
    held constant (psi_e = 0): alpha_hat_r(k) = alpha_r (1 - exp(-k dt / kappa4))."""
    dt, phi, q = 0.01, 0.2, 0.5
    euler = (phi, 0.0, 0.0)
    st_ = homing_start(0.0, 0.0)
    st_, _ = homing_step(LAW, AIR, st_, 0.0, 0.0, _ref(), _veh(euler=euler))  # q = 0: initialised at 0
    alpha_r = -math.tan(phi) * q
    for k in range(1, 10):
        st_, cmd = homing_step(LAW, AIR, st_, k * dt, dt, _ref(), _veh(euler=euler, rates=(0.0, q, 0.0)))
        assert cmd.alpha_cmd_rad_s[2] == pytest.approx(alpha_r, abs=1e-12)
        assert cmd.rate_frd_rad_s[2] == pytest.approx(
            alpha_r * (1 - math.exp(-k * dt / LAW.kappa4_s)), abs=1e-12
        )


def test_yaw_filter_and_error_wrap_across_pi():
    st_ = homing_start(0.0, math.pi - 0.05)
    st_, _ = homing_step(
        CFG, AIR, st_, 0.0, 0.0, _ref(yaw=math.pi - 0.05), _veh(euler=(0.0, 0.0, math.pi - 0.05))
    )
    for k in range(1, 200):
        st_, cmd = homing_step(
            CFG, AIR, st_, k * 0.01, 0.01, _ref(yaw=-math.pi + 0.05), _veh(euler=(0.0, 0.0, math.pi - 0.05))
        )
        assert abs(cmd.psi_e_rad) <= 0.1 + 1e-9  # never the long way round
    assert wrap_pi(st_.psi_hat_c_rad - (-math.pi + 0.05)) == pytest.approx(0.0, abs=1e-4)
    assert cmd.rate_frd_rad_s[2] > 0.0  # turn through pi, the short way


def test_filters_start_at_their_inputs():
    """Every filter state starts at its input (no initial filter transient)."""
    st0 = homing_start(0.0, 0.3)
    st1, cmd = homing_step(CFG, AIR, st0, 0.0, 0.01, _ref(p_e=(-0.2, 0.1, 0.0), yaw=0.3), _veh())
    assert st1.alpha_hat == pytest.approx(cmd.alpha_cmd_rad_s)
    assert st1.psi_hat_c_rad == 0.3
    assert not st1.fresh


extreme = st.floats(-1e6, 1e6)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    p_e=st.tuples(extreme, extreme, extreme),
    v_ff=st.tuples(extreme, extreme, extreme),
    mu=st.tuples(st.floats(-100, 100), st.floats(-100, 100), st.floats(-100, 100)),
    euler=st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1)),
    rates=st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-20, 20)),
)
def test_saturations_hold_under_extreme_inputs(p_e, v_ff, mu, euler, rates):
    st_ = homing_start(0.0, 0.0)
    for k in range(3):
        st_, cmd = homing_step(CFG, AIR, st_, k * 0.01, 0.01, _ref(p_e, v_ff, v_ff), _veh(mu, euler, rates))
        assert CFG.thrust_min_g * MG - 1e-9 <= cmd.thrust_n <= CFG.thrust_max_g * MG + 1e-9
        assert all(abs(r) <= CFG.rate_max_rad_s + 1e-9 for r in cmd.rate_frd_rad_s)
        assert all(math.isfinite(x) for x in (*cmd.rate_frd_rad_s, *st_.theta_hat, *st_.sigma_hat_frd_m_s2))
        assert 0.0 <= st_.rho_hat_m_s <= CFG.rho_max_m_s


def test_tilt_demand_is_limited_before_use():
    st0 = homing_start(0.0, 0.0)
    _, cmd = homing_step(LAW, AIR, st0, 0.0, 0.0, _ref(p_e=(-100.0, 0.0, 0.0)), _veh())
    # xi = c_phi c_theta zeta_h / zeta_3 (level: c = 1): its size is the tilt limit's tangent
    xi = -cmd.rb3e[0]  # Rb3e = R13 - xi_hat with R13 = 0
    assert xi < 0.0  # target north: thrust axis tilted north (R13 < 0)
    assert abs(xi) == pytest.approx(math.tan(math.radians(CFG.tilt_max_deg)), rel=1e-9)
    assert cmd.saturated


def test_the_velocity_reference_starts_at_the_vehicle_and_slews_at_the_acceleration_limit():
    """mu* (feedback part) starts at the vehicle's own velocity relative to the target and moves
    toward the law's value at most mu_star_accel_max (search_accel_max while searching)."""
    st_ = homing_start(0.0, 0.0)
    far = _ref(p_e=(-10.0, 0.0, 0.0), v_ff=(1.0, 0.0, 0.0))
    st_, cmd = homing_step(CFG, AIR, st_, 0.0, 0.0, far, _veh(mu=(0.2, 0.0, 0.0)))
    assert cmd.mu_star_ned_m_s == pytest.approx((0.2, 0.0, 0.0))  # mu_e = 0 at the start
    for k in range(1, 11):
        st_, cmd = homing_step(CFG, AIR, st_, k * 0.01, 0.01, far, _veh(mu=(0.2, 0.0, 0.0)))
    assert cmd.mu_star_ned_m_s[0] == pytest.approx(0.2 + 10 * 0.01 * CFG.mu_star_accel_max_m_s2)
    st_s = homing_start(0.0, 0.0)
    search = replace(far, search=True)
    for k in range(11):
        st_s, cmd_s = homing_step(
            CFG, AIR, st_s, k * 0.01, 0.01 if k else 0.0, search, _veh(mu=(0.2, 0.0, 0.0))
        )
    assert cmd_s.mu_star_ned_m_s[0] == pytest.approx(0.2 + 10 * 0.01 * CFG.search_accel_max_m_s2)
    # and it reaches the law's value: 1 + capped feedback
    for k in range(11, 800):
        st_s, cmd_s = homing_step(CFG, AIR, st_s, k * 0.01, 0.01, search, _veh(mu=(0.2, 0.0, 0.0)))
    assert cmd_s.mu_star_ned_m_s[0] == pytest.approx(1.0 + CFG.search_feedback_speed_m_s, abs=0.05)


def test_adaptation_is_gated_by_the_error_and_frozen_while_saturated():
    st0 = homing_start(0.0, 0.0)
    st_, _ = homing_step(CFG, AIR, st0, 0.0, 0.0, _ref(), _veh())
    small = _ref(p_e=(0.2, 0.0, 0.0))
    big = _ref(p_e=(2.0, 0.0, 0.0))
    s_small, _ = homing_step(CFG, AIR, st_, 0.01, 0.01, small, _veh())
    assert s_small.rho_hat_m_s > 0.0 and s_small.theta_hat[6] < 0.0  # (18) grows, (19) opposes th_p
    s_big, _ = homing_step(CFG, AIR, st_, 0.01, 0.01, big, _veh())
    assert s_big.rho_hat_m_s == 0.0 and s_big.theta_hat == st_.theta_hat  # |e| > adapt_error_m
    s_off, _ = homing_step(CFG, AIR, st_, 0.01, 0.01, replace(small, adapt=False), _veh())
    assert s_off.theta_hat == st_.theta_hat


def test_eq28_sigma_hat_integrates_plus_lambda_y_transpose_mu_e():
    """dsigma_hat/dt = +Lambda Y^T mu_e with Y = R: a vehicle sinking faster than wanted raises sigma_z."""
    st0 = homing_start(0.0, 0.0)
    st_, _ = homing_step(LAW, AIR, st0, 0.0, 0.0, _ref(), _veh(mu=(0.0, 0.0, 0.1)))
    st1, cmd = homing_step(LAW, AIR, st_, 0.01, 0.01, _ref(), _veh(mu=(0.0, 0.0, 0.1)))
    assert cmd.mu_e_ned_m_s[2] == pytest.approx(0.1)
    assert st1.sigma_hat_frd_m_s2[2] == pytest.approx(CFG.lambda_sigma * 0.1 * 0.01)
    # yawed 90 deg: a north velocity error is the body's -y axis
    yawed = _veh(mu=(0.1, 0.0, 0.0), euler=(0.0, 0.0, math.pi / 2))
    st2, _ = homing_step(LAW, AIR, homing_start(0.0, math.pi / 2), 0.0, 0.0, _ref(yaw=math.pi / 2), yawed)
    st3, _ = homing_step(LAW, AIR, st2, 0.01, 0.01, _ref(yaw=math.pi / 2), yawed)
    assert st3.sigma_hat_frd_m_s2[1] == pytest.approx(-0.1 * 0.01, abs=1e-12)


def test_robust_gain_is_capped_and_leaks():
    cfg = replace(CFG, rho_max_m_s=0.05)
    st_ = homing_start(0.0, 0.0)
    for k in range(300):
        st_, _ = homing_step(cfg, AIR, st_, k * 0.01, 0.01, _ref(p_e=(0.5, 0.0, 0.0)), _veh())
    assert st_.rho_hat_m_s == pytest.approx(0.05)
    for k in range(300, 400):
        st_, _ = homing_step(cfg, AIR, st_, k * 0.01, 0.01, _ref(), _veh())
    assert st_.rho_hat_m_s == pytest.approx(0.05 * (1 - 0.01 * CFG.rho_leak_1_s) ** 99, rel=1e-3)


def test_paper_literal_preset_keeps_the_printed_gains():
    lit = paper_literal_homing()
    assert (lit.k1_1_s, lit.k2, lit.k3_1_s, lit.k4_1_s) == (2.0, 2.0, 10.0, 10.0)
    assert (lit.kappa1_s, lit.kappa2_s, lit.kappa3_s, lit.kappa4_s) == (5.0, 5.0, 5.0, 5.0)
    assert lit.k_mu_1_s == (10.0, 10.0, 10.0) and lit.gamma == 100.0
    assert lit.h_min_m2_s2 == 0.0 and lit.cross_term_gain == 1.0


def test_fast_positional_constructors_build_the_same_frozen_objects():
    """mathutil.frozen_maker: used for the per-step states; identical to the dataclass __init__."""
    import dataclasses

    from companion.homing import ControlCommand, HomingState
    from companion.mathutil import frozen_maker

    args = (
        1.0,
        False,
        (0.1, 0.2),
        (0.0, 1.0, 2.0),
        0.3,
        (0.0, 0.0, 0.0),
        (0.1, 0.0, 0.0),
        0.2,
        (0.5,) * 9,
        (0.1, 0.2, 0.3),
    )
    a, b = HomingState(*args), frozen_maker(HomingState)(*args)
    assert a == b and type(b) is HomingState
    with pytest.raises(dataclasses.FrozenInstanceError):
        b.rho_hat_m_s = 1.0  # type: ignore[misc]
    assert dataclasses.replace(b, rho_hat_m_s=0.4).rho_hat_m_s == 0.4
    c = frozen_maker(ControlCommand)(
        1.0, (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0), 0.0, (0, 0, 0), False
    )
    assert c == ControlCommand(1.0, (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0), 0.0, (0, 0, 0), False)
    with pytest.raises(TypeError, match="__post_init__"):
        frozen_maker(HomingConfig)
