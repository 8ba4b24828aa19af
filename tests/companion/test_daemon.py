"""The companion daemon as a process against the SITL as a process (real time, real UDP on 127.0.0.1).

A third party, pymavlink's mavutil listening on the SITL's GCS link, is the judge of what the
autopilot does: the vehicle's own HEARTBEAT shows its mode.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from missions.runner import free_udp_ports

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "missions" / "paper.toml"

pytestmark = pytest.mark.timeout(120)


def stop(proc: subprocess.Popen | None) -> None:
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


class Rig:
    """A real-time SITL, a companion, and a pymavlink observer on the GCS link."""

    def __init__(self, tmp: Path, sitl_mission: Path = PAPER, companion_mission: Path = PAPER) -> None:
        off, gcs, boff, bgcs = free_udp_ports(4)
        self.gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs}", source_system=255, dialect="common")
        self.sitl = subprocess.Popen(
            [sys.executable, "-m", "sitl", str(sitl_mission), "--no-camera", "--offboard-port", str(off),
             "--gcs-port", str(gcs), "--bind-offboard-port", str(boff), "--bind-gcs-port", str(bgcs)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        self.companion = subprocess.Popen(
            [sys.executable, "-m", "companion", "--connect", f"udpin:127.0.0.1:{off}", "--mission", str(companion_mission),
             "--log", str(tmp / "flight.tlog")],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip

    def wait_mode(self, mode: str, timeout_s: float) -> bool:
        """True once the autopilot's heartbeat shows ``mode`` (pymavlink's PX4 name)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            hb = self.gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            from_autopilot = hb is not None and (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
            if from_autopilot and mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode) == mode:
                return True
        return False

    def close(self) -> None:
        stop(self.companion)
        stop(self.sitl)
        self.gcs.close()


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    try:
        yield r
    finally:
        r.close()


def test_sigterm_leaves_the_flying_vehicle_in_hold(rig):
    assert rig.wait_mode("OFFBOARD", 40.0), "the companion takes the vehicle into OFFBOARD"
    rig.companion.terminate()
    assert rig.companion.wait(timeout=10) == 0
    assert rig.wait_mode("LOITER", 5.0), "after SIGTERM the autopilot is in Hold"
    out = rig.companion.stdout.read()
    assert "asking the autopilot for Hold" in out


def test_loss_of_the_autopilot_link_stops_the_companion_cleanly(rig):
    assert rig.wait_mode("TAKEOFF", 30.0)
    rig.sitl.terminate()
    rig.sitl.wait(timeout=10)
    assert rig.companion.wait(timeout=15) == 3
    assert "autopilot link lost" in rig.companion.stdout.read()


def test_a_missing_mission_file_is_named(tmp_path):
    p = subprocess.run(
        [sys.executable, "-m", "companion", "--mission", str(tmp_path / "nope.toml")],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert p.returncode == 2
    assert "nope.toml: mission file not found" in p.stderr


def test_an_unknown_companion_key_is_refused_with_file_and_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[companion]\nsearch_altitude = 3.0\n")
    p = subprocess.run(
        [sys.executable, "-m", "companion", "--mission", str(bad)], capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 2
    assert "bad.toml: [companion] search_altitude: unknown key" in p.stderr


KEY = "42" * 32


def signed_mission(tmp: Path, sitl_key: str, companion_key: str | None) -> tuple[Path, Path]:
    text = PAPER.read_text()
    sitl = tmp / "sitl.toml"
    signed, n = re.subn(r"(?m)^\[link\][^\n]*\n", f'[link]\nsigning_key_hex = "{sitl_key}"\n', text, count=1)
    assert n == 1, "paper.toml has a [link] table"
    sitl.write_text(signed)
    comp = tmp / "companion.toml"
    comp.write_text(
        text + (f'\n[companion.link]\nsigning_key_hex = "{companion_key}"\n' if companion_key else "")
    )
    return sitl, comp


def test_with_mavlink2_signing_on_both_sides_the_companion_flies(tmp_path):
    sitl, comp = signed_mission(tmp_path, KEY, KEY)
    r = Rig(tmp_path, sitl, comp)
    try:
        assert r.wait_mode("OFFBOARD", 40.0)
    finally:
        r.close()


def test_an_unsigned_companion_is_refused_by_a_signing_autopilot(tmp_path):
    sitl, comp = signed_mission(tmp_path, KEY, None)
    r = Rig(tmp_path, sitl, comp)
    try:
        deadline = time.monotonic() + 8.0
        while time.monotonic() < deadline:
            hb = r.gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is not None and hb.get_srcSystem() == 1:
                assert not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, "unsigned arm refused"
    finally:
        r.close()


def test_a_bad_signing_key_is_refused_with_its_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[companion.link]\nsigning_key_hex = "abc"\n')
    p = subprocess.run(
        [sys.executable, "-m", "companion", "--mission", str(bad)], capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 2 and "[companion.link]" in p.stderr and "64 hex digits" in p.stderr
