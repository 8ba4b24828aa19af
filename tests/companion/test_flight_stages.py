"""companion.flight: each stage of ``flight_step`` on its own, against what it specifies.

The stages are pure functions (companion/flight.py, ``flight_step``'s docstring gives the order);
each test builds the state a stage reads with ``initial_flight_state`` / ``dataclasses.replace``
and checks the stage's result against the rule it implements, computed independently here.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from companion.flight import (
    FlightConfig,
    FlightInputError,
    FlightInputs,
    Target,
    advance_stage,
    hold_target,
    initial_flight_state,
    measurement_stage,
    observer_stage,
    sphere_stage,
    target_stage,
    touchdown_stage,
    touchdown_start_stage,
    turn_stage,
    view_stage,
)
from companion.guidance import zero_motion
from companion.homing import ControlCommand
from companion.intercept import InterceptConfig
from companion.measurements import VisionFix
from companion.supervisor import Phase, Transition

CFG = FlightConfig()
GPS = (6.0, 8.0, 2.0)  # the platform 10 m away, 2 m below


def _inputs(t_s: float = 1.0, **kw: object) -> FlightInputs:
    base: dict[str, object] = {
        "t_s": t_s,
        "p_ned_m": (1.0, 2.0, -3.0),
        "v_ned_m_s": (0.5, -0.2, 0.1),
        "euler_rad": (0.0, 0.0, 0.3),
        "rate_frd_rad_s": (0.0, 0.0, 0.0),
        "p_rel_gps_ned_m": GPS,
    }
    base.update(kw)
    return FlightInputs(**base)  # type: ignore[arg-type]


def _state(**kw: object):
    return replace(initial_flight_state(CFG, _inputs(t_s=1.0)), **kw)


def _cmd(thrust_n: float = 9.0) -> ControlCommand:
    z = (0.0, 0.0, 0.0)
    return ControlCommand(
        thrust_n=thrust_n,
        rate_frd_rad_s=(0.1, 0.2, 0.3),
        th_p_m_s=z,
        mu_star_ned_m_s=z,
        mu_e_ned_m_s=z,
        rb3e=(0.0, 0.0),
        psi_e_rad=0.0,
        alpha_cmd_rad_s=z,
        saturated=False,
    )


# ---- measurement_stage: the clock and the sanitised measurements


def test_the_clock_never_runs_backwards_and_a_gap_counts_as_at_most_100_ms():
    st = _state()
    back = measurement_stage(st, _inputs(t_s=0.5))
    assert (back.t_s, back.dt_s) == (1.0, 0.0)
    same = measurement_stage(st, _inputs(t_s=1.0))
    assert (same.t_s, same.dt_s) == (1.0, 0.0)
    gap = measurement_stage(st, _inputs(t_s=3.0))
    assert (gap.t_s, gap.dt_s) == (3.0, 0.1)
    ok = measurement_stage(st, _inputs(t_s=1.02))
    assert ok.dt_s == pytest.approx(0.02, abs=1e-15)


def test_non_finite_measurements_are_dropped_and_counted_and_a_bad_vehicle_state_raises():
    st = _state(rejected_inputs=4)
    m = measurement_stage(
        st,
        _inputs(
            t_s=1.01,
            vision=VisionFix(math.nan, (1.0, 0.0, 2.0)),
            p_rel_gps_ned_m=(math.inf, 0.0, 0.0),
            v_platform_ned_m_s=(0.0, math.nan, 0.0),
        ),
    )
    assert (m.vision, m.p_rel_gps_ned_m, m.v_platform_ned_m_s, m.rejected_inputs) == (None, None, None, 7)
    with pytest.raises(FlightInputError, match="v_ned_m_s"):
        measurement_stage(st, _inputs(v_ned_m_s=(0.0, math.nan, 0.0)))


# ---- observer_stage: which measurement corrects (9)


def test_the_observer_starts_on_the_first_measurement_vision_before_gps():
    st = _state(obs=None, t_last_platform_s=-math.inf)
    fix = VisionFix(1.0, (0.5, 0.5, 3.0))
    obs, t_plat = observer_stage(
        CFG, st, measurement_stage(st, _inputs(t_s=1.01, vision=fix)), (0.0, 0.0, 0.0)
    )
    assert obs is not None and obs.p_hat_ned_m == fix.p_rel_ned_m and t_plat == 1.01
    obs, t_plat = observer_stage(CFG, st, measurement_stage(st, _inputs(t_s=1.01)), (0.0, 0.0, 0.0))
    assert obs is not None and obs.p_hat_ned_m == GPS and t_plat == 1.01
    nothing = measurement_stage(st, _inputs(t_s=1.01, p_rel_gps_ned_m=None))
    assert observer_stage(CFG, st, nothing, (0.0, 0.0, 0.0)) == (None, -math.inf)


def test_gps_corrects_the_observer_only_once_vision_has_been_lost():
    lost = CFG.supervisor.vision_lost_timeout_s
    recent = _state(sup=replace(_state().sup, t_last_vision_s=1.0), t_last_platform_s=0.5)
    far = replace(recent, sup=replace(recent.sup, t_last_vision_s=1.0 - 2.0 * lost))
    inp = _inputs(t_s=1.01, p_rel_gps_ned_m=(7.0, 8.0, 2.0))  # 1 m off the observer's estimate
    obs_recent, t_recent = observer_stage(CFG, recent, measurement_stage(recent, inp), inp.v_ned_m_s)
    obs_far, t_far = observer_stage(CFG, far, measurement_stage(far, inp), inp.v_ned_m_s)
    assert t_recent == 0.5 and t_far == 1.01  # the GPS measured the platform only in the second case
    assert obs_recent is not None and obs_far is not None
    assert obs_far.p_hat_ned_m[0] > obs_recent.p_hat_ned_m[0]  # pulled toward the GPS difference


# ---- turn_stage: the platform's acceleration and heading


def test_the_heading_follows_the_broadcast_velocity_and_is_held_without_an_observer():
    st = _state(psi_t_rad=0.25)
    m = measurement_stage(st, _inputs(t_s=1.01, v_platform_ned_m_s=(0.0, 3.0, 0.0)))
    plat = turn_stage(CFG, st, m, st.obs)
    assert plat.psi_t_rad == pytest.approx(math.pi / 2, abs=1e-12)
    blind = turn_stage(CFG, st, m, None)
    assert (blind.a_r_ned_m_s2, blind.psi_t_rad, blind.dpsi_t_rad_s) == ((0.0, 0.0, 0.0), 0.25, 0.0)


# ---- sphere_stage, touchdown_start_stage: what the transitions start and drop


def test_entering_the_orbit_starts_the_sphere_at_its_radius_and_search_drops_it():
    st = _state()
    plat = turn_stage(CFG, st, measurement_stage(st, _inputs(t_s=1.01)), st.obs)
    pole, pole_h, gcfg = view_stage(CFG, st, st.obs, plat, Phase.ORBIT, 0.01)
    to_orbit = (Transition(1.01, Phase.HOMING, Phase.ORBIT, "converged"),)
    guid = sphere_stage(gcfg, None, to_orbit, st.obs, pole, pole_h, plat.psi_t_rad)
    assert guid is not None and guid.ell_m == pytest.approx(gcfg.sphere_radius_m, rel=1e-12)
    assert sphere_stage(gcfg, guid, (), st.obs, pole, pole_h, 0.0) is guid  # no transition: kept
    to_search = (Transition(1.01, Phase.ORBIT, Phase.SEARCH, "lost"),)
    assert sphere_stage(gcfg, guid, to_search, st.obs, pole, pole_h, 0.0) is None


def test_the_touchdown_ramp_starts_from_the_last_thrust_capped_at_a_share_of_the_weight():
    air, sup = CFG.airframe, CFG.supervisor
    cap = sup.touchdown_start_thrust_g * air.mass_kg * air.gravity_m_s2
    to_td = (Transition(1.0, Phase.DESCENT, Phase.TOUCHDOWN, "contact"),)
    assert touchdown_start_stage(CFG, _state(last_thrust_n=0.5 * cap), to_td) == 0.5 * cap
    assert touchdown_start_stage(CFG, _state(last_thrust_n=2.0 * cap), to_td) == cap
    assert touchdown_start_stage(CFG, _state(touchdown_thrust_n=3.0), ()) == 3.0


# ---- hold_target, target_stage: p_e and the feed-forward


def test_blind_it_holds_the_point_where_it_went_blind_with_no_feed_forward():
    first = hold_target(_state(hold_p_ned_m=None), (1.0, 2.0, -3.0), Phase.HOMING)
    assert first.hold_p_ned_m == (1.0, 2.0, -3.0) and first.p_e_ned_m == (0.0, 0.0, 0.0)
    later = hold_target(_state(hold_p_ned_m=(1.0, 2.0, -3.0)), (1.5, 2.0, -2.0), Phase.HOMING)
    assert later.p_e_ned_m == (0.5, 0.0, 1.0)
    assert later.v_ff_ned_m_s == later.a_ff_ned_m_s2 == (0.0, 0.0, 0.0) and later.intercept_v_h_m_s is None


def _search_target(cfg: FlightConfig, gps: tuple[float, float, float]) -> tuple[Target, object]:
    st = initial_flight_state(cfg, _inputs(t_s=1.0, p_rel_gps_ned_m=gps))
    inp = _inputs(t_s=1.01, p_rel_gps_ned_m=gps)
    m = measurement_stage(st, inp)
    obs, _ = observer_stage(cfg, st, m, inp.v_ned_m_s)
    assert obs is not None
    plat = turn_stage(cfg, st, m, obs)
    pole, pole_h, gcfg = view_stage(cfg, st, obs, plat, Phase.SEARCH, m.dt_s)
    return target_stage(cfg, gcfg, st, inp, m, obs, Phase.SEARCH, None, pole, pole_h, plat), obs


def test_the_tracking_error_is_the_vehicle_minus_the_target_point():
    cfg = replace(CFG, intercept=InterceptConfig(enabled=False))
    target, obs = _search_target(cfg, GPS)
    p_rt = target.motion.p_rt_ned_m
    expected = tuple(-a - b for a, b in zip(obs.p_hat_ned_m, p_rt, strict=True))  # type: ignore[attr-defined]
    assert target.p_e_ned_m == pytest.approx(expected, abs=1e-12)
    v_exp = [a + b for a, b in zip(obs.v_hat_r_ned_m_s, target.motion.v_rt_ned_m_s, strict=True)]  # type: ignore[attr-defined]
    assert target.v_ff_ned_m_s == pytest.approx(v_exp, abs=1e-12)
    assert target.intercept_v_h_m_s is None and target.hold_p_ned_m is None


def test_far_out_in_search_the_intercept_takes_the_whole_horizontal_command():
    icfg = CFG.intercept
    assert icfg.enabled
    far = (4.0 * icfg.min_range_m, 0.0, 2.0)  # beyond 2 min_range: blend weight 1
    target, _ = _search_target(CFG, far)
    assert target.intercept_v_h_m_s is not None
    assert target.v_ff_ned_m_s[:2] == pytest.approx(target.intercept_v_h_m_s, abs=1e-12)
    assert target.p_e_ned_m[:2] == pytest.approx((0.0, 0.0), abs=1e-12)  # no horizontal position feedback


# ---- touchdown_stage, advance_stage


def test_touchdown_ramps_the_thrust_down_and_landed_sends_nothing():
    sup = CFG.supervisor
    inp = _inputs(v_ned_m_s=(0.0, 0.0, 0.0))
    half = touchdown_stage(
        sup, inp, None, (0.0, 0.0, 0.0), 0.5 * sup.touchdown_ramp_s, Phase.TOUCHDOWN, _cmd(9.0), 8.0
    )
    assert half == (pytest.approx(4.0, rel=1e-12), (0.1, 0.2, 0.3))
    landed = touchdown_stage(sup, inp, None, (0.0, 0.0, 0.0), 0.0, Phase.LANDED, _cmd(9.0), 8.0)
    assert landed == (0.0, (0.0, 0.0, 0.0))
    assert touchdown_stage(sup, inp, None, (0.0, 0.0, 0.0), 0.0, Phase.ORBIT, _cmd(9.0), 8.0) == (
        9.0,
        (0.1, 0.2, 0.3),
    )


def test_the_relative_speed_is_low_passed_exactly_and_the_view_error_only_on_the_sphere():
    tau = CFG.supervisor.rel_speed_tau_s
    st = _state(last_rel_speed_m_s=1.0, view_error_m=0.2)
    inp = _inputs(t_s=1.01, v_ned_m_s=(3.0, 0.0, 4.0))
    m = measurement_stage(st, inp)
    z = (0.0, 0.0, 0.0)
    tgt = Target(
        motion=zero_motion(z),
        sphere_rates=(0.0, 0.0, 0.0, 0.0),
        p_e_ned_m=(0.0, 0.6, 0.8),
        v_ff_ned_m_s=z,
        a_ff_ned_m_s2=z,
        hold_p_ned_m=None,
        intercept_v_h_m_s=None,
    )
    _, p_e_norm, view_err, rel = advance_stage(CFG, CFG.guidance, st, inp, m, Phase.HOMING, None, False, tgt)
    k = 1.0 - math.exp(-m.dt_s / tau)
    assert p_e_norm == pytest.approx(1.0, rel=1e-12)
    assert rel == pytest.approx(1.0 + (5.0 - 1.0) * k, rel=1e-12)
    assert view_err == 0.2  # HOMING: not on the sphere
    _, _, view_orbit, _ = advance_stage(CFG, CFG.guidance, st, inp, m, Phase.ORBIT, None, False, tgt)
    k_view = 1.0 - math.exp(-m.dt_s / CFG.guidance.view_error_tau_s)
    assert view_orbit == pytest.approx(0.2 + (1.0 - 0.2) * k_view, rel=1e-12)
    first = replace(st, last_rel_speed_m_s=math.inf)
    assert advance_stage(CFG, CFG.guidance, first, inp, m, Phase.HOMING, None, False, tgt)[3] == 5.0
