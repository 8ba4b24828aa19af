"""Tick perf counters (``[sitl] perf_counters``, sitl/perf.py): each phase of a tick timed on the
main thread's CPU clock, reported per tick in the STOP event."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest

from missionfile import MissionFileError, loads
from sitl.app import SitlApp
from sitl.autopilot_config import LinkConfig, ShellConfig, SitlConfig, load_shell
from sitl.perf import NO_PERF, TickPerf
from tests.sitl.test_protocol_udp import Client

PHASES = [
    "estimate and autopilot",
    "telemetry and participants",
    "truth row",
    "receive",
    "control and physics",
]


def test_each_lap_is_charged_to_the_phase_that_ends_there():
    times = iter([10.0, 10.000_003, 10.000_010, 20.0, 20.000_001, 20.000_004])  # s, two ticks
    perf = TickPerf(lambda: next(times))
    for _ in range(2):
        perf.start()
        perf.lap("a")
        perf.lap("b")
        perf.end_tick()
    assert perf.ticks == 2
    assert perf.per_tick_us() == {"a": 2.0, "b": 5.0, "total": 7.0}  # (3 + 1) / 2, (7 + 3) / 2
    assert perf.describe() == "perf: 2 ticks, main-thread CPU per tick: a 2 us, b 5 us, total 7 us"


def test_perf_counters_are_a_sitl_key_off_by_default():
    assert load_shell(None).sitl.perf_counters is False
    assert load_shell(loads("[sitl]\nperf_counters = true", "p.toml")).sitl.perf_counters is True
    with pytest.raises(MissionFileError) as info:
        load_shell(loads('[sitl]\nperf_counters = "yes"', "p.toml"))
    assert str(info.value).startswith("p.toml: [sitl] perf_counters")


@pytest.mark.timeout(60)
def test_a_sitl_reports_the_cpu_of_each_phase_of_its_ticks_when_asked(tmp_path: Path) -> None:
    client = Client()  # receives the telemetry; a SITL with nobody answering runs its real-time ticks
    shell = ShellConfig(
        link=LinkConfig(offboard_port=client.port, gcs_enabled=False, offboard_bind_port=0),
        sitl=SitlConfig(duration_s=0.3, perf_counters=True),
    )
    app = SitlApp(None, lockstep=False, shell=shell, out_dir=tmp_path)
    sitl = threading.Thread(target=app.run, daemon=True)
    try:
        sitl.start()
        sitl.join(timeout=30)
        assert not sitl.is_alive()
    finally:
        app.stop()
        sitl.join(timeout=5)
        app.close()
        client.close()
    stop = json.loads((tmp_path / "events.jsonl").read_text().splitlines()[-1])
    assert stop["kind"] == "STOP" and stop["perf_ticks"] == 30
    per = stop["perf_us_per_tick"]
    assert list(per) == [*PHASES, "total"]
    assert all(us >= 0.0 for us in per.values()) and per["total"] > 0.0
    assert abs(sum(per[p] for p in PHASES) - per["total"]) <= 0.1 * len(PHASES)  # each rounded to 0.1
    default = SitlApp(None, lockstep=False, shell=ShellConfig(link=shell.link))
    try:
        assert default.perf is NO_PERF  # off unless asked: no clock reads in the tick
    finally:
        default.close()
