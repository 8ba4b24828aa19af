"""A real PX4 client, MAVSDK-Python (C library via ctypes), flies the SITL as it would fly PX4.

The SITL runs as ``python -m sitl`` (real time) on ephemeral ports; MAVSDK listens on a free
UDP port that the mission's ``[link] offboard_port`` points at.  Every wait is bounded by the
wall clock.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from mavsdk import Autopilot, ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import AttitudeRate, Offboard
from mavsdk.plugins.telemetry import FixType, FlightMode, LandedState, Telemetry

pytestmark = pytest.mark.timeout(90)
REPO = Path(__file__).resolve().parents[2]


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def until(pred: Callable[[], bool], timeout_s: float, what: str, period_s: float = 0.05) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(period_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def stream(off: Offboard, seconds: float, thrust: float) -> None:
    """Our own 20 Hz stream on top of MAVSDK's (as an application does)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        off.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, thrust))
        time.sleep(0.05)


def test_mavsdk_discovers_px4_reads_telemetry_and_flies_offboard_rates(tmp_path: Path) -> None:
    port = free_udp_port()
    mission = tmp_path / "m.toml"
    text = (REPO / "missions" / "paper.toml").read_text()
    text = text.replace("offboard_port = 14540", f"offboard_port = {port}\noffboard_bind_port = 0")
    text = text.replace("gcs_port = 14550", f"gcs_port = {free_udp_port()}\ngcs_bind_port = 0")
    mission.write_text(text)
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl", str(mission), "--no-camera", "--out", str(tmp_path / "run")],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0
        until(lambda: any(s.get_system_id() == 1 for s in sdk.get_systems()), 20.0, "the autopilot")
        system = next(s for s in sdk.get_systems() if s.get_system_id() == 1)
        assert system.autopilot_type() == Autopilot.PX4
        tel, act, off = Telemetry(system), Action(system), Offboard(system)

        until(lambda: tel.gps_info().fix_type == FixType.FIX_3D, 5.0, "GPS info")
        until(lambda: tel.home().latitude_deg != 0.0, 5.0, "HOME_POSITION")
        until(lambda: tel.battery().remaining_percent > 50.0, 5.0, "battery")
        assert tel.gps_info().num_satellites >= 6
        assert tel.flight_mode() == FlightMode.HOLD and not tel.armed()
        assert tel.landed_state() == LandedState.ON_GROUND and not tel.in_air()
        e = tel.attitude_euler()
        assert abs(e.roll_deg) < 1.0 and abs(e.pitch_deg) < 1.0
        q = tel.attitude_quaternion()
        assert abs(q.w) > 0.99
        pos = tel.position()
        assert pos.latitude_deg == pytest.approx(47.3977, abs=1e-3) and abs(pos.relative_altitude_m) < 0.3
        assert abs(tel.velocity_ned().down_m_s) < 0.2
        assert abs(tel.position_velocity_ned().position.down_m) < 0.3
        until(tel.health_all_ok, 5.0, "is_armable (PREARM_CHECK)")

        act.arm()
        until(tel.armed, 3.0, "armed")
        off.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.5))
        stream(off, 1.2, 0.5)  # ~1 s of setpoints before OFFBOARD, as PX4 requires
        off.start()
        until(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 3.0, "OFFBOARD in the heartbeat")
        z0 = tel.position().relative_altitude_m
        end = time.monotonic() + 6.0
        while tel.position().relative_altitude_m - z0 < 1.5 and time.monotonic() < end:
            stream(off, 0.1, 0.65)
        assert tel.position().relative_altitude_m - z0 >= 1.0, (
            "climbed at least 1 m on attitude-rate setpoints"
        )
        until(lambda: tel.landed_state() == LandedState.IN_AIR and tel.in_air(), 2.0, "in air")
        stream(off, 0.3, 0.5)
        off.stop()  # MAVSDK sends DO_SET_MODE Hold
        until(lambda: tel.flight_mode() == FlightMode.HOLD, 3.0, "Hold after stopping offboard")
        assert tel.armed()
        act.land()
        until(lambda: tel.flight_mode() == FlightMode.LAND, 3.0, "LAND")
        until(lambda: not tel.armed(), 20.0, "auto-disarm after landing")
        assert tel.landed_state() == LandedState.ON_GROUND
    finally:
        sdk.destroy()
        proc.send_signal(signal.SIGTERM)
        try:
            code = proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)
            code = None
    assert code == 0, proc.stderr.read().decode()
    events = (tmp_path / "run" / "events.jsonl").read_text()
    assert '"mode":"OFFBOARD"' in events and '"kind":"TOUCHDOWN"' in events and '"reason":"landing"' in events
