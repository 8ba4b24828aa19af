"""sitl.dynamics: the rigid-body plant (11)-(12) against analytic results and scipy's rotations."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sitl.config import VehicleConfig, WorldConfig
from sitl.dynamics import (
    ZERO_WRENCH,
    VehicleState,
    Wrench,
    acceleration_ned,
    body_z_ned,
    dynamics_params,
    euler_from_quat,
    initial_state,
    quat_from_euler,
    rotation_ned_from_frd,
    rotor_wrench,
    step,
    step_n,
    tilt_rad,
)

pytestmark = pytest.mark.timeout(60)

G = 9.8
DT = 0.001
PARAMS = dynamics_params(VehicleConfig(), WorldConfig())
NO_DRAG = dataclasses.replace(PARAMS, drag_linear_n_per_m_s=0.0, drag_quadratic_n_per_m2_s2=0.0)
LEVEL = (1.0, 0.0, 0.0, 0.0)
ZERO3 = (0.0, 0.0, 0.0)
OFF4 = (0.0, 0.0, 0.0, 0.0)


def at_rest(q=LEVEL, rotors=OFF4, v=ZERO3, w=ZERO3):
    return VehicleState(p_ned_m=ZERO3, v_ned_m_s=v, q=q, rate_frd_rad_s=w, rotor_thrust_n=rotors)


def run(state, cmd, seconds, params=PARAMS, wrench=ZERO_WRENCH):
    return step_n(state, cmd, wrench, params, DT, round(seconds / DT))


def test_hover_thrust_per_rotor_is_mg_over_4_and_holds_still():
    hover = PARAMS.mass_kg * G / 4.0
    s = run(at_rest(rotors=(hover,) * 4), (hover,) * 4, 2.0)
    assert s.p_ned_m == pytest.approx(ZERO3, abs=1e-12)
    assert s.v_ned_m_s == pytest.approx(ZERO3, abs=1e-12)
    assert acceleration_ned(s, ZERO_WRENCH, PARAMS) == pytest.approx(ZERO3, abs=1e-12)


def test_free_fall_is_g_t2_over_2_after_one_second():
    s = run(at_rest(), OFF4, 1.0, params=NO_DRAG)
    assert s.p_ned_m[2] == pytest.approx(0.5 * G, abs=1e-6)
    assert s.v_ned_m_s[2] == pytest.approx(G, abs=1e-9)
    assert s.p_ned_m[0] == 0.0 and s.p_ned_m[1] == 0.0


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_torque_impulse_gives_body_rate_impulse_over_j(axis):
    torque = [0.0, 0.0, 0.0]
    torque[axis] = 0.05
    s = run(at_rest(), OFF4, 0.2, params=NO_DRAG, wrench=Wrench(torque_frd_n_m=tuple(torque)))
    expected = 0.05 * 0.2 / PARAMS.inertia_kg_m2[axis]
    assert s.rate_frd_rad_s[axis] == pytest.approx(expected, rel=1e-9)
    assert sum(abs(r) for i, r in enumerate(s.rate_frd_rad_s) if i != axis) < 1e-12


def test_rotor_torque_through_the_motor_lag_matches_the_closed_form():
    """Rotors 2 and 3 (PX4: rear left, front left) raised: a pure +roll torque with first-order rise."""
    t_c = 0.5
    tau = PARAMS.motor_time_constant_s
    a = PARAMS.arm_length_m / math.sqrt(2.0)
    total = 0.1
    s = run(at_rest(), (0.0, t_c, t_c, 0.0), total, params=NO_DRAG)
    impulse = 2.0 * a * t_c * (total - tau * (1.0 - math.exp(-total / tau)))
    assert s.rate_frd_rad_s[0] == pytest.approx(impulse / PARAMS.inertia_kg_m2[0], rel=1e-8)
    assert abs(s.rate_frd_rad_s[1]) < 1e-12 and abs(s.rate_frd_rad_s[2]) < 1e-12


def test_px4_geometry_signs():
    thrust, (roll, pitch, yaw) = rotor_wrench((1.0, 0.0, 0.0, 0.0), PARAMS)
    assert thrust == 1.0
    assert roll < 0.0 and pitch > 0.0 and yaw > 0.0  # front right, CCW
    _, (roll, pitch, yaw) = rotor_wrench((0.0, 0.0, 1.0, 0.0), PARAMS)
    assert roll > 0.0 and pitch > 0.0 and yaw < 0.0  # front left, CW


def test_drag_limited_terminal_speed_matches_the_drag_balance():
    c1, c2, m = PARAMS.drag_linear_n_per_m_s, PARAMS.drag_quadratic_n_per_m2_s2, PARAMS.mass_kg
    v_terminal = (-c1 + math.sqrt(c1 * c1 + 4.0 * c2 * m * G)) / (2.0 * c2)
    s = run(at_rest(), OFF4, 30.0)
    assert s.v_ned_m_s[2] == pytest.approx(v_terminal, rel=1e-6)


def test_drag_acts_on_the_air_relative_velocity():
    windy = dataclasses.replace(PARAMS, wind_ned_m_s=(3.0, 0.0, 0.0))
    hover = PARAMS.mass_kg * G / 4.0
    a = acceleration_ned(at_rest(rotors=(hover,) * 4), ZERO_WRENCH, windy)
    expected = (PARAMS.drag_linear_n_per_m_s * 3.0 + PARAMS.drag_quadratic_n_per_m2_s2 * 9.0) / PARAMS.mass_kg
    assert a == pytest.approx((expected, 0.0, 0.0), abs=1e-12)


def test_motor_command_beyond_limit_gives_exactly_t_max():
    s = run(at_rest(), (1e3, 1e3, 1e3, 1e3), 1.0)
    assert sum(s.rotor_thrust_n) == pytest.approx(PARAMS.thrust_max_n, rel=1e-12)
    assert PARAMS.thrust_max_n == pytest.approx(2.0 * 1.1 * G)
    s = run(at_rest(rotors=(1.0,) * 4), (-5.0, -5.0, -5.0, -5.0), 1.0)
    assert max(s.rotor_thrust_n) < 1e-20 and min(s.rotor_thrust_n) >= 0.0


def test_motor_lag_reaches_63_percent_after_one_time_constant():
    tau = PARAMS.motor_time_constant_s
    s = run(at_rest(), (2.0, 2.0, 2.0, 2.0), tau)
    assert s.rotor_thrust_n[0] == pytest.approx(2.0 * (1.0 - math.exp(-1.0)), rel=1e-12)


def test_quaternion_stays_unit_and_free_tumbling_conserves_energy_and_momentum():
    j = np.array(PARAMS.inertia_kg_m2)
    s = at_rest(w=(3.0, -2.0, 5.0))

    def invariants(state):
        w = np.array(state.rate_frd_rad_s)
        r = np.array(rotation_ned_from_frd(state.q))
        return 0.5 * w @ (j * w), r @ (j * w)

    e0, h0 = invariants(s)
    s = run(s, OFF4, 60.0, params=NO_DRAG)
    e1, h1 = invariants(s)
    assert math.fsum(c * c for c in s.q) == pytest.approx(1.0, abs=1e-12)
    assert e1 == pytest.approx(e0, rel=1e-6)
    assert h1 == pytest.approx(h0, rel=1e-6, abs=1e-9)


def test_thrust_acts_up_along_body_z_and_tilt_accelerates_forward():
    hover = PARAMS.mass_kg * G / 4.0
    climb = at_rest(rotors=(2.0 * hover,) * 4)
    assert acceleration_ned(climb, ZERO_WRENCH, NO_DRAG)[2] == pytest.approx(-G)
    nose_down = at_rest(q=quat_from_euler(0.0, -0.2, 0.0), rotors=(hover,) * 4)
    a = acceleration_ned(nose_down, ZERO_WRENCH, NO_DRAG)
    assert a[0] == pytest.approx(G * math.sin(0.2))
    assert a[2] == pytest.approx(G * (1.0 - math.cos(0.2)))


def test_body_force_disturbance_is_rotated_and_inertial_one_is_not():
    q = quat_from_euler(0.0, 0.0, math.pi / 2.0)  # heading east: body x = NED y
    frd = acceleration_ned(at_rest(q=q), Wrench(force_frd_n=(1.1, 0.0, 0.0)), NO_DRAG)
    ned = acceleration_ned(at_rest(q=q), Wrench(force_ned_n=(1.1, 0.0, 0.0)), NO_DRAG)
    assert frd == pytest.approx((0.0, 1.0, G), abs=1e-12)
    assert ned == pytest.approx((1.0, 0.0, G), abs=1e-12)


@pytest.mark.parametrize("euler", [(0.3, -0.2, 1.0), (-1.0, 0.5, -2.5), (0.0, 0.0, 3.0)])
def test_attitude_helpers_agree_with_scipy(euler):
    q = quat_from_euler(*euler)
    ref = Rotation.from_euler("ZYX", [euler[2], euler[1], euler[0]])
    np.testing.assert_allclose(np.array(rotation_ned_from_frd(q)), ref.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(body_z_ned(q), ref.as_matrix()[:, 2], atol=1e-12)
    np.testing.assert_allclose(euler_from_quat(q), euler, atol=1e-12)
    assert tilt_rad(q) == pytest.approx(math.acos(math.cos(euler[0]) * math.cos(euler[1])), abs=1e-9)


def test_body_rate_integrates_the_attitude_in_frd():
    s = run(at_rest(w=(0.0, 0.0, 0.5)), OFF4, 1.0, params=NO_DRAG)
    assert euler_from_quat(s.q)[2] == pytest.approx(0.5, abs=1e-9)  # +r = clockwise from above


def test_initial_state_rests_at_the_configured_pose():
    s = initial_state(VehicleConfig(initial_yaw_deg=90.0))
    assert s.p_ned_m == (-4.0, -2.0, 1.35)
    assert euler_from_quat(s.q)[2] == pytest.approx(math.pi / 2.0)
    assert s.rotor_thrust_n == OFF4


def test_non_finite_commands_are_refused():
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="rotor command 3 is not finite"):
            step(at_rest(), (1.0, 1.0, bad, 1.0), ZERO_WRENCH, PARAMS, DT)


def _angular_momentum_ned(s):
    r = np.asarray(rotation_ned_from_frd(s.q))
    return r @ (np.asarray(PARAMS.inertia_kg_m2) * np.asarray(s.rate_frd_rad_s))


def test_torque_free_tumbling_conserves_angular_momentum_and_energy():
    """Equal rotor thrusts give no torque: R J omega (in NED) and omega^T J omega / 2 are invariants
    of (11), whatever the tumbling (unequal principal inertias, so omega itself moves)."""
    hover = PARAMS.mass_kg * G / 4.0
    s0 = at_rest(w=(2.0, -1.0, 3.0), rotors=(hover,) * 4)
    s1 = run(s0, (hover,) * 4, 1.0)
    j = np.asarray(PARAMS.inertia_kg_m2)
    assert np.linalg.norm(np.asarray(s1.rate_frd_rad_s) - s0.rate_frd_rad_s) > 0.5  # it does tumble
    assert np.allclose(_angular_momentum_ned(s1), _angular_momentum_ned(s0), atol=1e-9)
    e0 = 0.5 * np.sum(j * np.square(s0.rate_frd_rad_s))
    assert 0.5 * np.sum(j * np.square(s1.rate_frd_rad_s)) == pytest.approx(e0, rel=1e-9)


def test_step_n_converges_at_fourth_order():
    """RK4: halving dt divides the error after a fixed time by about 2^4 = 16."""
    s0 = at_rest(v=(3.0, -2.0, 1.0), w=(2.0, -1.0, 3.0), rotors=(2.0, 3.0, 2.5, 2.8))
    cmd = (2.6, 2.9, 2.4, 3.0)

    def flown(dt):
        return step_n(s0, cmd, ZERO_WRENCH, PARAMS, dt, round(0.2 / dt))

    fine = flown(1e-5)

    def error(dt):
        s = flown(dt)
        return max(
            np.max(np.abs(np.subtract(getattr(s, n), getattr(fine, n))))
            for n in ("p_ned_m", "v_ned_m_s", "q", "rate_frd_rad_s")
        )

    ratio = error(0.004) / error(0.002)
    assert 12.0 < ratio < 20.0, ratio


# ------------------------------------------------------------------ sitl.disturbances
def test_disturbances_follow_the_paper_section_iv():
    from sitl.config import DisturbanceConfig, DisturbanceKind, ForceFrame
    from sitl.disturbances import disturbance_at

    assert disturbance_at(DisturbanceConfig(kind=DisturbanceKind.OFF), 3.0) == ZERO_WRENCH
    const = disturbance_at(DisturbanceConfig(), 7.3)
    assert const.force_frd_n == (0.1, 0.1, 0.1) and const.torque_frd_n_m == (0.2, 0.2, 0.2)
    t = 0.37
    sin = disturbance_at(DisturbanceConfig(kind=DisturbanceKind.SINUSOIDAL), t)
    fast = 0.1 * math.sin(math.pi * t)
    assert sin.force_frd_n == pytest.approx((fast, fast, fast), abs=1e-15)
    slow = 0.1 * math.sin(math.pi * t / 15.0)
    assert sin.torque_frd_n_m == pytest.approx((fast, fast + slow, fast), abs=1e-15)
    ned = disturbance_at(DisturbanceConfig(force_frame=ForceFrame.NED), 1.0)
    assert ned.force_ned_n == (0.1, 0.1, 0.1) and ned.force_frd_n == ZERO3


def test_the_fast_path_builds_ordinary_frozen_states():
    s = step(at_rest(v=(1.0, 0.0, 0.0)), (1.0, 2.0, 3.0, 4.0), ZERO_WRENCH, PARAMS, DT)
    same = VehicleState(s.p_ned_m, s.v_ned_m_s, s.q, s.rate_frd_rad_s, s.rotor_thrust_n)
    assert s == same and hash(s) == hash(same) and type(s) is VehicleState
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.p_ned_m = ZERO3  # type: ignore[misc]


def test_derived_constants_follow_a_replaced_parameter():
    heavy = dataclasses.replace(NO_DRAG, mass_kg=2.2)
    thrust = PARAMS.mass_kg * G / 4.0  # hover thrust of the 1.1 kg vehicle: half of 2.2 kg's weight
    s = run(at_rest(rotors=(thrust,) * 4), (thrust,) * 4, 1.0, params=heavy)
    assert s.p_ned_m[2] == pytest.approx(0.5 * (G / 2.0), abs=1e-9)
