"""companion.homing: the plain-float ``homing_step`` against a readable numpy reference.

The reference writes the controller once, equation by equation, on numpy vectors and matrices:
R from the Euler angles by scipy, Pi(t) = w(t) (x) I3 as a real 3x9 matrix, R_hat and its inverse
by numpy, every saturation as a named step (docs/PAPER-MAP.md, sections 2 and 3). The fast step
must agree with it to 1e-12 over random states, inputs and flags, for the working set, the
printed gains and variants that switch the optional terms.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from companion.homing import (
    AirframeConfig,
    HomingConfig,
    HomingState,
    TrackingReference,
    VehicleSample,
    homing_step,
    paper_literal_homing,
)
from companion.mathutil import rotation_zyx

pytestmark = pytest.mark.timeout(120)

TOL = 1e-12
E3 = np.array([0.0, 0.0, 1.0])


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def lowpass(dt: float, tau: float) -> float:
    return 1.0 - math.exp(-dt / tau)


def cap_norm(v: np.ndarray, limit: float) -> tuple[np.ndarray, bool]:
    n = float(np.linalg.norm(v))
    return (v * (limit / n), True) if n > limit else (v, False)


def cap_apart(v: np.ndarray, h_limit: float, v_limit: float) -> tuple[np.ndarray, bool]:
    """Horizontal norm and vertical component capped apart (PX4's position controller's split)."""
    h, h_capped = cap_norm(v[:2], h_limit)
    z = float(np.clip(v[2], -v_limit, v_limit))
    return np.array([h[0], h[1], z]), h_capped or z != v[2]


def reference_homing(
    cfg: HomingConfig, air: AirframeConfig, s: HomingState, t, dt, ref: TrackingReference, veh, inner=None
):
    """(state, command) as dicts; ``inner``, if a dict, receives the intermediate signals that
    homing_step's stages hand on (tests/companion/test_homing_stages.py)."""
    m, g = air.mass_kg, air.gravity_m_s2
    phi, theta, psi = veh.euler_rad
    R = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()  # R_B^I
    mu = np.asarray(veh.mu_ned_m_s)
    q_rate = veh.rate_frd_rad_s[1]
    fresh, sat = s.fresh, False
    slewed = act_sat = False  # the slew limit of mu*; the actuator-side limits (zeta_3, tilt, thrust)

    # (17) with |p_Q - p_t| capped
    e_raw = np.asarray(ref.p_e_ned_m)
    if ref.search:  # apart; the search cap lets k1 |e| reach the search speed cap
        h_cap = max(cfg.position_error_cap_m, cfg.search_feedback_speed_m_s / cfg.k1_1_s)
        e, capped = cap_apart(e_raw, h_cap, cfg.position_error_cap_m)
    else:
        e, capped = cap_norm(e_raw, cfg.position_error_cap_m)
    sat |= capped
    th = cfg.k1_1_s * e
    h_p = math.exp(-cfg.h_alpha_1_s * max(t - s.t0_s, 0.0)) + cfg.h_min_m2_s2
    den = math.sqrt(h_p + th @ th)
    fb = -th - (s.rho_hat_m_s / den if den > 0.0 else 0.0) * th
    env = ref.envelope
    v_cap = (cfg.search_feedback_speed_m_s if ref.search else cfg.max_feedback_speed_m_s) * env
    if ref.search:
        fb, capped = cap_apart(fb, v_cap, cfg.max_feedback_speed_m_s * env)
    else:
        fb, capped = cap_norm(fb, v_cap)
    sat |= capped
    path_capped = sat
    w = np.array([math.sin(cfg.basis_w_rad_s * t), math.cos(cfg.basis_w_rad_s * t), 1.0])
    Pi_T = np.kron(w, np.eye(3))  # Pi^T: 3 x 9, Pi^T Theta = sum_j w_j Theta_j
    theta_hat = np.asarray(s.theta_hat)
    if cfg.use_basis:
        fb = fb + Pi_T @ theta_hat
    v_ff = np.asarray(ref.v_ff_ned_m_s) if cfg.use_observer_feedforward else np.zeros(3)
    a_ff = np.asarray(ref.a_ff_ned_m_s2) if cfg.use_observer_feedforward else np.zeros(3)
    a_max = cfg.search_accel_max_m_s2 if ref.search else cfg.mu_star_accel_max_m_s2
    if a_max > 0.0:  # slew limit, starting from the vehicle's own relative velocity
        start = mu - v_ff if fresh else np.asarray(s.fb_s)
        step = fb - start
        if np.linalg.norm(step) > a_max * dt:
            fb = start + step * (a_max * dt / np.linalg.norm(step))
            slewed = True
    mu_star = v_ff + fb
    fb_f = fb if fresh else np.asarray(s.fb_f) + (fb - np.asarray(s.fb_f)) * lowpass(dt, cfg.mu_star_tau_s)
    dmu_star = a_ff + (fb - fb_f) / cfg.mu_star_tau_s

    # (23), (27): mu_e and zeta
    mu_e = mu - mu_star
    sigma = np.asarray(s.sigma_hat_frd_m_s2)
    if ref.level:
        zeta = g * E3
    else:
        backstep, _ = cap_norm(cfg.k1_1_s * th, cfg.backstep_accel_max_m_s2)
        zeta = np.asarray(cfg.k_mu_1_s) * mu_e + R @ sigma - dmu_star + backstep + g * E3
    z3 = float(np.clip(zeta[2], cfg.zeta3_min_g * g, cfg.zeta3_max_g * g))
    sat |= z3 != zeta[2]
    act_sat |= z3 != zeta[2]
    tilt_max_deg = cfg.search_tilt_max_deg if ref.search else cfg.tilt_max_deg
    zh, capped = cap_norm(zeta[:2], z3 * math.tan(math.radians(tilt_max_deg)))
    sat |= capped
    act_sat |= capped
    # (29), (30)
    c = max(R[2, 2], 0.2)
    thrust_raw = m * z3 / c
    thrust = float(np.clip(thrust_raw, cfg.thrust_min_g * m * g, cfg.thrust_max_g * m * g))
    sat |= thrust != thrust_raw
    act_sat |= thrust != thrust_raw
    xi = c * zh / z3
    # (26) on xi, (33), (37)
    xi_hat = xi if fresh else np.asarray(s.xi_hat) + (xi - np.asarray(s.xi_hat)) * lowpass(dt, cfg.kappa1_s)
    dxi_hat = (xi - xi_hat) / cfg.kappa1_s if cfg.use_xi_dot_feedforward else np.zeros(2)
    rb3e = R[:2, 2] - xi_hat
    if ref.level:
        cross = np.zeros(2)
    else:
        cm = cfg.cross_term_max_rad_s
        cross = np.clip(cfg.cross_term_gain * thrust / m * mu_e[:2], -cm, cm)
    R_hat = np.array([[-R[0, 1], R[0, 0]], [-R[1, 1], R[1, 0]]])
    det = np.linalg.det(R_hat)  # = R33 by (32)
    det_used = math.copysign(0.2, det if det != 0 else 1.0) if abs(det) < 0.2 else det
    alpha_R = np.linalg.inv(R_hat) @ (-cfg.k3_1_s * rb3e + dxi_hat + cross) * (det / det_used)
    # (40)-(43)
    psi_d = ref.yaw_ref_rad
    psi_c = (
        psi_d if fresh else wrap(s.psi_hat_c_rad + wrap(psi_d - s.psi_hat_c_rad) * lowpass(dt, cfg.kappa3_s))
    )
    dpsi_c = wrap(psi_d - psi_c) / cfg.kappa3_s
    psi_e = wrap(psi - psi_c)
    cf = math.cos(phi)
    cf = math.copysign(0.2, cf) if abs(cf) < 0.2 else cf
    alpha_r = -(math.sin(phi) / cf) * q_rate + (math.cos(theta) / cf) * (-cfg.k4_1_s * psi_e + dpsi_c)
    alpha = np.clip([*alpha_R, alpha_r], -cfg.rate_max_rad_s, cfg.rate_max_rad_s)
    # (35), (42)
    gains = np.array([lowpass(dt, cfg.kappa2_s)] * 2 + [lowpass(dt, cfg.kappa4_s)])
    alpha_hat = alpha if fresh else np.asarray(s.alpha_hat) + (alpha - np.asarray(s.alpha_hat)) * gains

    # (18), (19), (28)
    rho = s.rho_hat_m_s
    gate = not ref.level and not sat and np.linalg.norm(e_raw) < cfg.adapt_error_m and dt > 0.0
    if gate and ref.adapt:
        drho = cfg.k1_1_s * cfg.k2 * (th @ th) / den - cfg.rho_leak_1_s * rho if den > 0.0 else 0.0
        rho = min(max(rho + drho * dt, 0.0), cfg.rho_max_m_s)
        if cfg.use_basis and cfg.gamma > 0.0:
            theta_hat = theta_hat * (1.0 - cfg.theta_leak_1_s * dt) - cfg.k1_1_s * cfg.gamma * dt * (
                Pi_T.T @ th
            )
            theta_hat = np.clip(theta_hat, -cfg.theta_max_m_s, cfg.theta_max_m_s)
    # sigma_hat (28): near the target the path adaptation's gate; searching, a steady chase (no
    # actuator limit, mu* not slewing, a bounded velocity error): that lasting error is drag
    chase = (
        not ref.level
        and not act_sat
        and not slewed
        and mu_e @ mu_e < cfg.sigma_adapt_speed_error_m_s**2
        and dt > 0.0
    )
    if ((ref.search and chase) or (not ref.search and gate)) and cfg.lambda_sigma > 0.0:
        sigma, _ = cap_norm(sigma + cfg.lambda_sigma * dt * (R.T @ mu_e), cfg.sigma_max_m_s2)

    if inner is not None:
        inner.update(
            th2=float(th @ th), den=den, basis=w[:2], dmu_star=dmu_star, capped=path_capped, slewed=slewed,
            act_sat=act_sat, xi=xi, alpha_R=alpha_R, alpha_r=alpha_r,
        )  # fmt: skip
    state = dict(
        xi_hat=xi_hat, alpha_hat=alpha_hat, psi_hat_c_rad=psi_c, fb_s=fb, fb_f=fb_f,
        rho_hat_m_s=rho, theta_hat=theta_hat, sigma_hat_frd_m_s2=sigma,
    )  # fmt: skip
    cmd = dict(
        thrust_n=thrust, rate_frd_rad_s=alpha_hat, th_p_m_s=th, mu_star_ned_m_s=mu_star, mu_e_ned_m_s=mu_e,
        rb3e=rb3e, psi_e_rad=psi_e, alpha_cmd_rad_s=alpha, saturated=sat,
    )  # fmt: skip
    return state, cmd


# ------------------------------------------------------------------ random cases
def _f(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _vec(n: int, lo: float, hi: float):
    return st.tuples(*[_f(lo, hi)] * n)


CONFIGS = (
    HomingConfig(),
    paper_literal_homing(),
    HomingConfig(
        cross_term_gain=1.0, use_xi_dot_feedforward=False, theta_leak_1_s=0.1, kappa2_s=0.03, kappa4_s=0.05
    ),
    HomingConfig(use_basis=False, use_observer_feedforward=False, mu_star_accel_max_m_s2=0.0),
    HomingConfig(
        adapt_error_m=100.0,
        position_error_cap_m=100.0,
        max_feedback_speed_m_s=50.0,
        tilt_max_deg=80.0,
        zeta3_max_g=5.0,
        thrust_max_g=5.0,
    ),
)


@st.composite
def cases(draw):
    cfg = draw(st.sampled_from(CONFIGS))
    t0 = draw(_f(0.0, 30.0))
    state = HomingState(
        t0_s=t0,
        fresh=draw(st.booleans()),
        xi_hat=draw(_vec(2, -0.5, 0.5)),
        alpha_hat=draw(_vec(3, -3.0, 3.0)),
        psi_hat_c_rad=draw(_f(-math.pi, math.pi)),
        fb_s=draw(_vec(3, -3.0, 3.0)),
        fb_f=draw(_vec(3, -3.0, 3.0)),
        rho_hat_m_s=draw(_f(0.0, 0.5)),
        theta_hat=draw(_vec(9, -2.0, 2.0)),
        sigma_hat_frd_m_s2=draw(_vec(3, -3.0, 3.0)),
    )
    e_scale = draw(st.sampled_from([0.3, 1.5, 8.0]))  # inside the adaptation gate, outside, capped
    ref = TrackingReference(
        p_e_ned_m=draw(_vec(3, -e_scale, e_scale)),
        v_ff_ned_m_s=draw(_vec(3, -5.0, 5.0)),
        a_ff_ned_m_s2=draw(_vec(3, -2.0, 2.0)),
        yaw_ref_rad=draw(_f(-math.pi, math.pi)),
        adapt=draw(st.booleans()),
        level=draw(st.booleans()),
        search=draw(st.booleans()),
    )
    euler = (draw(_f(-0.7, 0.7)), draw(_f(-0.7, 0.7)), draw(_f(-math.pi, math.pi)))
    veh = VehicleSample(draw(_vec(3, -5.0, 5.0)), euler, draw(_vec(3, -3.0, 3.0)), rotation_zyx(*euler))
    t = t0 + draw(_f(0.0, 20.0))
    dt = draw(st.sampled_from([0.01, 0.004, 0.0]))
    air = AirframeConfig(mass_kg=draw(_f(0.5, 3.0)))
    return cfg, air, state, t, dt, ref, veh


def _close(a, b) -> bool:
    a, b = np.atleast_1d(np.asarray(a, float)), np.atleast_1d(np.asarray(b, float))
    return bool(np.all(np.abs(a - b) <= TOL * np.maximum(1.0, np.abs(b))))


@settings(max_examples=400, deadline=None, derandomize=True)
@given(cases())
def test_homing_step_matches_the_numpy_reference(case):
    cfg, air, state, t, dt, ref, veh = case
    new, cmd = homing_step(cfg, air, state, t, dt, ref, veh)
    ref_state, ref_cmd = reference_homing(cfg, air, state, t, dt, ref, veh)
    assert new.t0_s == state.t0_s and new.fresh is False
    for name, value in ref_state.items():
        assert _close(getattr(new, name), value), f"state.{name}: {getattr(new, name)} vs reference {value}"
    for name, value in ref_cmd.items():
        if name == "saturated":
            assert cmd.saturated is bool(value)
        else:
            assert _close(getattr(cmd, name), value), (
                f"command.{name}: {getattr(cmd, name)} vs reference {value}"
            )


def test_the_reference_sees_the_whole_state():
    """The reference covers every field of HomingState and ControlCommand (a new field must be added)."""
    case = (HomingConfig(), AirframeConfig(), HomingState(0.0, True, (0.0, 0.0), (0.0,) * 3, 0.0, (0.0,) * 3,
            (0.0,) * 3, 0.0, (0.0,) * 9, (0.0,) * 3), 1.0, 0.01,
            TrackingReference((0.1, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3, 0.0), VehicleSample((0.0,) * 3, (0.0,) * 3,
            (0.0,) * 3, rotation_zyx(0.0, 0.0, 0.0)))  # fmt: skip
    ref_state, ref_cmd = reference_homing(*case)
    assert set(ref_state) | {"t0_s", "fresh"} == {f.name for f in dataclasses.fields(HomingState)}
    assert set(ref_cmd) == {f.name for f in dataclasses.fields(homing_step(*case)[1])}


@settings(max_examples=200, deadline=None, derandomize=True)
@given(_f(-math.pi, math.pi), _f(-1.5, 1.5), _f(-math.pi, math.pi))
def test_rotation_zyx_is_scipys_intrinsic_zyx(roll, pitch, yaw):
    ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    assert np.allclose(np.reshape(rotation_zyx(roll, pitch, yaw), (3, 3)), ref, rtol=0.0, atol=TOL)
