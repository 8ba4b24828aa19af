"""sitl.mixer: X-quad allocation with real rotor limits and roll/pitch-first desaturation."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.config import VehicleConfig, WorldConfig
from sitl.dynamics import dynamics_params, rotor_wrench
from sitl.mixer import mix

pytestmark = pytest.mark.timeout(60)

PARAMS = dynamics_params(VehicleConfig(), WorldConfig())
HI = PARAMS.rotor_max_n
WEIGHT = PARAMS.weight_n


def test_hover_gives_mg_over_4_per_rotor():
    r = mix(WEIGHT, (0.0, 0.0, 0.0), PARAMS)
    assert r.rotor_thrust_n == pytest.approx((1.1 * 9.8 / 4.0,) * 4, rel=1e-15)
    assert not r.saturated


def test_positive_roll_raises_the_left_rotors():
    r = mix(WEIGHT, (0.1, 0.0, 0.0), PARAMS)
    t1, t2, t3, t4 = r.rotor_thrust_n
    assert t2 == t3 > t1 == t4


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    st.floats(0.6, 1.4).map(lambda k: k * WEIGHT),
    st.floats(-0.1, 0.1),
    st.floats(-0.1, 0.1),
    st.floats(-0.01, 0.01),
)
def test_feasible_demands_are_met_exactly(thrust, roll, pitch, yaw):
    """Inside the envelope (every rotor within [0.6, 4.4] N of its [0, 5.39] N range)."""
    r = mix(thrust, (roll, pitch, yaw), PARAMS)
    assert not r.saturated
    achieved_t, achieved_tau = rotor_wrench(r.rotor_thrust_n, PARAMS)
    assert achieved_t == pytest.approx(thrust, rel=1e-12)
    assert achieved_tau == pytest.approx((roll, pitch, yaw), abs=1e-12)
    assert r.torque_deficit_frd_n_m == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.floats(-50.0, 50.0), st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), st.floats(-2.0, 2.0))
def test_every_rotor_stays_within_its_limits(thrust, roll, pitch, yaw):
    r = mix(thrust, (roll, pitch, yaw), PARAMS)
    assert all(0.0 <= t <= HI for t in r.rotor_thrust_n)
    achieved_t, achieved_tau = rotor_wrench(r.rotor_thrust_n, PARAMS)
    assert achieved_t == pytest.approx(r.thrust_n, abs=1e-12)
    assert achieved_tau == pytest.approx(r.torque_frd_n_m, abs=1e-12)


def test_thrust_beyond_t_max_gives_exactly_t_max():
    r = mix(10.0 * WEIGHT, (0.0, 0.0, 0.0), PARAMS)
    assert r.rotor_thrust_n == (HI, HI, HI, HI)
    assert r.thrust_n == pytest.approx(PARAMS.thrust_max_n, rel=1e-15)
    assert r.saturated


def test_negative_thrust_gives_motors_off():
    r = mix(-3.0, (0.0, 0.0, 0.0), PARAMS)
    assert r.rotor_thrust_n == (0.0, 0.0, 0.0, 0.0)


def test_roll_pitch_keep_priority_over_yaw():
    r = mix(WEIGHT, (0.3, -0.2, 1.0), PARAMS)
    assert r.torque_frd_n_m[0] == pytest.approx(0.3, abs=1e-12)
    assert r.torque_frd_n_m[1] == pytest.approx(-0.2, abs=1e-12)
    assert 0.0 < r.torque_frd_n_m[2] < 1.0
    assert r.thrust_n == pytest.approx(WEIGHT, rel=1e-12)
    assert r.torque_deficit_frd_n_m[2] == pytest.approx(1.0 - r.torque_frd_n_m[2])


def test_near_full_thrust_the_thrust_gives_way_to_roll():
    r = mix(PARAMS.thrust_max_n, (0.4, 0.0, 0.0), PARAMS)
    assert r.torque_frd_n_m[0] == pytest.approx(0.4, abs=1e-12)
    a = PARAMS.arm_length_m / math.sqrt(2.0)
    assert r.thrust_n == pytest.approx(PARAMS.thrust_max_n - 0.4 / a, rel=1e-12)
    assert max(r.rotor_thrust_n) == pytest.approx(HI)


def test_roll_beyond_the_rotor_range_is_scaled_to_the_envelope():
    a = PARAMS.arm_length_m / math.sqrt(2.0)
    max_roll = 2.0 * a * HI  # two rotors full, two off
    r = mix(WEIGHT, (10.0, 0.0, 0.0), PARAMS)
    assert r.torque_frd_n_m[0] == pytest.approx(max_roll, rel=1e-12)
    assert r.rotor_thrust_n == pytest.approx((0.0, HI, HI, 0.0), abs=1e-12)


def test_low_thrust_scales_roll_pitch_down_instead_of_adding_thrust():
    r = mix(0.4, (0.2, 0.0, 0.0), PARAMS)  # airmode off: no thrust increase
    assert r.thrust_n == pytest.approx(0.4, abs=1e-12)
    assert 0.0 < r.torque_frd_n_m[0] < 0.2
    assert min(r.rotor_thrust_n) == pytest.approx(0.0, abs=1e-15)
    assert r.saturated


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_input_is_refused(bad):
    with pytest.raises(ValueError, match="not finite"):
        mix(bad, (0.0, 0.0, 0.0), PARAMS)
    with pytest.raises(ValueError, match="not finite"):
        mix(WEIGHT, (0.0, bad, 0.0), PARAMS)
