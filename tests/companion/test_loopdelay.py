"""The loop delay in flight (G6)/(G7) and the gain governor (G8) (docs/GAINS.md "The loop delay in
flight"), against analytic cases: probes answered after a known delay, a step, outliers, loss."""

from __future__ import annotations

import itertools

import pytest

from companion import loopdelay as ld

CFG = ld.LoopDelayConfig()  # 20 Hz probes, window 7, band 15 ms, 5 s fall hold, 0.25 s/s slew
TICK_S = 0.01


def fly_probes(delay_of, t_end_s: float, cfg: ld.LoopDelayConfig = CFG, est: ld.DelayEstimator | None = None):
    """Probes every tick they are due over [0, t_end_s); the answer to a probe sent at t comes
    back at t + delay_of(t) (None: lost), stamped tc1 = t + delay_of(t). Yields (t, estimate)."""
    est = est or ld.DelayEstimator()
    answers: list[tuple[float, int, int]] = []  # (arrival, ts1, tc1)
    out = []
    for k in range(round(t_end_s / TICK_S)):
        t = k * TICK_S
        for a in [a for a in answers if a[0] <= t + 1e-9]:
            est = ld.answered(est, a[1], a[2])
            answers.remove(a)
        if ld.probe_due(cfg, est, t):
            ns = round(t * 1e9)
            est = ld.sent(cfg, est, t, ns)
            d = delay_of(t)
            if d is not None:
                answers.append((t + d, ns, round((t + d) * 1e9)))
        out.append((t, ld.loop_delay_s(cfg, est, t)))
    return out, est


def test_a_constant_delay_is_measured_exactly():
    out, _ = fly_probes(lambda t: 0.2, 3.0)
    assert out[-1][1] == pytest.approx(0.2)
    assert all(d is None for t, d in out if t < 0.2), "nothing is known before the first answer"


def test_the_equivalent_latency_reads_the_loop_delay_as_the_start_up_rule_does():
    # (G7): D = 2 L + half a tick
    assert ld.equivalent_latency_s(2 * 0.1 + 0.005, 100.0) == pytest.approx(0.1)
    assert ld.equivalent_latency_s(0.0, 100.0) == 0.0


def test_a_step_up_is_seen_from_the_overdue_probes_before_their_answers_return():
    # the loop delay steps from 10 ms to 510 ms at 2 s; the first late answer is back at 2.51 s
    out, _ = fly_probes(lambda t: 0.01 if t < 2.0 else 0.51, 4.0)
    # the median of 7 is the 4th overdue probe's age once 4 are overdue (sent 2.00..2.15 s):
    # it passes 0.1 s once that probe is 0.1 s old
    t_up = next(t for t, d in out if t > 2.0 and d is not None and d > 0.1)
    assert t_up == pytest.approx(2.15 + 0.1, abs=TICK_S + 1e-9)
    assert dict(out)[3.99] == pytest.approx(0.51)


def test_lone_outliers_late_or_lost_do_not_move_the_median():
    spikes = {round(1.0 / 0.05), round(1.5 / 0.05)}  # two probes 1 s late, one lost

    def delay(t):
        i = round(t / 0.05)
        if i == round(2.0 / 0.05):
            return None
        return 0.9 if i in spikes else 0.05

    out, _ = fly_probes(delay, 3.0)
    assert all(d == pytest.approx(0.05) for t, d in out if t > 0.1)


def test_scattered_loss_is_not_read_as_delay():
    # every third probe lost (33 %): each lost one is followed by an answered one
    out, _ = fly_probes(lambda t: None if round(t / 0.05) % 3 == 0 else 0.04, 5.0)
    assert all(d == pytest.approx(0.04) for t, d in out if t > 0.2)


def test_a_lost_probe_is_dropped_after_its_time_out():
    out, est = fly_probes(lambda t: None if t < 0.001 else 0.03, 2.0)
    assert all(p.sent_ns != 0 for p in est.probes), "the probe at t = 0 was never answered"
    assert out[-1][1] == pytest.approx(0.03)


def test_answers_to_no_probe_of_ours_change_nothing():
    est = ld.sent(CFG, ld.DelayEstimator(), 1.0, 1_000_000_000)
    assert ld.answered(est, 123, 456) == est
    once = ld.answered(est, 1_000_000_000, 1_100_000_000)
    assert ld.answered(once, 1_000_000_000, 1_900_000_000) == once, "a repeated answer is ignored"
    assert ld.loop_delay_s(CFG, once, 1.2) == pytest.approx(0.1)


def run_governor(latency_of, t_end_s: float, start_s: float = 0.0, floor_s: float = 0.0, cfg=CFG):
    g = ld.start(start_s, floor_s, 0.0)
    log = []
    for k in range(1, round(t_end_s / TICK_S) + 1):
        t = k * TICK_S
        g, why = ld.govern(cfg, g, t, latency_of(t))
        log.append((t, g, why))
    return log


def test_within_the_band_the_schedule_never_moves():
    log = run_governor(lambda t: 0.01 * ((t * 7) % 1.0), 20.0)  # 0..10 ms of noise around 0
    assert all(g.scheduled_s == 0.0 and why is None for _, g, why in log)


def test_a_rise_beyond_the_band_reschedules_at_once_and_slews_without_a_step():
    log = run_governor(lambda t: 0.0 if t < 1.0 else 0.1, 3.0)
    whys = [(t, why) for t, _, why in log if why]
    assert len(whys) == 1 and whys[0][0] == pytest.approx(1.0) and "up" in whys[0][1]
    sched = [g.scheduled_s for _, g, _ in log]
    steps = [b - a for a, b in itertools.pairwise(sched)]
    assert max(steps) == pytest.approx(CFG.slew_s_per_s * TICK_S)  # 2.5 ms of latency per tick
    t_done = next(t for t, g, _ in log if g.scheduled_s == 0.1)
    assert t_done == pytest.approx(1.0 + 0.1 / CFG.slew_s_per_s, abs=TICK_S + 1e-9)


def test_a_fall_waits_for_the_hold_and_goes_to_the_worst_latency_seen_meanwhile():
    def lat(t):
        return 0.1 if t < 1.0 else (0.04 if 3.0 <= t < 3.5 else 0.02)

    log = run_governor(lat, 10.0, start_s=0.1)
    whys = [(t, why) for t, _, why in log if why]
    assert len(whys) == 1
    t_fall, why = whys[0]
    assert t_fall == pytest.approx(1.0 + CFG.fall_hold_s) and "down" in why
    g = log[-1][1]
    assert g.target_s == pytest.approx(0.04) and g.scheduled_s == pytest.approx(0.04)


def test_a_rise_inside_the_hold_restarts_it():
    log = run_governor(lambda t: 0.1 if t < 1.0 or 3.0 <= t < 3.1 else 0.0, 8.05, start_s=0.1)
    assert all(why is None for _, _, why in log), "back inside the band at 3 s: the hold starts again"
    assert log[-1][1].target_s == 0.1
    t_end = 8.1 + 0.1 / CFG.slew_s_per_s + 0.05  # the hold ends at 8.1 s, then the slew
    log = run_governor(lambda t: 0.1 if t < 1.0 or 3.0 <= t < 3.1 else 0.0, t_end, start_s=0.1)
    assert log[-1][1].target_s == 0.0 and log[-1][1].scheduled_s == pytest.approx(0.0)


def test_the_schedule_stays_between_the_configured_floor_and_its_ceiling():
    log = run_governor(lambda t: 0.0, 10.0, start_s=0.05, floor_s=0.05)
    assert all(g.target_s == 0.05 and why is None for _, g, why in log)
    log = run_governor(lambda t: 3.0, 3.0)
    assert log[-1][1].target_s == CFG.max_latency_s


def test_no_estimate_keeps_the_schedule_and_finishes_the_slew():
    g = ld.replace(ld.start(0.0, 0.0, 0.0), target_s=0.1)
    g, why = ld.govern(CFG, g, 0.1, None)
    assert why is None and g.scheduled_s == pytest.approx(0.1 * CFG.slew_s_per_s)


@pytest.mark.parametrize(
    "kw",
    [
        {"probe_period_s": 0.0},
        {"window": 0},
        {"band_s": -0.01},
        {"fall_hold_s": -1.0},
        {"slew_s_per_s": 0.0},
        {"probe_timeout_s": 0.04},
        {"max_latency_s": -1.0},
    ],
)
def test_unusable_settings_are_refused_by_name(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        ld.LoopDelayConfig(**kw)


GUARD = ld.LoopDelayConfig(guard_swings=4)  # 4 swings beyond +-1.5 rad/s within 3 s


def swing_run(rate_of, t_end_s: float, cfg: ld.LoopDelayConfig = GUARD) -> list[float]:
    det, said = ld.SwingDetector(), []
    for k in range(round(t_end_s / TICK_S)):
        t = k * TICK_S
        det, hit = ld.swings(cfg, det, t, (rate_of(t), 0.1))
        if hit:
            said.append(t)
    return said


def test_the_guard_sees_a_rate_command_swinging_at_full_amplitude():
    import math

    # 0.8 Hz (the crossover of k3 = 4.66 at 5 deg of margin) at 3 rad/s: a swing every 0.625 s
    said = swing_run(lambda t: 3.0 * math.sin(2 * math.pi * 0.8 * t), 10.0)
    assert said, "an oscillation at the stability limit is seen"
    first = said[0]
    # the 4th swing: 4 half periods after the command first passed the threshold (0.1 s)
    assert first == pytest.approx(0.104 + 4 * 0.625, abs=0.02)
    assert len(said) >= 2, "the history clears: the next call needs 4 fresh swings"


def test_the_guard_ignores_noise_below_the_threshold_and_a_single_manoeuvre():
    import math

    assert swing_run(lambda t: 1.4 * math.sin(2 * math.pi * 0.8 * t), 10.0) == []
    assert swing_run(lambda t: 3.0 if 1.0 < t < 1.5 else (-3.0 if 1.5 <= t < 2.0 else 0.0), 10.0) == []
    assert swing_run(lambda t: 3.0 * math.sin(2 * math.pi * 0.1 * t), 30.0) == [], (
        "slow: one swing in 3 s at most"
    )
    assert swing_run(lambda t: 3.0 * math.sin(2 * math.pi * 0.8 * t), 10.0, CFG) == [], "off by default"


def test_an_oscillation_raises_the_schedule_for_good():
    g = ld.start(0.0, 0.0, 0.0)
    g, why = ld.oscillation(GUARD, g)
    assert g.target_s == GUARD.guard_step_s and g.floor_s == GUARD.guard_step_s and "oscillate" in why
    log = run_governor(lambda t: 0.0, 10.0)  # a direct link measured: the fall of (G8) ...
    g2 = g
    for t, _, _ in log:
        g2, _ = ld.govern(GUARD, g2, t, 0.0)
    assert g2.target_s == GUARD.guard_step_s  # ... stops at the guard's floor
