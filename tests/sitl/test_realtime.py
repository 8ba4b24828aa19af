"""Real time however late the SITL runs (issue 9.1): it reads its links on every tick.

The SITL's monotonic clock is injected: it jumps 0.3 s ahead every 0.5 s of real time, as a
process descheduled under load sees it, while the client (its own thread, on the real clock)
answers every ATTITUDE at once with a setpoint of its own.
"""

from __future__ import annotations

import csv
import io
import json
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl.app import SitlApp
from sitl.autopilot_config import LinkConfig, ShellConfig, SitlConfig
from tests.sitl.test_protocol_udp import Client

pytestmark = pytest.mark.timeout(60)


class StallingClock:
    """time.monotonic() plus ``stall_s`` more after every ``every_s`` of real time."""

    def __init__(self, every_s: float = 0.5, stall_s: float = 0.3) -> None:
        self.t0 = time.monotonic()
        self.every_s = every_s
        self.stall_s = stall_s

    def __call__(self) -> float:
        real = time.monotonic() - self.t0
        return self.t0 + real + self.stall_s * int(real / self.every_s)


def thrust_of(k_ms: int) -> float:
    """A setpoint of its own for every tick (below hover: the vehicle stays on the ground)."""
    return 0.30 + 0.001 * ((k_ms // 10) % 100)


def answer_every_attitude(off: Client, done: threading.Event) -> None:
    armed = offboard = False
    while not done.is_set():
        for m in off.recv(0.1):
            if m.get_type() != "ATTITUDE" or m.get_srcSystem() != 1:
                continue
            k = m.time_boot_ms
            if k >= 300 and not armed:
                armed = True
                off.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            if k >= 1500 and not offboard:
                offboard = True
                off.set_mode("OFFBOARD")
            off.setpoint(thrust_of(k), time_boot_ms=k)


def test_a_late_sitl_applies_every_setpoint_and_counts_its_lateness(tmp_path: Path) -> None:
    off = Client()
    shell = ShellConfig(
        link=LinkConfig(offboard_port=off.port, gcs_enabled=False, offboard_bind_port=0),
        sitl=SitlConfig(duration_s=5.0),
    )
    clock = StallingClock()
    app = SitlApp(None, lockstep=False, shell=shell, out_dir=tmp_path, monotonic=clock)
    done = threading.Event()
    sitl = threading.Thread(target=app.run, daemon=True)
    client = threading.Thread(target=answer_every_attitude, args=(off, done), daemon=True)
    try:
        sitl.start()
        off.connect()
        client.start()
        sitl.join(timeout=30)
        assert not sitl.is_alive()
    finally:
        done.set()
        app.stop()
        sitl.join(timeout=5)
        client.join(timeout=5)
        app.close()
        off.close()
    rows = list(csv.DictReader(io.StringIO((tmp_path / "truth.csv").read_text())))
    thrust_max_n = app.control.world.params.thrust_max_n
    # row j holds the thrust flown over tick j - 1: the setpoint of tick k, so its lag is j - k
    lags = []
    for r in rows:
        if r["mode"] != "OFFBOARD" or r["armed"] != "1":
            continue
        m = round((float(r["thrust_cmd_n"]) / thrust_max_n - 0.30) / 0.001)
        j = round(float(r["t_s"]) * 100)
        lags.append((j - m) % 100)
    assert len(lags) > 150, "in OFFBOARD for most of the run"
    lags.sort()
    # every tick flies the setpoint that came on it or just before, never one command for a stall
    # (0.3 s = 30 ticks); the tail allows for the client's own thread being slow on a loaded machine
    assert lags[len(lags) // 2] <= 2 and lags[int(0.9 * len(lags))] <= 5, lags
    stop = json.loads((tmp_path / "events.jsonl").read_text().splitlines()[-1])
    assert stop["kind"] == "STOP"
    assert stop["late_ticks"] >= 6 and stop["realtime_resyncs"] >= 6
    assert stop["max_lateness_s"] >= 0.28, "at least the 0.3 s stall"
