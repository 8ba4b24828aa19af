"""The landing supervisor: every transition of the phase machine, with its reason."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from companion.supervisor import (
    AbortAction,
    Phase,
    SafeAction,
    SupervisorConfig,
    SupervisorState,
    SupervisorView,
    supervisor_start,
    supervisor_step,
)

pytestmark = pytest.mark.timeout(60)

CFG = SupervisorConfig()
DT = 0.01


def view(t, **kw):
    base = dict(
        t_s=t,
        chi=False,
        landed=False,
        vision_new=False,
        gps_range_m=2.0,
        p_e_norm_m=1.0,
        rel_speed_m_s=1.0,
        height_above_deck_m=1.0,
    )
    base.update(kw)
    return SupervisorView(**base)


class Run:
    """Drive the supervisor at 100 Hz; vision fixes at 30 Hz while ``vision`` is on."""

    def __init__(self, cfg=CFG, phase=Phase.SEARCH, t=0.0):
        self.cfg = cfg
        self.st: SupervisorState = supervisor_start(t, phase)
        self.t = t
        self.k = 0
        self.log = []

    def run(self, seconds, *, vision=True, **kw):
        for _ in range(round(seconds / DT)):
            self.t = round(self.t + DT, 9)
            self.k += 1
            v = view(self.t, vision_new=vision and self.k % 3 == 0, **kw)
            self.st, trs = supervisor_step(self.cfg, self.st, v)
            self.log.extend(trs)
        return self

    @property
    def phase(self):
        return self.st.phase

    def last(self):
        return self.log[-1]


def in_phase(phase, cfg=CFG):
    """A supervisor that has been in ``phase`` a while, with vision (and chi = 1 in DESCENT)."""
    r = Run(cfg, phase)
    r.run(0.3, p_e_norm_m=0.1, rel_speed_m_s=0.6, chi=phase is Phase.DESCENT)  # nothing else happens
    assert r.phase is phase and not r.log
    return r


def test_search_to_homing_needs_consecutive_fixes_and_a_close_gps_range():
    r = Run().run(0.1, gps_range_m=5.0)
    assert r.phase is Phase.SEARCH  # 3 fixes only
    r.run(0.5, gps_range_m=5.0)
    assert r.phase is Phase.SEARCH  # in sight, but GPS says the platform is far: a false detection?
    r.run(0.2, gps_range_m=2.0)
    assert r.phase is Phase.HOMING
    assert "5 consecutive fixes" in r.last().reason or "consecutive fixes" in r.last().reason
    assert r.last().from_phase is Phase.SEARCH


def test_gaps_between_fixes_reset_the_count():
    r = Run()
    for _ in range(10):  # a fix every 0.3 s: never consecutive
        r.run(0.01, vision=True)
        r.run(0.29, vision=False)
    assert r.phase is Phase.SEARCH and r.st.vision_count <= 1


def test_homing_converges_to_orbit_after_the_hold_time():
    r = in_phase(Phase.HOMING)
    r.run(0.3, p_e_norm_m=0.2, rel_speed_m_s=0.3)
    assert r.phase is Phase.HOMING  # not held long enough
    r.run(0.1, p_e_norm_m=0.5, rel_speed_m_s=0.3)  # a jump resets the hold
    r.run(0.45, p_e_norm_m=0.2, rel_speed_m_s=0.3)
    assert r.phase is Phase.HOMING
    r.run(0.1, p_e_norm_m=0.2, rel_speed_m_s=0.3)
    assert r.phase is Phase.ORBIT
    assert "converged" in r.last().reason


def test_homing_needs_small_relative_speed_too():
    r = in_phase(Phase.HOMING).run(2.0, p_e_norm_m=0.1, rel_speed_m_s=0.8)
    assert r.phase is Phase.HOMING


def test_orbit_to_descent_on_authorisation_with_small_error():
    r = in_phase(Phase.ORBIT).run(1.0, chi=True, p_e_norm_m=0.4)
    assert r.phase is Phase.ORBIT  # authorised, but not tracking well enough yet
    r.run(0.02, chi=True, p_e_norm_m=0.1)
    assert r.phase is Phase.DESCENT and "authorised" in r.last().reason


def test_orbit_error_too_large_goes_back_to_homing():
    r = in_phase(Phase.ORBIT).run(0.02, p_e_norm_m=2.0)
    assert r.phase is Phase.HOMING and "too large" in r.last().reason


def test_descent_contact_from_the_autopilot_or_the_height():
    r = in_phase(Phase.DESCENT).run(0.02, chi=True, p_e_norm_m=0.05, landed=True)
    assert r.phase is Phase.TOUCHDOWN and "ON_GROUND" in r.last().reason
    low = CFG.feet_below_cog_m + CFG.contact_margin_m - 0.01
    r = in_phase(Phase.DESCENT).run(0.05, chi=True, p_e_norm_m=0.05, height_above_deck_m=low)
    assert r.phase is Phase.DESCENT  # must hold for contact_hold_s
    r.run(0.1, chi=True, p_e_norm_m=0.05, height_above_deck_m=low)
    assert r.phase is Phase.TOUCHDOWN and "CoG" in r.last().reason


def test_contact_is_predicted_ahead_by_the_link_latency():
    """With a contact lead (twice the link latency, set by schedule_gains) the contact test uses the
    height the vehicle will have when its thrust cut arrives: h - sink * lead. 5 cm above the contact
    height, sinking at 0.25 m/s relative to the deck, a 0.2 s lead counts as contact; a climb does not,
    and without a lead (a direct link) the measured height alone decides, as before."""
    above = CFG.feet_below_cog_m + CFG.contact_margin_m + 0.04
    led = replace(CFG, contact_lead_s=0.2)
    kw = dict(chi=True, p_e_norm_m=0.05, height_above_deck_m=above)
    r = in_phase(Phase.DESCENT, cfg=led).run(0.2, sink_rel_m_s=0.25, **kw)
    assert r.phase is Phase.TOUCHDOWN and "CoG" in r.last().reason
    assert in_phase(Phase.DESCENT, cfg=led).run(0.2, sink_rel_m_s=-0.25, **kw).phase is Phase.DESCENT
    assert in_phase(Phase.DESCENT).run(0.2, sink_rel_m_s=0.25, **kw).phase is Phase.DESCENT


def test_touchdown_ramps_for_its_time_then_landed():
    r = in_phase(Phase.DESCENT).run(0.02, chi=True, landed=True)
    t_td = r.last().t_s
    r.run(CFG.touchdown_ramp_s - 0.05, landed=True)
    assert r.phase is Phase.TOUCHDOWN
    r.run(0.1, landed=True)
    assert r.phase is Phase.LANDED
    assert r.last().t_s - t_td == pytest.approx(CFG.touchdown_ramp_s, abs=0.011)
    r.run(1.0, landed=False, vision=False)  # final
    assert r.phase is Phase.LANDED


def test_authorisation_withdrawn_goes_back_to_orbit_above_the_commit_height():
    r = in_phase(Phase.DESCENT).run(0.02, chi=False, p_e_norm_m=0.05, height_above_deck_m=0.6)
    assert r.phase is Phase.ORBIT and "withdrawn" in r.last().reason


def test_below_the_commit_height_the_descent_continues_without_authorisation_or_vision():
    r = in_phase(Phase.DESCENT).run(2.0, chi=False, vision=False, p_e_norm_m=0.05, height_above_deck_m=0.3)
    assert r.phase is Phase.DESCENT


def test_descent_error_too_large_goes_back_to_orbit():
    r = in_phase(Phase.DESCENT).run(0.02, chi=True, p_e_norm_m=0.6, height_above_deck_m=0.8)
    assert r.phase is Phase.ORBIT and "too large" in r.last().reason


@pytest.mark.parametrize("phase", [Phase.HOMING, Phase.ORBIT, Phase.DESCENT])
def test_target_lost_climbs_back_and_reacquires(phase):
    r = in_phase(phase)
    r.run(CFG.vision_lost_timeout_s - 0.05, vision=False, chi=True, p_e_norm_m=0.4)
    assert r.phase is phase
    r.run(0.1, vision=False, chi=True, p_e_norm_m=0.4)
    assert r.phase is Phase.REACQUIRE
    assert "target lost" in r.last().reason and "retry 1" in r.last().reason
    r.run(0.2, vision=True)
    assert r.phase is Phase.HOMING and "re-acquired" in r.last().reason


@pytest.mark.parametrize(
    ("action", "final"), [(SafeAction.HOLD, Phase.HOLD), (SafeAction.ABORT, Phase.ABORT)]
)
def test_retries_are_bounded_then_the_safe_action(action, final):
    cfg = replace(CFG, max_reacquire_retries=2, on_retries_exhausted=action, abort_action=AbortAction.LAND)
    r = Run(cfg, Phase.HOMING)
    for _ in range(2):
        r.run(0.3, vision=True)
        r.run(0.6, vision=False)
        assert r.phase is Phase.REACQUIRE
        r.run(0.2, vision=True)
        assert r.phase is Phase.HOMING
    r.run(0.6, vision=False)
    assert r.phase is final
    assert "2 re-acquisitions used" in r.last().reason
    if final is Phase.ABORT:
        assert "land" in r.last().reason
        r.run(2.0, vision=True)
        assert r.phase is Phase.ABORT  # the hand-over to the autopilot is final
    else:
        assert "budget left" in r.last().reason


def test_hold_is_not_final_a_steady_view_starts_a_new_attempt():
    cfg = replace(CFG, max_reacquire_retries=0, steady_view_s=1.0, landing_budget_s=100.0)
    r = Run(cfg, Phase.HOMING)
    r.run(0.6, vision=False)
    assert r.phase is Phase.HOLD
    r.run(0.9, vision=True)
    assert r.phase is Phase.HOLD  # seen, but not yet for steady_view_s
    r.run(0.2, vision=True)
    assert r.phase is Phase.HOMING
    why = r.last().reason
    assert why.startswith("attempt 2: target in steady view for 1.0") and "budget left" in why
    assert r.st.retries == 0 and r.st.attempt == 2
    r.run(0.6, vision=False)  # lost again: retries were reset, but there are none: HOLD again
    assert r.phase is Phase.HOLD
    r.run(1.2, vision=True)
    assert r.phase is Phase.HOMING and r.st.attempt == 3


def test_a_flickering_target_is_not_a_steady_view():
    cfg = replace(CFG, max_reacquire_retries=0, steady_view_s=1.0)
    r = Run(cfg, Phase.HOMING).run(0.6, vision=False)
    assert r.phase is Phase.HOLD
    for _ in range(10):  # 0.3 s of fixes, then a gap longer than vision_gap_s
        r.run(0.3, vision=True)
        r.run(0.25, vision=False)
    assert r.phase is Phase.HOLD


def test_no_new_attempt_once_the_landing_budget_is_spent_and_it_says_so_once():
    cfg = replace(CFG, max_reacquire_retries=0, landing_budget_s=5.0)
    r = Run(cfg, Phase.HOMING)
    r.run(0.6, vision=False)
    assert r.phase is Phase.HOLD and "budget left" in r.last().reason
    r.run(5.0, vision=False)
    assert r.last().from_phase is Phase.HOLD and r.last().to_phase is Phase.HOLD
    assert "landing budget of 5 s spent" in r.last().reason
    n = len(r.log)
    r.run(3.0, vision=True)
    assert r.phase is Phase.HOLD and len(r.log) == n  # no attempt, no repeated announcement


def test_retries_exhausted_after_the_budget_hold_at_once_without_a_promise():
    cfg = replace(CFG, max_reacquire_retries=0, landing_budget_s=1.0)
    r = Run(cfg, Phase.HOMING).run(2.0, vision=True)
    r.run(0.6, vision=False)
    assert r.phase is Phase.HOLD and "no new attempt" in r.last().reason
    r.run(2.0, vision=True)
    assert r.phase is Phase.HOLD


def test_reacquire_times_out_into_the_safe_action():
    cfg = replace(CFG, reacquire_timeout_s=2.0)
    r = Run(cfg, Phase.REACQUIRE).run(2.05, vision=False)
    assert r.phase is Phase.HOLD and "not re-acquired" in r.last().reason


def test_transitions_carry_time_and_at_most_one_per_step():
    r = Run().run(3.0, gps_range_m=1.0, p_e_norm_m=0.05, rel_speed_m_s=0.05, chi=True, landed=False)
    ts = [tr.t_s for tr in r.log]
    assert len(ts) == len(set(ts))
    assert [tr.to_phase for tr in r.log] == [Phase.HOMING, Phase.ORBIT, Phase.DESCENT]
    for a, b in zip(r.log, r.log[1:]):
        assert a.to_phase is b.from_phase


def test_infinite_initial_errors_do_not_trigger_anything():
    r = Run(CFG, Phase.HOMING)
    r.st, trs = supervisor_step(
        CFG, r.st, view(0.01, vision_new=True, p_e_norm_m=math.inf, rel_speed_m_s=math.inf)
    )
    assert not trs
