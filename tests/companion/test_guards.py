"""The divergence guards: a condition held long enough trips an abort, one noisy sample never does."""

import math

from companion.guards import GuardConfig, GuardState, GuardView, guards_step

CFG = GuardConfig()


def view(t, tilt_deg=0.0, v_down=0.0, height=2.0, err=0.0, tracking=True):
    return GuardView(t, (math.radians(tilt_deg), 0.0, 0.0), v_down, height, err, tracking)


def run(views, cfg=CFG):
    st = GuardState()
    for v in views:
        st = guards_step(cfg, st, v)
    return st


def test_a_tilt_above_the_limit_trips_only_once_it_has_lasted_tilt_hold_s():
    short = run([view(0.01 * k, tilt_deg=60.0 if k < 20 else 5.0) for k in range(100)])
    assert short.tripped == ""
    held = run([view(0.01 * k, tilt_deg=60.0) for k in range(int(CFG.tilt_hold_s / 0.01) + 2)])
    assert held.tripped.startswith("tilt 60 deg")


def test_sinking_fast_trips_high_above_the_deck_but_not_in_the_last_centimetres():
    ticks = int(CFG.descent_hold_s / 0.01) + 2
    assert "sinking" in run([view(0.01 * k, v_down=3.0, height=1.0) for k in range(ticks)]).tripped
    assert run([view(0.01 * k, v_down=3.0, height=0.2) for k in range(ticks)]).tripped == ""
    assert run([view(0.01 * k, v_down=-3.0, height=1.0) for k in range(ticks)]).tripped == "", (
        "climbing is fine"
    )


def test_the_tracking_error_guard_applies_only_while_tracking_the_deck():
    ticks = int(CFG.tracking_hold_s / 0.01) + 2
    assert "tracking error" in run([view(0.01 * k, err=4.0) for k in range(ticks)]).tripped
    assert run([view(0.01 * k, err=4.0, tracking=False) for k in range(ticks)]).tripped == "", (
        "searching on GPS"
    )


def test_once_tripped_it_stays_tripped_and_disabled_guards_never_trip():
    ticks = int(CFG.tilt_hold_s / 0.01) + 2
    st = run([view(0.01 * k, tilt_deg=70.0) for k in range(ticks)])
    assert guards_step(CFG, st, view(10.0)) is st
    off = GuardConfig(enabled=False)
    assert run([view(0.01 * k, tilt_deg=89.0, v_down=9.0, err=99.0) for k in range(200)], off).tripped == ""
