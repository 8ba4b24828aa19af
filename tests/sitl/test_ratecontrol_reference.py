"""sitl.ratecontrol: the PID law, unrolled over three axes, against a readable numpy version.

The reference writes the documented law once on 3-vectors: reference model (exact first-order
filter of the setpoint), error against it, derivative of the measurement low-passed at the
cut-off, conditional integration with the clamp expressed as torque, feed-forward of the
reference's derivative and the gyroscopic term omega x J omega (numpy's cross). The unrolled
``RateController.update`` must agree to 1e-12 over random states.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.ratecontrol import PidRateConfig, RateControlState, RateLaw, make_rate_controller

pytestmark = pytest.mark.timeout(120)

TOL = 1e-12


def reference_pid(cfg: PidRateConfig, inertia, st_: RateControlState, sp, meas, dt, deficit):
    j, sp, meas, deficit = (np.asarray(x, float) for x in (inertia, sp, meas, deficit))
    prev = meas if st_.prev_meas_rad_s is None else np.asarray(st_.prev_meas_rad_s)
    if st_.sp_filt_rad_s is None:
        ref = sp
    else:
        ref = np.asarray(st_.sp_filt_rad_s) + (1.0 - math.exp(-dt / cfg.ff_tau_s)) * (
            sp - np.asarray(st_.sp_filt_rad_s)
        )
    err = ref - meas
    alpha = 1.0 - math.exp(-2.0 * math.pi * cfg.d_cutoff_hz * dt)
    deriv = np.asarray(st_.d_filt_rad_s2) + alpha * ((meas - prev) / dt - np.asarray(st_.d_filt_rad_s2))
    ki = np.asarray(cfg.ki_s2)
    integ = np.asarray(st_.integral_rad, float).copy()
    for ax in range(3):
        if ki[ax] > 0.0:
            if not deficit[ax] * err[ax] > 0.0:  # the mixer is not short in the direction of the error
                integ[ax] += err[ax] * dt
            lim = cfg.integrator_limit_n_m[ax] / (j[ax] * ki[ax])  # the clamp is a torque
            integ[ax] = np.clip(integ[ax], -lim, lim)
    gyro = np.cross(meas, j * meas) if cfg.gyroscopic else np.zeros(3)
    torque = (
        j
        * (
            np.asarray(cfg.kp_s) * err
            + ki * integ
            - np.asarray(cfg.kd_s) * deriv
            + np.asarray(cfg.kff) * (sp - ref) / cfg.ff_tau_s
        )
        + gyro
    )
    return integ, deriv, ref, torque


def _f(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _vec3(lo: float, hi: float):
    return st.tuples(_f(lo, hi), _f(lo, hi), _f(lo, hi))


@st.composite
def cases(draw):
    cfg = PidRateConfig(
        kp_s=draw(_vec3(1.0, 60.0)),
        ki_s2=draw(st.tuples(*[st.one_of(st.just(0.0), _f(1.0, 300.0))] * 3)),
        kd_s=draw(_vec3(0.0, 0.01)),
        kff=draw(_vec3(0.0, 1.0)),
        d_cutoff_hz=draw(_f(5.0, 100.0)),
        ff_tau_s=draw(_f(0.005, 0.1)),
        integrator_limit_n_m=draw(_vec3(0.0, 1.0)),
        gyroscopic=draw(st.booleans()),
    )
    inertia = draw(_vec3(0.005, 0.05))
    state = RateControlState(
        integral_rad=draw(_vec3(-0.05, 0.05)),
        d_filt_rad_s2=draw(_vec3(-50.0, 50.0)),
        prev_meas_rad_s=draw(st.one_of(st.none(), _vec3(-5.0, 5.0))),
        sp_filt_rad_s=draw(st.one_of(st.none(), _vec3(-4.0, 4.0))),
    )
    sp, meas = draw(_vec3(-4.0, 4.0)), draw(_vec3(-5.0, 5.0))
    deficit = draw(_vec3(-0.5, 0.5))
    dt = draw(st.sampled_from([0.001, 0.002, 0.004]))
    return cfg, inertia, state, sp, meas, dt, deficit


@settings(max_examples=300, deadline=None, derandomize=True)
@given(cases())
def test_unrolled_pid_matches_the_vector_reference(case):
    cfg, inertia, state, sp, meas, dt, deficit = case
    ctl = make_rate_controller(RateLaw.PID, inertia, pid=cfg)
    new, torque = ctl.update(state, sp, meas, dt, deficit)
    integ, deriv, ref, ref_torque = reference_pid(cfg, inertia, state, sp, meas, dt, deficit)
    assert np.allclose(torque, ref_torque, rtol=TOL, atol=TOL)
    assert np.allclose(new.integral_rad, integ, rtol=TOL, atol=TOL)
    assert np.allclose(new.d_filt_rad_s2, deriv, rtol=TOL, atol=TOL)
    assert np.allclose(new.sp_filt_rad_s, ref, rtol=TOL, atol=TOL)
    assert new.prev_meas_rad_s == meas
