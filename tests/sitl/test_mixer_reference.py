"""sitl.mixer: the unrolled allocation and desaturation against a readable numpy reference.

The reference builds the allocation matrix from the rotor geometry (``ROTOR_POSITION_FRD_UNIT``,
``ROTOR_SPIN``), inverts it with numpy, and applies the documented priorities (roll/pitch >
thrust > yaw, airmode off) on whole vectors. The fast ``mix`` must agree to 1e-12 over random
demands, saturated or not.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.dynamics import ROTOR_POSITION_FRD_UNIT, ROTOR_SPIN, DynamicsParams
from sitl.mixer import mix

pytestmark = pytest.mark.timeout(120)

TOL = 1e-12


def allocation_matrix(prm: DynamicsParams) -> np.ndarray:
    """Rows T, L, M, N; column i is what one newton of rotor i's thrust produces."""
    cols = []
    for (x, y), spin in zip(ROTOR_POSITION_FRD_UNIT, ROTOR_SPIN, strict=True):
        r = prm.arm_length_m * np.array([x, y, 0.0])
        torque = np.cross(r, [0.0, 0.0, -1.0]) + np.array([0.0, 0.0, spin * prm.yaw_moment_per_thrust_m])
        cols.append(np.concatenate([[1.0], torque]))
    return np.array(cols).T


def reference_mix(thrust_n: float, torque_frd_n_m, prm: DynamicsParams):
    hi = prm.rotor_max_n
    b = allocation_matrix(prm)
    b_inv = np.linalg.inv(b)
    roll_pitch = b_inv @ np.array([0.0, torque_frd_n_m[0], torque_frd_n_m[1], 0.0])
    yaw = b_inv @ np.array([0.0, 0.0, 0.0, torque_frd_n_m[2]])
    c = float(np.clip(thrust_n / 4.0, 0.0, hi))
    scale = 1.0
    if np.ptp(roll_pitch) > hi:  # roll/pitch alone do not fit: scale them to the range exactly
        scale = hi / np.ptp(roll_pitch)
        c = -scale * roll_pitch.min()
    elif c + roll_pitch.max() > hi:  # lower the thrust (never raise it: airmode off)
        c = hi - roll_pitch.max()
    elif c + roll_pitch.min() < 0.0:  # low thrust: scale roll/pitch down to reach 0
        scale = c / -roll_pitch.min()
    u = c + scale * roll_pitch
    # yaw: the largest fraction in [0, 1] that keeps every rotor within [0, hi]
    k = 1.0
    with np.errstate(over="ignore"):  # a subnormal yaw share gives inf: no limit, as intended
        for ui, yi in zip(u, yaw, strict=True):
            if yi > 0.0:
                k = min(k, (hi - ui) / yi)
            elif yi < 0.0:
                k = min(k, ui / -yi)
    u = np.clip(u + max(k, 0.0) * yaw, 0.0, hi)
    achieved = b @ u
    demanded = np.array([thrust_n, *torque_frd_n_m])
    return u, achieved, demanded - achieved


def _f(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def airframes(draw) -> DynamicsParams:
    return DynamicsParams(
        mass_kg=1.0,
        inertia_kg_m2=(0.02, 0.02, 0.03),
        gravity_m_s2=9.8,
        arm_length_m=draw(_f(0.1, 0.3)),
        yaw_moment_per_thrust_m=draw(_f(0.01, 0.06)),
        drag_linear_n_per_m_s=0.0,
        drag_quadratic_n_per_m2_s2=0.0,
        wind_ned_m_s=(0.0, 0.0, 0.0),
        motor_time_constant_s=0.02,
        rotor_max_n=draw(_f(2.0, 10.0)),
    )


@settings(max_examples=300, deadline=None, derandomize=True)
@given(airframes(), _f(-5.0, 50.0), st.tuples(_f(-3.0, 3.0), _f(-3.0, 3.0), _f(-0.5, 0.5)))
def test_mix_matches_the_reference_allocation_and_priorities(prm, thrust, torque):
    res = mix(thrust, torque, prm)
    u, achieved, deficit = reference_mix(thrust, torque, prm)
    assert np.allclose(res.rotor_thrust_n, u, rtol=TOL, atol=TOL)
    assert np.allclose([res.thrust_n, *res.torque_frd_n_m], achieved, rtol=TOL, atol=TOL)
    assert np.allclose(res.torque_deficit_frd_n_m, deficit[1:], rtol=TOL, atol=TOL)
    assert all(0.0 <= x <= prm.rotor_max_n for x in res.rotor_thrust_n)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(airframes(), _f(0.3, 0.7), st.tuples(_f(-0.05, 0.05), _f(-0.05, 0.05), _f(-0.01, 0.01)))
def test_inside_the_envelope_the_demand_is_met_exactly(prm, thrust_fraction, torque_fraction):
    """Mid thrust, small torques: nothing saturates and the achieved wrench is the demanded one."""
    thrust = thrust_fraction * 4.0 * prm.rotor_max_n
    scale = prm.arm_length_m * prm.rotor_max_n
    torque = (torque_fraction[0] * scale, torque_fraction[1] * scale, torque_fraction[2] * prm.rotor_max_n)
    res = mix(thrust, torque, prm)
    assert not res.saturated
    assert np.allclose([res.thrust_n, *res.torque_frd_n_m], [thrust, *torque], rtol=1e-12, atol=1e-12)
    assert np.allclose(
        res.rotor_thrust_n, np.linalg.solve(allocation_matrix(prm), [thrust, *torque]), atol=1e-12
    )
