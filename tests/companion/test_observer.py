"""The measurement model (5)/(6) and the platform observer (9)/(10)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from companion.measurements import MeasurementError, image_from_relative, relative_from_image
from companion.observer import (
    ObserverConfig,
    ObserverModel,
    observer_correct,
    observer_correct_delayed,
    observer_fuse_platform_velocity,
    observer_predict,
    observer_start,
)

pytestmark = pytest.mark.timeout(60)

angles = st.tuples(
    st.floats(-0.7, 0.7), st.floats(-0.7, 0.7), st.floats(-math.pi, math.pi)
)  # roll, pitch, yaw
positions = st.tuples(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), st.floats(0.3, 10.0))


# ------------------------------------------------------------------ (5) and (6)
@settings(max_examples=200, deadline=None, derandomize=True)
@given(euler=angles, p=positions)
def test_eq6_inverts_eq5_for_random_attitudes_and_positions(euler, p):
    r = Rotation.from_euler("ZYX", [euler[2], euler[1], euler[0]]).as_matrix()
    p_c = r.T @ np.array(p)
    assume(p_c[2] > 0.2)  # in front of the camera
    u, v, h = image_from_relative(p, euler)
    assert h == pytest.approx(p[2], abs=1e-9)  # h_c is the vertical component of p
    back = relative_from_image(u, v, h, euler)
    assert back == pytest.approx(p, abs=1e-9 * (1 + np.linalg.norm(p)))


def test_eq5_h_c_is_the_printed_third_row():
    phi, theta, psi = 0.2, -0.3, 1.0
    p = (0.5, -0.4, 2.0)
    r = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
    xc, yc, zc = r.T @ np.array(p)
    _, _, h = image_from_relative(p, (phi, theta, psi))
    printed = (
        -xc * math.sin(theta) + yc * math.sin(phi) * math.cos(theta) + zc * math.cos(phi) * math.cos(theta)
    )
    assert h == pytest.approx(printed, abs=1e-12)


def test_measurement_model_refuses_impossible_geometry():
    with pytest.raises(MeasurementError, match="in front"):
        image_from_relative((0.0, 0.0, -1.0), (0.0, 0.0, 0.0))
    with pytest.raises(MeasurementError, match="h_uv"):
        relative_from_image(0.0, 0.0, 1.0, (math.pi, 0.0, 0.0))  # upside down: the ray points up
    with pytest.raises(MeasurementError, match="finite"):
        relative_from_image(math.nan, 0.0, 1.0, (0.0, 0.0, 0.0))
    with pytest.raises(MeasurementError, match="> 0"):
        relative_from_image(0.0, 0.0, -1.0, (0.0, 0.0, 0.0))


# ------------------------------------------------------------------ (9) and (10)
def _run_continuous(
    cfg, e_p0, e_v0, *, seconds, dt=0.001, v_r=(0.5, -0.2, 0.0), mu=(0.3, 0.1, -0.1), a_r=None
):
    """Platform and vehicle moving; the observer measures p every step (the continuous observer).

    Returns times and the errors e_p = p - p_hat, e_v = v_R - v_hat_R (x axis)."""
    p_true = np.array([1.0, -2.0, 3.0])
    v_true = np.array(v_r, float)
    a_true = np.zeros(3) if a_r is None else np.array(a_r, float)
    mu = np.array(mu)
    q = np.zeros(3)
    st_ = observer_start(0.0, tuple(p_true - e_p0), tuple(v_true - e_v0))
    ts, eps, evs = [], [], []
    t = 0.0
    for _ in range(round(seconds / dt)):
        t += dt
        p_true = p_true + (v_true - mu) * dt + 0.5 * a_true * dt * dt
        v_true = v_true + a_true * dt
        q = q + mu * dt
        st_ = observer_predict(cfg, st_, t, tuple(mu))
        st_ = observer_correct(cfg, st_, tuple(p_true), dt)
        ts.append(t)
        eps.append(p_true - np.array(st_.p_hat_ned_m))
        evs.append(v_true - np.array(st_.v_hat_r_ned_m_s))
    return np.array(ts), np.array(eps), np.array(evs)


def test_eq10_error_decays_as_its_characteristic_polynomial_gives():
    """Constant-velocity observer: [e_p, e_v]' = [[-Kp, 1], [-Kv, 0]] [e_p, e_v] (eq. 10)."""
    cfg = ObserverConfig(model=ObserverModel.CONSTANT_VELOCITY, k_p_1_s=3.6, k_v_1_s2=4.0, k_a_1_s3=0.0)
    e_p0, e_v0 = np.array([0.4, -0.2, 0.1]), np.array([-0.3, 0.2, 0.05])
    ts, eps, evs = _run_continuous(cfg, e_p0, e_v0, seconds=4.0)
    a = np.array([[-3.6, 1.0], [-4.0, 0.0]])
    for k in (100, 500, 1000, 2000, 3999):
        for axis in range(3):
            expected = expm(a * ts[k]) @ np.array([e_p0[axis], e_v0[axis]])
            assert eps[k, axis] == pytest.approx(expected[0], abs=2e-3)
            assert evs[k, axis] == pytest.approx(expected[1], abs=3e-3)
    # the decay rate is the real part of the slowest root of s^2 + Kp s + Kv (w_n = 2, zeta = 0.9)
    rate = -max(np.roots([1.0, 3.6, 4.0]).real)
    assert np.linalg.norm(eps[-1]) < np.linalg.norm(e_p0) * math.exp(-rate * 4.0) * 20


def test_constant_acceleration_observer_has_its_triple_pole_at_w0():
    cfg = ObserverConfig.from_bandwidth(2.0)
    assert (cfg.k_p_1_s, cfg.k_v_1_s2, cfg.k_a_1_s3) == (6.0, 12.0, 8.0)
    e_p0, e_v0 = np.array([0.3, 0.0, -0.2]), np.array([0.1, -0.2, 0.0])
    ts, eps, _ = _run_continuous(cfg, e_p0, e_v0, seconds=3.0)
    a = np.array([[-6.0, 1.0, 0.0], [-12.0, 0.0, 1.0], [-8.0, 0.0, 0.0]])
    for k in (200, 1000, 2999):
        for axis in range(3):
            expected = expm(a * ts[k]) @ np.array([e_p0[axis], e_v0[axis], 0.0])
            assert eps[k, axis] == pytest.approx(expected[0], abs=2e-3)


def test_constant_velocity_model_is_biased_in_a_turn_and_the_acceleration_model_is_not():
    """Under a constant platform acceleration a, (9) settles with a velocity error K_p a / K_v."""
    a_r = (0.0, 0.11, 0.0)
    cv = ObserverConfig(model=ObserverModel.CONSTANT_VELOCITY, k_p_1_s=3.6, k_v_1_s2=4.0, k_a_1_s3=0.0)
    _, _, evs_cv = _run_continuous(cv, np.zeros(3), np.zeros(3), seconds=8.0, a_r=a_r)
    assert evs_cv[-1, 1] == pytest.approx(3.6 * 0.11 / 4.0, rel=0.02)
    _, _, evs_ca = _run_continuous(ObserverConfig(), np.zeros(3), np.zeros(3), seconds=8.0, a_r=a_r)
    assert abs(evs_ca[-1, 1]) < 1e-3


def _vision_run(cfg, *, latency_s, compensate, seconds=6.0):
    """100 Hz steps, fixes at 30 Hz taken latency_s before they are applied."""
    v_r = np.array([1.0, 0.5, 0.0])
    mu = np.array([-1.5, 0.8, 0.2])  # vehicle moving too: its displacement matters
    p0 = np.array([1.0, 1.0, 3.0])
    st_ = observer_start(0.0, tuple(p0), None)
    errs = []
    for k in range(1, round(seconds * 100) + 1):
        t = k * 0.01
        st_ = observer_predict(cfg, st_, t, tuple(mu))
        if k % 3 == 0:
            t_exp = t - latency_s
            p_exp = p0 + (v_r - mu) * t_exp
            if compensate:
                st_ = observer_correct_delayed(cfg, st_, t_exp, tuple(p_exp))
            else:
                st_ = observer_correct(cfg, st_, tuple(p_exp), 0.03)
        errs.append(np.linalg.norm(p0 + (v_r - mu) * t - np.array(st_.p_hat_ned_m)))
    return np.array(errs), st_


def test_vision_latency_is_compensated():
    cfg = ObserverConfig()
    errs, st_ = _vision_run(cfg, latency_s=0.04, compensate=True)
    assert max(errs[-100:]) < 2e-3
    assert st_.v_hat_r_ned_m_s == pytest.approx((1.0, 0.5, 0.0), abs=0.01)
    naive, _ = _vision_run(cfg, latency_s=0.04, compensate=False)
    rel_speed = np.linalg.norm(np.array([1.0, 0.5, 0.0]) - np.array([-1.5, 0.8, 0.2]))
    assert min(naive[-100:]) > 0.5 * rel_speed * 0.04  # without it p_hat lags by ~ speed x latency


def test_stale_future_and_repeated_fixes_are_refused():
    cfg = ObserverConfig()
    st0 = observer_start(1.0, (0.0, 0.0, 2.0))
    assert observer_correct_delayed(cfg, st0, 0.5, (1.0, 0.0, 2.0)) == st0  # older than max_latency_s
    assert observer_correct_delayed(cfg, st0, 1.2, (1.0, 0.0, 2.0)) == st0  # from the future
    st1 = observer_correct_delayed(cfg, st0, 0.98, (0.1, 0.0, 2.0))
    assert st1 != st0
    assert observer_correct_delayed(cfg, st1, 0.98, (0.5, 0.0, 2.0)) == st1  # not newer than the last


def test_an_outlier_beyond_the_gate_is_refused_and_a_persistent_jump_reinitialises():
    cfg = ObserverConfig(innovation_gate_m=1.0, outliers_before_reset=3)
    st0 = observer_start(0.0, (0.0, 0.0, 2.0), (0.5, 0.0, 0.0))
    st1 = observer_correct(cfg, st0, (1e6, 0.0, 2.0), 0.01)  # a wild fix: ignored
    assert st1.p_hat_ned_m == st0.p_hat_ned_m and st1.outliers == 1
    st2 = observer_correct(cfg, st1, (0.1, 0.0, 2.0), 0.01)  # a good one clears the count
    assert st2.outliers == 0 and st2.p_hat_ned_m[0] > 0.0
    st_ = st2
    for _ in range(3):  # the platform really is elsewhere (e.g. GPS -> vision hand-over offset)
        st_ = observer_correct(cfg, st_, (5.0, 0.0, 2.0), 0.01)
    assert st_.p_hat_ned_m == (5.0, 0.0, 2.0)
    assert st_.v_hat_r_ned_m_s == st2.v_hat_r_ned_m_s  # the velocity estimate is kept
    assert st_.resets == 1 and st_.outliers == 0


def test_broadcast_platform_velocity_is_fused_with_its_time_constant():
    cfg = ObserverConfig(platform_velocity_tau_s=0.2)
    st_ = observer_start(0.0, (0.0, 0.0, 2.0))
    for _ in range(20):
        st_ = observer_fuse_platform_velocity(cfg, st_, (1.0, 0.0, 0.0), 0.01)
    assert st_.v_hat_r_ned_m_s[0] == pytest.approx(1.0 - math.exp(-0.2 / 0.2), abs=1e-12)
    off = ObserverConfig(platform_velocity_tau_s=0.0)
    assert observer_fuse_platform_velocity(off, st_, (9.0, 0.0, 0.0), 0.01) == st_


def test_repeated_timestamp_predicts_nothing():
    cfg = ObserverConfig()
    st0 = observer_start(1.0, (0.0, 0.0, 2.0), (1.0, 0.0, 0.0))
    assert observer_predict(cfg, st0, 1.0, (0.0, 0.0, 0.0)) == st0
    assert observer_predict(cfg, st0, 0.9, (0.0, 0.0, 0.0)) == st0


def _gps_run(sigma_m: float, steps: int = 1500, seed: int = 3):
    """A platform at rest 2 m below, GPS difference with noise sigma per receiver at 10 Hz, held at 100 Hz."""
    import numpy as np

    from companion.observer import ObserverConfig, observer_correct_gps, observer_predict, observer_start

    rng = np.random.default_rng(seed)
    cfg = ObserverConfig()
    st = observer_start(0.0, (0.0, 0.0, 2.0))
    v_err = []
    meas = (0.0, 0.0, 2.0)
    for k in range(1, steps):
        t = 0.01 * k
        if k % 10 == 0:
            n = rng.normal(0.0, sigma_m * math.sqrt(2.0), 3)
            meas = (float(n[0]), float(n[1]), 2.0 + float(n[2]))
        st = observer_predict(cfg, st, t, (0.0, 0.0, 0.0))
        st = observer_correct_gps(cfg, st, meas, 0.01)
        if k > 500:
            v_err.append(math.hypot(*st.v_hat_r_ned_m_s))
    return st, float(np.sqrt(np.mean(np.square(v_err))))


def test_noisy_gps_lowers_the_correction_bandwidth_so_the_velocity_estimate_stays_quiet():
    """(O1)/(O2): plain GPS (0.5 m) through the full-gain observer would put ~1 m/s of noise on v_hat_R."""
    st, v_rms = _gps_run(0.5)
    assert math.sqrt(st.gps_noise_m2 / 3.0) == pytest.approx(0.5 * math.sqrt(2.0), rel=0.35)
    assert v_rms < 0.25
    _, v_rms_rtk = _gps_run(0.02)
    assert v_rms_rtk < 0.1


def test_a_gps_outlier_is_refused_and_a_lasting_offset_is_taken_after_gps_reset_s():
    from companion.observer import ObserverConfig, observer_correct_gps, observer_predict, observer_start

    cfg = ObserverConfig()
    st = observer_start(0.0, (0.0, 0.0, 2.0))
    st = observer_correct_gps(cfg, observer_predict(cfg, st, 0.01, (0.0, 0.0, 0.0)), (9.0, 0.0, 2.0), 0.01)
    assert st.p_hat_ned_m == (0.0, 0.0, 2.0) and st.gps_refused == 1
    t = 0.01
    while t < 0.01 + cfg.gps_reset_s + 0.05:
        t += 0.01
        st = observer_correct_gps(cfg, observer_predict(cfg, st, t, (0.0, 0.0, 0.0)), (9.0, 0.0, 2.0), 0.01)
    assert st.p_hat_ned_m == pytest.approx((9.0, 0.0, 2.0)) and st.resets == 1


def test_an_implausible_platform_velocity_is_refused():
    from companion.observer import ObserverConfig, observer_fuse_platform_velocity, observer_start

    cfg = ObserverConfig()
    st = observer_start(0.0, (0.0, 0.0, 2.0), (5.0, 0.0, 0.0))
    assert observer_fuse_platform_velocity(cfg, st, (25.0, 0.0, 0.0), 0.01) is st
    moved = observer_fuse_platform_velocity(cfg, st, (5.5, 0.0, 0.0), 0.01)
    assert moved.v_hat_r_ned_m_s[0] > 5.0
