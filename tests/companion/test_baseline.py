"""The PX4-style cascade baseline: same interface as the paper controller, PX4's structure."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.baseline import BaselineConfig, baseline_start, baseline_step
from companion.homing import AirframeConfig, TrackingReference, VehicleSample
from companion.mathutil import rotation_zyx

pytestmark = pytest.mark.timeout(60)

CFG = BaselineConfig()
AIR = AirframeConfig()
MG = AIR.mass_kg * AIR.gravity_m_s2


def _veh(mu=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)):
    return VehicleSample(mu, euler, rates, rotation_zyx(*euler))


def _ref(p_e=(0.0, 0.0, 0.0), v_ff=(0.0, 0.0, 0.0), a_ff=(0.0, 0.0, 0.0), yaw=0.0, **kw):
    return TrackingReference(p_e, v_ff, a_ff, yaw, **kw)


def test_hover_on_target_needs_the_weight_and_no_rates():
    _, cmd = baseline_step(CFG, AIR, baseline_start(), 0.0, 0.0, _ref(), _veh())
    assert cmd.thrust_n == pytest.approx(MG)
    assert cmd.rate_frd_rad_s == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_cascade_gains_compose():
    """Position error 1 m north, at rest: v_sp = 0.95 m/s, a_sp = 1.8 * 0.95 m/s^2 north."""
    _, cmd = baseline_step(CFG, AIR, baseline_start(), 0.0, 0.0, _ref(p_e=(-1.0, 0.0, 0.0)), _veh())
    assert cmd.mu_star_ned_m_s == pytest.approx((0.95, 0.0, 0.0))
    a = 1.8 * 0.95
    tilt = math.atan2(a, AIR.gravity_m_s2)
    assert -cmd.rb3e[0] == pytest.approx(-math.sin(tilt))  # desired R13: thrust axis tilted north
    # reduced-attitude P: |R3 x R3d| = sin(tilt error); q < 0: nose down
    assert cmd.rate_frd_rad_s[1] == pytest.approx(-CFG.att_p_rp_1_s * math.sin(tilt), rel=1e-9)
    # thrust projected on the current (level) axis keeps the vertical component
    assert cmd.thrust_n == pytest.approx(MG)


def test_feed_forward_acceleration_tilts_without_error():
    _, cmd = baseline_step(CFG, AIR, baseline_start(), 0.0, 0.0, _ref(a_ff=(0.0, 1.0, 0.0)), _veh())
    assert cmd.rate_frd_rad_s[0] > 0.0  # east acceleration: roll right


def test_tilt_is_limited_with_the_vertical_kept():
    _, capped = baseline_step(CFG, AIR, baseline_start(), 0.0, 0.0, _ref(p_e=(-100.0, 0.0, 0.0)), _veh())
    assert capped.mu_star_ned_m_s == pytest.approx((CFG.max_speed_m_s, 0.0, 0.0))  # velocity cap
    _, cmd = baseline_step(CFG, AIR, baseline_start(), 0.0, 0.0, _ref(a_ff=(100.0, 0.0, 0.0)), _veh())
    r13_d = -cmd.rb3e[0]
    assert abs(r13_d) == pytest.approx(math.sin(math.radians(CFG.tilt_max_deg)), rel=1e-9)
    assert cmd.saturated
    assert cmd.thrust_n == pytest.approx(MG)  # the vertical component is kept at level attitude


def test_integrator_removes_a_steady_velocity_error_and_winds_down_when_saturated():
    st_ = baseline_start()
    ref = _ref(v_ff=(0.1, 0.0, 0.0))
    for k in range(100):
        st_, _ = baseline_step(CFG, AIR, st_, k * 0.01, 0.01, ref, _veh())
    assert st_.integ[0] == pytest.approx(CFG.vel_i_xy_1_s2 * 0.1 * 0.99, rel=0.02)
    frozen, cmd = baseline_step(CFG, AIR, st_, 1.0, 0.01, _ref(p_e=(-100.0, 0.0, 0.0)), _veh())
    assert cmd.saturated and frozen.integ == st_.integ


def test_yaw_command_inverts_the_yaw_kinematics():
    _, cmd = baseline_step(CFG, AIR, baseline_start(), 0.0, 0.0, _ref(yaw=0.2), _veh())
    assert cmd.rate_frd_rad_s[2] == pytest.approx(CFG.att_p_yaw_1_s * 0.2)
    _, wrap = baseline_step(CFG, AIR, baseline_start(), 0.0, 0.0, _ref(yaw=-3.1), _veh(euler=(0.0, 0.0, 3.1)))
    assert wrap.rate_frd_rad_s[2] > 0.0  # the short way across pi


extreme = st.floats(-1e6, 1e6)


@settings(max_examples=150, deadline=None, derandomize=True)
@given(
    p_e=st.tuples(extreme, extreme, extreme),
    mu=st.tuples(st.floats(-100, 100), st.floats(-100, 100), st.floats(-100, 100)),
    euler=st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1)),
)
def test_outputs_stay_in_their_limits(p_e, mu, euler):
    st_ = baseline_start()
    for k in range(3):
        st_, cmd = baseline_step(CFG, AIR, st_, k * 0.01, 0.01, _ref(p_e, p_e, p_e), _veh(mu, euler))
        assert CFG.thrust_min_g * MG - 1e-9 <= cmd.thrust_n <= CFG.thrust_max_g * MG + 1e-9
        assert all(abs(r) <= CFG.rate_max_rad_s + 1e-9 for r in cmd.rate_frd_rad_s)
        assert all(math.isfinite(x) for x in st_.integ)


def test_integrator_waits_until_the_vehicle_is_near_the_target():
    """As the paper controller's adaptation: no integration while far (no wind-up while searching)."""
    st_ = baseline_start()
    far = _ref(p_e=(-1.5, 0.0, 0.0))
    for k in range(50):
        st_, cmd = baseline_step(CFG, AIR, st_, k * 0.01, 0.01, far, _veh(mu=(1.0, 0.0, 0.0)))
        assert not cmd.saturated
    assert st_.integ == (0.0, 0.0, 0.0)
