"""The core's shell around the loop-delay governor (companion/loopdelay.py, docs/GAINS.md "The loop
delay in flight"), through real pymavlink frames:

* a TIMESYNC request stamped with the sample goes out with the setpoint that answers it, every
  ``probe_period_s`` of autopilot time;
* the autopilot's answers (tc1 = its time when it handled the request) give the loop delay (G6);
* once flying, a delay beyond the band re-schedules the gains (G2)-(G5), slewed, said once as a
  transition; within the band nothing changes; ``enabled = false`` sends no probe.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion import loopdelay as ld
from companion.core import CompanionConfig, CompanionCore, load_companion_config
from companion.innerloop import scheduled_homing
from missionfile import MissionFileError, loads
from tests.companion.test_core_setpoints import answer_commands, attitude, flying_core, heartbeat, wire

pytestmark = pytest.mark.timeout(60)


def timesync_answer(ts1_ns: int, tc1_ns: int):
    return wire(mavlink.MAVLink_timesync_message(tc1_ns, ts1_ns))


def fly(core: CompanionCore, t_ms: int, n: int, delay_ms_of) -> tuple[int, list]:
    """n ticks; each probe is answered as an autopilot whose loop delay is delay_ms_of(t_ms) would:
    handled at ts1 + D, the answer delivered before the first sample stamped at or after that."""
    pending: list[tuple[int, int]] = []
    log = []
    for _ in range(n):
        for ts1, tc1 in [p for p in pending if p[1] <= t_ms * 1_000_000]:
            core.handle(timesync_answer(ts1, tc1))
            pending.remove((ts1, tc1))
        out = core.handle(attitude(t_ms))
        answer_commands(core, out, t_ms)
        for m in out:
            if m.get_type() == "TIMESYNC":
                pending.append((m.ts1, m.ts1 + delay_ms_of(t_ms) * 1_000_000))
        log.append((t_ms, out, core.flight_cfg))
        t_ms += 10
    return t_ms, log


def test_a_probe_stamped_with_the_sample_rides_with_its_setpoint_every_50_ms():
    core = CompanionCore(CompanionConfig())
    core.handle(heartbeat())
    probes = []
    for k in range(1, 21):
        out = core.handle(attitude(10 * k))
        kinds = [m.get_type() for m in out]
        if "TIMESYNC" in kinds:
            ts = out[kinds.index("TIMESYNC")]
            assert kinds.index("TIMESYNC") == len(out) - 2, "just before the setpoint"
            assert ts.tc1 == 0 and ts.ts1 == 10 * k * 1_000_000
            probes.append(10 * k)
    assert probes == [10, 60, 110, 160]


def test_answers_give_the_loop_delay_and_requests_from_the_autopilot_are_not_answers():
    core = CompanionCore(CompanionConfig())
    core.handle(heartbeat())
    core.handle(attitude(10))
    core.handle(wire(mavlink.MAVLink_timesync_message(0, 10_000_000)))  # a request, not an answer
    assert ld.loop_delay_s(core.cfg.loop_delay, core.delay, 0.02) is None
    core.handle(timesync_answer(10_000_000, 140_000_000))
    core.handle(attitude(150))
    assert ld.loop_delay_s(core.cfg.loop_delay, core.delay, 0.15) == pytest.approx(0.13)


def test_a_delay_inside_the_band_never_touches_the_start_up_gains():
    core, t_ms = flying_core(0.5)
    start = core.flight_cfg
    _, log = fly(core, t_ms, 300, lambda t: 10)  # D = 10 ms: L = 2.5 ms (G7)
    assert all(cfg is start for _, _, cfg in log)
    assert not [line for line in core.transitions if "loop delay" in line]


def test_a_delay_step_reschedules_the_gains_slewed_down_to_the_gain_rule():
    core, t_ms = flying_core(0.5)
    t0 = t_ms
    t_ms, log = fly(core, t_ms, 400, lambda t: 10 if t < t0 + 1000 else 205)  # L 0 -> 0.1 s
    said = [line for line in core.transitions if "loop delay up" in line]
    assert said, "the re-schedule is logged"
    g = core.governor
    assert g is not None and g.target_s == pytest.approx(0.1, abs=core.cfg.loop_delay.band_s)
    loop, homing = core.cfg.flight.inner_loop, core.cfg.flight.homing
    assert core.flight_cfg.homing.k3_1_s == pytest.approx(scheduled_homing(homing, loop, g.target_s).k3_1_s)
    assert core.flight_cfg.supervisor.contact_lead_s == pytest.approx(2 * g.target_s)
    k3 = [cfg.homing.k3_1_s for _, _, cfg in log]
    t_first = next(t for (t, _, _), a, b in zip(log[1:], k3, k3[1:], strict=False) if b != a)
    assert t0 + 1000 < t_first < t0 + 1300, "within 0.3 s of the step"
    # (G8): the latency moves 2.5 ms a tick at most, T_rp (G1) 5 ms of its 118 ms: k3 by 4 % a tick
    assert max(abs(b - a) / a for a, b in itertools.pairwise(k3)) < 0.045
    assert k3[-1] < 0.5 * k3[0]


def test_disabled_there_is_no_probe_and_no_reschedule():
    cfg = CompanionConfig(loop_delay=ld.LoopDelayConfig(enabled=False))
    core, t_ms = flying_core(0.5, cfg)
    start = core.flight_cfg
    _, log = fly(core, t_ms, 200, lambda t: 205)
    assert not any(m.get_type() == "TIMESYNC" for _, out, _ in log for m in out)
    assert all(c is start for _, _, c in log) and core.governor is None


def test_the_loop_delay_table_is_bound_and_bad_values_name_the_file_and_key():
    cfg = load_companion_config(loads("[companion.loop_delay]\nband_s = 0.03\n", "m.toml"))
    assert cfg.loop_delay == replace(ld.LoopDelayConfig(), band_s=0.03)
    with pytest.raises(MissionFileError, match=r"m\.toml: \[companion\.loop_delay\].*window"):
        load_companion_config(loads("[companion.loop_delay]\nwindow = 0\n", "m.toml"))
    with pytest.raises(MissionFileError, match=r"m\.toml: \[companion\.loop_delay\] band"):
        load_companion_config(loads("[companion.loop_delay]\nband = 0.03\n", "m.toml"))
