"""sitl.dynamics: the hand-unrolled hot paths against readable references.

``step`` inlines four RK4 stages of (11)-(12) in plain floats. The reference here is the textbook
RK4 written once, generically, over the module's own ``_derivative`` (the equations in readable
form), with the rotor thrusts taken from the exact solution of the motor-lag ODE at each stage
time. The rotor geometry is checked against r_i x F_i summed with numpy, and the attitude helpers
against scipy's Rotation. Everything to 1e-12 (relative to the magnitude) over random states.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from sitl.dynamics import (
    ROTOR_POSITION_FRD_UNIT,
    ROTOR_SPIN,
    DynamicsParams,
    VehicleState,
    Wrench,
    _derivative,
    body_z_ned,
    euler_from_quat,
    quat_from_euler,
    rotation_ned_from_frd,
    rotor_wrench,
    step,
    tilt_rad,
)

pytestmark = pytest.mark.timeout(120)

TOL = 1e-12
PROPERTY = settings(max_examples=150, deadline=None, derandomize=True)


# ------------------------------------------------------------------ the references
def reference_rotor_wrench(rotor_thrust_n, params: DynamicsParams) -> tuple[float, np.ndarray]:
    """T and m_ext from the geometry: sum of r_i x (0, 0, -T_i) plus each rotor's drag torque."""
    torque = np.zeros(3)
    for (x, y), spin, t in zip(ROTOR_POSITION_FRD_UNIT, ROTOR_SPIN, rotor_thrust_n, strict=True):
        r = params.arm_length_m * np.array([x, y, 0.0])
        torque += np.cross(r, [0.0, 0.0, -t]) + np.array(
            [0.0, 0.0, spin * params.yaw_moment_per_thrust_m * t]
        )
    return float(sum(rotor_thrust_n)), torque


def reference_step(
    state: VehicleState, cmd, wrench: Wrench, params: DynamicsParams, dt: float
) -> VehicleState:
    """Classic RK4 on y = (p, v, q, omega) over ``_derivative``; rotor lag solved exactly."""
    hi = params.rotor_max_n
    c = np.clip(np.asarray(cmd, float), 0.0, hi)
    t0 = np.asarray(state.rotor_thrust_n, float)

    def rotors_at(tau: float) -> np.ndarray:  # tau_m dT/dt = c - T, exactly
        return c + (t0 - c) * math.exp(-tau / params.motor_time_constant_s)

    def f(tau: float, y: np.ndarray) -> np.ndarray:
        v, q, w = tuple(y[3:6]), tuple(y[6:10]), tuple(y[10:13])
        thrust, torque = reference_rotor_wrench(rotors_at(tau), params)
        d = _derivative(v, q, w, thrust, *torque, wrench, params)  # type: ignore[arg-type]
        return np.concatenate([y[3:6], d])

    y = np.concatenate([state.p_ned_m, state.v_ned_m_s, state.q, state.rate_frd_rad_s]).astype(float)
    k1 = f(0.0, y)
    k2 = f(dt / 2, y + dt / 2 * k1)
    k3 = f(dt / 2, y + dt / 2 * k2)
    k4 = f(dt, y + dt * k3)
    y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    q = y[6:10] / np.linalg.norm(y[6:10])
    return VehicleState(
        p_ned_m=tuple(y[0:3]),
        v_ned_m_s=tuple(y[3:6]),
        q=tuple(q),
        rate_frd_rad_s=tuple(y[10:13]),
        rotor_thrust_n=tuple(rotors_at(dt)),
    )


def scipy_rotation(q) -> Rotation:
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w])  # scipy is scalar-last


# ------------------------------------------------------------------ random states
def _f(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _vec3(lo: float, hi: float):
    return st.tuples(_f(lo, hi), _f(lo, hi), _f(lo, hi))


@st.composite
def unit_quaternions(draw):
    q = np.array(draw(st.tuples(*[_f(-1.0, 1.0)] * 4)))
    n = np.linalg.norm(q)
    if n < 0.1:
        q, n = np.array([1.0, 0.0, 0.0, 0.0]), 1.0
    return tuple(q / n)


@st.composite
def airframes(draw) -> DynamicsParams:
    jx, jy = draw(_f(0.005, 0.05)), draw(_f(0.005, 0.05))
    jz = draw(_f(abs(jx - jy) + 1e-4, jx + jy))
    return DynamicsParams(
        mass_kg=draw(_f(0.5, 3.0)),
        inertia_kg_m2=(jx, jy, jz),
        gravity_m_s2=draw(st.sampled_from([9.8, 9.80665])),
        arm_length_m=draw(_f(0.1, 0.3)),
        yaw_moment_per_thrust_m=draw(_f(0.01, 0.06)),
        drag_linear_n_per_m_s=draw(_f(0.0, 1.0)),
        drag_quadratic_n_per_m2_s2=draw(_f(0.0, 0.1)),
        wind_ned_m_s=draw(_vec3(-5.0, 5.0)),
        motor_time_constant_s=draw(_f(0.01, 0.1)),
        rotor_max_n=draw(_f(2.0, 10.0)),
    )


@st.composite
def cases(draw):
    prm = draw(airframes())
    hi = prm.rotor_max_n
    state = VehicleState(
        p_ned_m=draw(_vec3(-50.0, 50.0)),
        v_ned_m_s=draw(_vec3(-20.0, 20.0)),
        q=draw(unit_quaternions()),
        rate_frd_rad_s=draw(_vec3(-8.0, 8.0)),
        rotor_thrust_n=draw(st.tuples(*[_f(0.0, hi)] * 4)),
    )
    cmd = draw(st.tuples(*[_f(-1.0, hi + 1.0)] * 4))  # outside [0, hi] too: clamped
    wrench = Wrench(draw(_vec3(-1.0, 1.0)), draw(_vec3(-0.3, 0.3)), draw(_vec3(-1.0, 1.0)))
    dt = draw(st.sampled_from([0.001, 0.002, 0.004]))
    return state, cmd, wrench, prm, dt


def assert_states_close(fast: VehicleState, ref: VehicleState) -> None:
    for name in ("p_ned_m", "v_ned_m_s", "q", "rate_frd_rad_s", "rotor_thrust_n"):
        a, b = np.asarray(getattr(fast, name)), np.asarray(getattr(ref, name))
        err = np.abs(a - b) / np.maximum(1.0, np.abs(b))
        assert err.max() <= TOL, f"{name}: unrolled {a} vs reference {b} (max rel. error {err.max():.2e})"


# ------------------------------------------------------------------ the properties
@PROPERTY
@given(cases())
def test_unrolled_rk4_step_matches_the_generic_rk4_over_derivative(case):
    state, cmd, wrench, prm, dt = case
    assert_states_close(step(state, cmd, wrench, prm, dt), reference_step(state, cmd, wrench, prm, dt))


def test_unrolled_rk4_step_matches_on_seeded_flight_states():
    """The same check on fixed states of a typical flight (drag on, motors off their command)."""
    rng = np.random.default_rng(7)
    prm = DynamicsParams(
        1.1, (0.013, 0.024, 0.037), 9.8, 0.17, 0.05, 0.05, 0.03, (1.0, -2.0, 0.0), 0.015, 5.39
    )
    for _ in range(200):
        q = rng.normal(size=4)
        state = VehicleState(
            tuple(rng.uniform(-20, 20, 3)),
            tuple(rng.uniform(-10, 10, 3)),
            tuple(q / np.linalg.norm(q)),
            tuple(rng.uniform(-4, 4, 3)),
            tuple(rng.uniform(0, prm.rotor_max_n, 4)),
        )
        cmd = tuple(rng.uniform(0, prm.rotor_max_n, 4))
        wrench = Wrench((0.1, 0.1, 0.1), (0.2, 0.2, 0.2))
        assert_states_close(
            step(state, cmd, wrench, prm, 0.001), reference_step(state, cmd, wrench, prm, 0.001)
        )


@PROPERTY
@given(airframes(), st.tuples(*[_f(0.0, 10.0)] * 4))
def test_rotor_wrench_is_the_sum_of_the_rotor_forces_and_drag_torques(prm, rotors):
    thrust, torque = rotor_wrench(rotors, prm)
    ref_thrust, ref_torque = reference_rotor_wrench(rotors, prm)
    assert thrust == pytest.approx(ref_thrust, rel=TOL, abs=TOL)
    assert np.allclose(torque, ref_torque, rtol=TOL, atol=TOL)


@PROPERTY
@given(_f(-math.pi, math.pi), _f(-1.5, 1.5), _f(-math.pi, math.pi))
def test_quat_from_euler_is_scipys_intrinsic_zyx(roll, pitch, yaw):
    q = quat_from_euler(roll, pitch, yaw)
    ref = Rotation.from_euler("ZYX", [yaw, pitch, roll])
    assert np.allclose(scipy_rotation(q).as_matrix(), ref.as_matrix(), atol=TOL)
    r, p, y = euler_from_quat(q)  # and back (pitch within +-1.5 rad: away from gimbal lock)
    assert p == pytest.approx(pitch, abs=1e-9)
    assert math.remainder(r - roll, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert math.remainder(y - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


@PROPERTY
@given(unit_quaternions())
def test_rotation_helpers_match_scipy(q):
    m = scipy_rotation(q).as_matrix()
    assert np.allclose(np.asarray(rotation_ned_from_frd(q)), m, atol=TOL)
    assert np.allclose(np.asarray(body_z_ned(q)), m[:, 2], atol=TOL)
    # acos / asin are ill-conditioned at +-1: compare their cosines / sines (well conditioned)
    assert math.cos(tilt_rad(q)) == pytest.approx(m[2, 2], abs=1e-12)
    r, p, y = euler_from_quat(q)
    assert math.sin(p) == pytest.approx(-m[2, 0], abs=1e-12)
    if abs(m[2, 0]) < 0.999:  # away from gimbal lock roll and yaw are defined
        yaw, pitch, roll = scipy_rotation(q).as_euler("ZYX")
        assert p == pytest.approx(pitch, abs=1e-9)
        assert math.remainder(r - roll, 2 * math.pi) == pytest.approx(0.0, abs=1e-8)
        assert math.remainder(y - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-8)
