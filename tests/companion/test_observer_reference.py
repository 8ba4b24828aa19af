"""companion.observer: the plain-float observer (9) against linear-systems references.

* Prediction: the model part of (9), x' = A x + B mu with x = (p_hat, v_hat_R, a_hat_R), integrated
  exactly over the step by the matrix exponential of the augmented system (scipy.linalg.expm),
  with the vehicle velocity mu held. The fast code writes the polynomial solution by hand.
* Correction: the held-innovation Euler step x += T K (p - p_hat), K = (K_p, K_v, K_a) (x) I3,
  with T clipped to [0, min(max_hold_s, 1/K_p)].
* Delay compensation: p_hat at the exposure time from the platform model run backwards
  (expm with -lag) and the vehicle's recorded path interpolated by numpy.

All to 1e-12 over random states, inside the innovation gate and the speed/acceleration caps.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from companion.observer import (
    ObserverConfig,
    ObserverModel,
    ObserverState,
    observer_correct,
    observer_correct_delayed,
    observer_predict,
)

pytestmark = pytest.mark.timeout(120)

TOL = 1e-12
I3, Z3 = np.eye(3), np.zeros((3, 3))
CONFIGS = (
    ObserverConfig(),
    ObserverConfig(model=ObserverModel.CONSTANT_VELOCITY, k_p_1_s=3.6, k_v_1_s2=4.0, k_a_1_s3=0.0),
    ObserverConfig(k_p_1_s=6.0, k_v_1_s2=12.0, k_a_1_s3=8.0, max_hold_s=0.2),
)


def model_matrices(cfg: ObserverConfig) -> tuple[np.ndarray, np.ndarray]:
    """dp = v_R - mu, dv_R = a_R (constant acceleration) or 0, da_R = 0."""
    couple = I3 if cfg.model is ObserverModel.CONSTANT_ACCELERATION else Z3
    a = np.block([[Z3, I3, Z3], [Z3, Z3, couple], [Z3, Z3, Z3]])
    b = np.vstack([-I3, Z3, Z3])
    return a, b


def reference_predict(cfg: ObserverConfig, s: ObserverState, dt: float, mu: np.ndarray) -> np.ndarray:
    a, b = model_matrices(cfg)
    aug = np.zeros((12, 12))
    aug[:9, :9], aug[:9, 9:] = a, b
    phi = expm(aug * dt)
    x = np.concatenate([s.p_hat_ned_m, s.v_hat_r_ned_m_s, s.a_hat_r_ned_m_s2])
    return phi[:9, :9] @ x + phi[:9, 9:] @ mu


def reference_correct(cfg: ObserverConfig, s: ObserverState, e: np.ndarray, hold_s: float) -> np.ndarray:
    t = min(max(hold_s, 0.0), cfg.max_hold_s, 1.0 / cfg.k_p_1_s)
    k_a = cfg.k_a_1_s3 if cfg.model is ObserverModel.CONSTANT_ACCELERATION else 0.0
    gain = np.kron(np.array([cfg.k_p_1_s, cfg.k_v_1_s2, k_a])[:, None], I3)  # 9 x 3
    x = np.concatenate([s.p_hat_ned_m, s.v_hat_r_ned_m_s, s.a_hat_r_ned_m_s2])
    return x + t * gain @ e


def _f(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _vec3(lo: float, hi: float):
    return st.tuples(_f(lo, hi), _f(lo, hi), _f(lo, hi))


@st.composite
def states(draw, cfg: ObserverConfig) -> ObserverState:
    t = draw(_f(0.0, 100.0))
    n = draw(st.integers(2, 20))
    steps = draw(st.lists(_f(0.002, 0.03), min_size=n, max_size=n))
    times = t - np.cumsum(steps[::-1])[::-1]
    path = np.cumsum(draw(st.lists(_vec3(-0.1, 0.1), min_size=n + 1, max_size=n + 1)), axis=0)
    history = tuple((float(tt), *map(float, pp)) for tt, pp in zip([*times, t], path, strict=True))
    acc = draw(_vec3(-1.5, 1.5)) if cfg.model is ObserverModel.CONSTANT_ACCELERATION else (0.0, 0.0, 0.0)
    return ObserverState(
        t_s=t,
        p_hat_ned_m=draw(_vec3(-20.0, 20.0)),
        v_hat_r_ned_m_s=draw(_vec3(-10.0, 10.0)),
        a_hat_r_ned_m_s2=acc,
        t_last_fix_s=t - draw(_f(0.05, 0.3)),
        history=history,
    )


@st.composite
def cases(draw):
    cfg = draw(st.sampled_from(CONFIGS))
    return cfg, draw(states(cfg))


@settings(max_examples=120, deadline=None, derandomize=True)
@given(cases(), _f(0.0005, 0.05), _vec3(-10.0, 10.0))
def test_prediction_is_the_exact_solution_of_the_model(case, dt, mu):
    cfg, s = case
    new = observer_predict(cfg, s, s.t_s + dt, mu)
    x = reference_predict(cfg, s, dt, np.asarray(mu))
    assert np.allclose(new.p_hat_ned_m, x[0:3], rtol=TOL, atol=TOL)
    assert np.allclose(new.v_hat_r_ned_m_s, x[3:6], rtol=TOL, atol=TOL)
    assert new.a_hat_r_ned_m_s2 == s.a_hat_r_ned_m_s2  # (and x[6:9] is it too: the model keeps a)
    assert np.allclose(x[6:9], s.a_hat_r_ned_m_s2, atol=0.0)
    # the vehicle's recorded path gains its displacement mu dt
    assert new.t_s == s.t_s + dt and new.history[-1][0] == new.t_s
    assert np.allclose(
        new.history[-1][1:], np.asarray(s.history[-1][1:]) + np.asarray(mu) * dt, rtol=TOL, atol=TOL
    )


@settings(max_examples=120, deadline=None, derandomize=True)
@given(cases(), _vec3(-1.5, 1.5), _f(-0.01, 0.5))
def test_correction_is_the_held_innovation_euler_step(case, e, hold_s):
    cfg, s = case
    e = np.asarray(e) * 0.5  # inside the innovation gate and the acceleration cap
    meas = np.asarray(s.p_hat_ned_m) + e
    new = observer_correct(cfg, s, tuple(meas), hold_s)
    x = reference_correct(cfg, s, meas - np.asarray(s.p_hat_ned_m), hold_s)
    assert np.allclose(new.p_hat_ned_m, x[0:3], rtol=TOL, atol=TOL)
    assert np.allclose(new.v_hat_r_ned_m_s, x[3:6], rtol=TOL, atol=TOL)
    assert np.allclose(new.a_hat_r_ned_m_s2, x[6:9], rtol=TOL, atol=TOL)


@settings(max_examples=120, deadline=None, derandomize=True)
@given(cases(), st.floats(0.0, 1.0), _vec3(-0.5, 0.5))
def test_delayed_fix_is_compared_with_p_hat_at_its_exposure_time(case, lag_fraction, e_back):
    cfg, s = case
    hist = np.asarray(s.history)
    t_meas = float(s.t_s - lag_fraction * min(cfg.max_latency_s, s.t_s - hist[0, 0]))
    t_meas = max(t_meas, s.t_last_fix_s + 1e-6)
    lag = s.t_s - t_meas
    # p_hat at t_meas: the platform model run backwards, plus the vehicle's displacement since then
    a, _ = model_matrices(cfg)
    plat = expm(a * -lag) @ np.concatenate([np.zeros(3), s.v_hat_r_ned_m_s, s.a_hat_r_ned_m_s2])
    vehicle_then = np.array([np.interp(t_meas, hist[:, 0], hist[:, k]) for k in (1, 2, 3)])
    p_back = np.asarray(s.p_hat_ned_m) + plat[0:3] + (hist[-1, 1:] - vehicle_then)
    meas = p_back + np.asarray(e_back)
    new = observer_correct_delayed(cfg, s, t_meas, tuple(meas))
    x = reference_correct(cfg, s, meas - p_back, t_meas - s.t_last_fix_s)
    assert new.t_last_fix_s == t_meas
    assert np.allclose(new.p_hat_ned_m, x[0:3], rtol=TOL, atol=TOL)
    assert np.allclose(new.v_hat_r_ned_m_s, x[3:6], rtol=TOL, atol=TOL)
    assert np.allclose(new.a_hat_r_ned_m_s2, x[6:9], rtol=TOL, atol=TOL)


def test_configs_above_cover_both_models():
    assert {c.model for c in CONFIGS} == set(ObserverModel)
    assert all(dataclasses.is_dataclass(c) for c in CONFIGS)
