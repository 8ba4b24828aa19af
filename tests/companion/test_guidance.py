"""Sphere guidance: the near-side target (2)/(3), the spherical form (48) in NED, the update laws
(52)-(54) with their corrected signs and gating, and the analytic target derivatives."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.guidance import (
    GuidanceConfig,
    GuidanceState,
    SphereMode,
    docking_point,
    gate_eta_l,
    near_side_target,
    platform_heading,
    sphere_advance,
    sphere_point,
    sphere_rates,
    sphere_start,
    sphere_target,
)
from companion.mathutil import wrap_pi

pytestmark = pytest.mark.timeout(60)

CFG = GuidanceConfig()
MAX_INCL = math.radians(CFG.max_homing_inclination_deg)


def _fly_guidance(cfg, st0, mode, seconds, dt=0.01, psi_t=0.0, dpsi_t=0.0, p_e=0.0):
    st_ = st0
    for _ in range(round(seconds / dt)):
        _, rates = sphere_target(cfg, st_, mode, p_e, psi_t, dpsi_t)
        st_ = sphere_advance(cfg, st_, rates, dt)
    return st_


# ------------------------------------------------------------------ (2)/(3)
@settings(max_examples=100, deadline=None, derandomize=True)
@given(az=st.floats(-math.pi, math.pi), incl=st.floats(0.0, MAX_INCL - 0.01), dist=st.floats(0.3, 20.0))
def test_near_side_target_lies_on_the_line_to_the_vehicle(az, incl, dist):
    """p_rt = -ell p/|p|: on the sphere, between the platform and the vehicle (docs/PAPER-MAP.md D1)."""
    d = (dist * math.sin(incl) * math.cos(az), dist * math.sin(incl) * math.sin(az), -dist * math.cos(incl))
    p_rel = (-d[0], -d[1], -d[2])  # p = p_R - p_Q
    p_rt = near_side_target(p_rel, 1.0, MAX_INCL)
    assert math.dist(p_rt, (0.0, 0.0, 0.0)) == pytest.approx(1.0)
    assert np.dot(p_rt, d) / dist == pytest.approx(1.0)  # same direction as the vehicle


def test_vehicle_on_the_sphere_is_its_own_target():
    d = sphere_point(1.0, math.radians(20.0), 0.7)
    p_rt = near_side_target((-d[0], -d[1], -d[2]), 1.0, MAX_INCL)
    assert p_rt == pytest.approx(d, abs=1e-12)  # p_e = p_Q - p_t = 0: a fixed point (the printed sign is not)


def test_low_approach_is_lifted_to_the_cap_of_the_sphere():
    """A vehicle beside the platform (at deck height) gets a target at the maximum inclination."""
    p_rt = near_side_target((8.0, 0.0, 0.0), 1.0, MAX_INCL)  # vehicle 8 m south, level with the deck
    assert p_rt == pytest.approx((-math.sin(MAX_INCL), 0.0, -math.cos(MAX_INCL)), abs=1e-12)
    above = near_side_target((0.0, 0.0, 3.0), 1.0, MAX_INCL)
    assert above == pytest.approx((0.0, 0.0, -1.0))


def test_eq48_in_ned_puts_rho_zero_above_the_platform():
    assert sphere_point(1.0, 0.0, 1.3) == pytest.approx((0.0, 0.0, -1.0))
    x, y, z = sphere_point(2.0, math.radians(30.0), math.radians(90.0))
    assert (x, y, z) == pytest.approx((0.0, 1.0, -math.sqrt(3.0)), abs=1e-12)


def test_sphere_start_reproduces_the_homing_target():
    p_rt = near_side_target((2.0, -1.0, 2.5), 1.0, MAX_INCL)
    st0 = sphere_start(p_rt, psi_t_rad=0.4)
    assert sphere_point(st0.ell_m, st0.rho_rad, st0.lam_rad + 0.4) == pytest.approx(p_rt, abs=1e-12)


# ------------------------------------------------------------------ Prop. 3.3
def test_orbit_with_chi_zero_converges_to_the_orbit():
    """(52) with dlambda_d/dt as the feed-forward (docs/PAPER-MAP.md D5): lambda_t - lambda_d -> 0; rho -> orbit; ell -> 1."""
    st0 = GuidanceState(ell_m=0.8, lam_rad=2.0, lam_d_rad=-1.0, rho_rad=math.radians(45.0))
    end = _fly_guidance(CFG, st0, SphereMode.ORBIT, 20.0)
    assert abs(wrap_pi(end.lam_rad - end.lam_d_rad)) < 1e-3
    assert end.rho_rad == pytest.approx(math.radians(CFG.orbit_inclination_deg), abs=1e-3)
    assert end.ell_m == pytest.approx(CFG.sphere_radius_m, abs=1e-3)
    # and then it moves round at w_orb
    _, (dell, dlam, _, drho) = sphere_target(CFG, end, SphereMode.ORBIT, 0.0, 0.0, 0.0)
    assert abs(dell) < 1e-3 and abs(drho) < 1e-3
    assert dlam == pytest.approx(CFG.w_orb_rad_s, abs=1e-3)


def test_descent_with_chi_one_converges_to_the_docking_point():
    """(53) with the corrected minus signs: rho -> rho_d first, then ell -> ell_d (gated by eta_rho)."""
    cfg = replace(CFG, docking_range_m=0.3)
    st0 = GuidanceState(ell_m=1.0, lam_rad=0.3, lam_d_rad=0.3, rho_rad=math.radians(25.0))
    lam_before = st0.lam_rad
    early = _fly_guidance(cfg, st0, SphereMode.DESCEND, 0.5)
    assert early.lam_rad == pytest.approx(lam_before, abs=1e-12)  # (1 - chi) stops the orbit at once
    assert st0.ell_m - early.ell_m < 0.05  # the range waits for the inclination
    end = _fly_guidance(cfg, st0, SphereMode.DESCEND, 15.0)
    assert end.rho_rad == pytest.approx(0.0, abs=2e-3)
    assert end.ell_m == pytest.approx(0.3, abs=2e-3)
    p_t = sphere_point(end.ell_m, end.rho_rad, end.lam_rad)
    assert p_t == pytest.approx(docking_point(cfg, end.lam_rad, 0.0), abs=5e-3)  # (49)
    assert docking_point(cfg, 1.0, 2.0) == pytest.approx((0.0, 0.0, -0.3))
    tilted = replace(cfg, rho_d_deg=30.0)
    assert docking_point(tilted, 0.5, -0.5) == pytest.approx((0.15, 0.0, -0.3 * math.cos(math.radians(30.0))))


def test_default_docking_point_is_on_the_deck_so_contact_is_reached():
    """ell_d = 0: when the CoG is feet_below_cog (0.15 m) above the deck the target still sinks."""
    st0 = GuidanceState(ell_m=0.15, lam_rad=0.0, lam_d_rad=0.0, rho_rad=0.0)
    dell, _, _, _ = sphere_rates(CFG, st0, SphereMode.DESCEND, 0.0)
    assert dell < -0.1  # m/s: a real sink rate at contact, not an asymptote
    end = _fly_guidance(CFG, st0, SphereMode.DESCEND, 10.0)
    assert end.ell_m < 0.01


def test_printed_plus_signs_of_53_would_drive_away():
    """Documents docs/PAPER-MAP.md D9: with + in (53) rho and ell would grow; ours shrink."""
    st0 = GuidanceState(ell_m=1.0, lam_rad=0.0, lam_d_rad=0.0, rho_rad=0.3)
    dell, _, _, drho = sphere_rates(CFG, st0, SphereMode.DESCEND, 0.0)
    assert drho < 0.0 and dell <= 0.0


def test_eta_l_makes_the_target_wait_for_a_lagging_vehicle():
    assert gate_eta_l(CFG, 0.0) == 1.0
    assert gate_eta_l(CFG, 3.0) < 0.01
    st0 = GuidanceState(ell_m=1.0, lam_rad=0.0, lam_d_rad=1.0, rho_rad=0.3)
    fast = sphere_rates(CFG, st0, SphereMode.DESCEND, 0.0)
    slow = sphere_rates(CFG, st0, SphereMode.DESCEND, 3.0)
    assert abs(slow[3]) < 0.01 * abs(fast[3])


def test_climb_returns_to_the_top_of_the_sphere():
    st0 = GuidanceState(ell_m=0.3, lam_rad=1.0, lam_d_rad=1.0, rho_rad=0.2)
    end = _fly_guidance(CFG, st0, SphereMode.CLIMB, 15.0)
    assert end.ell_m == pytest.approx(1.0, abs=2e-3) and end.rho_rad == pytest.approx(0.0, abs=2e-3)


def test_azimuth_wraps_across_pi_without_a_jump():
    st0 = GuidanceState(ell_m=1.0, lam_rad=math.pi - 0.05, lam_d_rad=-math.pi + 0.05, rho_rad=0.4)
    _, (_, dlam, _, _) = sphere_target(CFG, st0, SphereMode.ORBIT, 0.0, 0.0, 0.0)
    # lambda_t is 0.1 rad behind lambda_d across the cut: it speeds up, it does not turn 2 pi back
    assert dlam > CFG.w_orb_rad_s
    end = _fly_guidance(CFG, st0, SphereMode.ORBIT, 30.0)
    assert -math.pi <= end.lam_rad < math.pi
    assert abs(wrap_pi(end.lam_rad - end.lam_d_rad)) < 1e-3


# ------------------------------------------------------------------ derivatives
@pytest.mark.parametrize("mode", [SphereMode.ORBIT, SphereMode.DESCEND, SphereMode.CLIMB])
def test_dp_rt_dt_matches_the_finite_difference_of_the_trajectory(mode):
    dt = 1e-4
    st_ = GuidanceState(ell_m=0.9, lam_rad=0.5, lam_d_rad=0.9, rho_rad=0.5)
    psi0, dpsi = 0.3, 0.05
    for k in range(3000):
        t = k * dt
        motion, rates = sphere_target(CFG, st_, mode, 0.05, psi0 + dpsi * t, dpsi)
        nxt = sphere_advance(CFG, st_, rates, dt)
        if k in (10, 1500, 2990):
            m2, _ = sphere_target(CFG, nxt, mode, 0.05, psi0 + dpsi * (t + dt), dpsi)
            fd = [(b - a) / dt for a, b in zip(motion.p_rt_ned_m, m2.p_rt_ned_m)]
            assert motion.v_rt_ned_m_s == pytest.approx(fd, abs=2e-3)
        st_ = nxt


def test_d2p_rt_dt2_is_the_centripetal_acceleration_of_a_steady_orbit():
    st0 = GuidanceState(ell_m=1.0, lam_rad=0.0, lam_d_rad=0.0, rho_rad=math.radians(25.0))
    motion, _ = sphere_target(CFG, st0, SphereMode.ORBIT, 0.0, 0.0, 0.0)
    r = math.sin(math.radians(25.0))
    w = CFG.w_orb_rad_s
    assert motion.a_rt_ned_m_s2 == pytest.approx((-r * w * w, 0.0, 0.0), abs=1e-9)
    assert motion.v_rt_ned_m_s == pytest.approx((0.0, r * w, 0.0), abs=1e-9)


def test_platform_heading_is_held_when_the_platform_is_slow():
    assert platform_heading((0.05, 0.05, 0.0), (0.0, 0.0, 0.0), 1.2, 0.2) == (1.2, 0.0)
    psi, dpsi = platform_heading((0.0, 1.0, 0.0), (-0.5, 0.0, 0.0), 0.0, 0.2)
    assert psi == pytest.approx(math.pi / 2)
    assert dpsi == pytest.approx(0.5)  # turning toward +x... (v x a)_z / |v|^2 = (0*0 - 1*(-0.5)) / 1


# ---------------------------------------------------------------- the view pole (issue 10.1)
def test_with_the_pole_up_the_pole_form_is_the_papers_sphere():
    from companion.guidance import UP, GuidanceState, SphereMode, sphere_target, sphere_target_about

    cfg = GuidanceConfig()
    st = GuidanceState(0.9, 0.4, 0.3, 0.3)
    for mode in (SphereMode.ORBIT, SphereMode.DESCEND, SphereMode.CLIMB):
        a, _ = sphere_target(cfg, st, mode, 0.1, 0.7, 0.2)
        b, _ = sphere_target_about(cfg, st, mode, 0.1, 0.7, 0.2, UP)
        for x, y in (
            (a.p_rt_ned_m, b.p_rt_ned_m),
            (a.v_rt_ned_m_s, b.v_rt_ned_m_s),
            (a.a_rt_ned_m_s2, b.a_rt_ned_m_s2),
        ):
            assert x == pytest.approx(y, abs=1e-12)


def test_the_pole_form_derivatives_match_finite_differences_in_a_steady_turn():
    from companion.guidance import GuidanceState, SphereMode, sphere_target_about

    cfg = GuidanceConfig()
    pole = (0.3, 0.2, -math.sqrt(1 - 0.13))
    dpsi, h = 0.3, 1e-5
    st = GuidanceState(1.0, 0.2, 0.2, math.radians(25.0))

    def p_at(dt):
        # the states on their steady orbit (rho and ell at their goals): lambda advances at w_orb
        s = GuidanceState(
            st.ell_m, st.lam_rad + cfg.w_orb_rad_s * dt, st.lam_d_rad + cfg.w_orb_rad_s * dt, st.rho_rad
        )
        return sphere_target_about(cfg, s, SphereMode.ORBIT, 0.0, 0.5 + dpsi * dt, dpsi, pole)[0]

    m = p_at(0.0)
    fd_v = [(a - b) / (2 * h) for a, b in zip(p_at(h).p_rt_ned_m, p_at(-h).p_rt_ned_m)]
    fd_a = [(a - b) / (2 * h) for a, b in zip(p_at(h).v_rt_ned_m_s, p_at(-h).v_rt_ned_m_s)]
    assert fd_v == pytest.approx(m.v_rt_ned_m_s, abs=1e-6)
    assert fd_a == pytest.approx(m.a_rt_ned_m_s2, abs=1e-5)


def test_the_pole_leans_with_the_thrust_a_turn_and_the_drag_need():
    from companion.guidance import view_pole

    cfg = GuidanceConfig()
    pole = view_pole(cfg, (0.0, 3.0, 0.0), (3.2, 0.0, 0.0), 9.8)  # 3 m/s^2 to the right, drag ahead
    tilt = math.degrees(math.acos(-pole[2]))
    assert tilt == pytest.approx(math.degrees(math.atan2(math.hypot(3.0, 3.2), 9.8)))
    assert pole[0] / pole[1] == pytest.approx(3.2 / 3.0)  # leaning forward-right, like the thrust
    assert view_pole(cfg, (0.0, 30.0, 0.0), (0.0, 0.0, 0.0), 9.8)[2] == pytest.approx(
        -math.cos(math.radians(35.0))
    )


def test_the_view_geometry_keeps_the_papers_orbit_and_gives_way_to_a_large_tracking_error():
    from companion.guidance import view_geometry

    cfg = GuidanceConfig()
    assert view_geometry(cfg, 0.03) == (1.0, pytest.approx(math.radians(25.0)))
    ell, rho = view_geometry(cfg, 0.3)  # the inclination shrinks first
    assert ell == 1.0 and 0.0 < rho < math.radians(25.0)
    room = math.radians(cfg.camera_half_fov_deg - cfg.view_margin_deg)
    assert rho + math.atan2(0.1 + 0.3, 1.0) == pytest.approx(room)
    ell, rho = view_geometry(cfg, 0.8)  # then the range grows
    assert rho == 0.0 and (0.1 + 0.8) / ell == pytest.approx(math.tan(room))


def test_the_near_side_target_turns_with_the_platforms_heading():
    """turning_motion: p_rt fixed in the heading frame; its velocity and acceleration are those of
    the point rotated about e3 (NED, down) at dpsi, checked by central differences."""
    from companion.guidance import turning_motion

    p0, w, h = (1.2, -0.7, -1.5), 0.3, 1e-4

    def rotated(t):
        c, s = math.cos(w * t), math.sin(w * t)
        return (c * p0[0] - s * p0[1], s * p0[0] + c * p0[1], p0[2])

    m = turning_motion(p0, w)
    v_fd = [(a - b) / (2 * h) for a, b in zip(rotated(h), rotated(-h), strict=True)]
    a_fd = [(a - 2 * c + b) / (h * h) for a, c, b in zip(rotated(h), p0, rotated(-h), strict=True)]
    assert m.p_rt_ned_m == p0
    assert m.v_rt_ned_m_s == pytest.approx(v_fd, abs=1e-7)
    assert m.a_rt_ned_m_s2 == pytest.approx(a_fd, abs=1e-4)
    assert turning_motion(p0, 0.0).v_rt_ned_m_s == (0.0, 0.0, 0.0)
