"""A real PX4 client, MAVSDK (the native C++ library through its Python binding), flies the SITL
as it flies PX4.

The SITL runs as ``python -m sitl`` (real time) on ephemeral ports; MAVSDK listens on a free UDP
port that the mission's ``[link] offboard_port`` points at.  Every wait is bounded by the wall
clock, and the SITL process is stopped by its PID in a ``finally``.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any, TypeVar

import pytest
from mavsdk import Autopilot, ComponentType, Configuration, Mavsdk
from mavsdk.asyncio import ComponentType as AsyncComponentType
from mavsdk.asyncio import Configuration as AsyncConfiguration
from mavsdk.asyncio import Mavsdk as AsyncMavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import AttitudeRate, OffboardAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FixType, FlightMode, LandedState, Telemetry

pytestmark = pytest.mark.timeout(120)
REPO = Path(__file__).resolve().parents[2]
T = TypeVar("T")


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


def start_sitl(tmp_path: Path) -> tuple[subprocess.Popen, int]:
    """``python -m sitl`` on the paper mission, its offboard link sent to a free port."""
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
    return proc, port


def stop_sitl(proc: subprocess.Popen) -> int | None:
    """SIGTERM by PID, SIGKILL if it does not stop within 10 s; the exit code (None if killed)."""
    proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)
        return None


def events(tmp_path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]


def test_mavsdk_discovers_px4_and_reads_its_telemetry(tmp_path: Path) -> None:
    proc, port = start_sitl(tmp_path)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0
        until(lambda: any(s.get_system_id() == 1 for s in sdk.get_systems()), 20.0, "the autopilot")
        system = next(s for s in sdk.get_systems() if s.get_system_id() == 1)
        assert system.autopilot_type() == Autopilot.PX4
        tel = Telemetry(system)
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
    finally:
        sdk.destroy()
        code = stop_sitl(proc)
    assert code == 0, proc.stderr.read().decode()


# ------------------------------------------------------------------ the documented example
async def bounded(what: str, timeout_s: float, aw: Any) -> Any:
    """Await ``aw`` at most ``timeout_s`` of wall time."""
    try:
        return await asyncio.wait_for(aw, timeout_s)
    except TimeoutError:
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}") from None


async def first(stream: AsyncIterator[T], pred: Callable[[T], bool]) -> T:
    async for value in stream:
        if pred(value):
            return value
    raise AssertionError("stream ended")


async def example_flight(port: int) -> dict[str, Any]:
    """MAVSDK-Python's documented offboard example sequence (examples/offboard_attitude.py and
    offboard_velocity_body.py: connect, wait for the connection and the global position
    estimate, arm, set the initial setpoint, start offboard, fly setpoints for a few seconds,
    stop offboard), flown with attitude rates from Hold after a take-off, then landed."""
    seen: dict[str, Any] = {}
    sdk = AsyncMavsdk(AsyncConfiguration.create_with_component_type(AsyncComponentType.GROUND_STATION))
    try:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")

        async def autopilot():
            while True:  # the platform (2/1) is on this link too: the drone is system 1
                for s in await sdk.get_systems():
                    if await s.get_system_id() == 1:
                        return s
                await asyncio.sleep(0.1)

        drone = await bounded("the autopilot", 20.0, autopilot())
        tel, action, offboard = TelemetryAsync(drone), ActionAsync(drone), OffboardAsync(drone)

        # "Waiting for drone to connect..." (the binding's subscription reports changes only)
        async def connected():
            while not await drone.is_connected():
                await asyncio.sleep(0.1)

        await bounded("connection", 10.0, connected())
        # "Waiting for drone to have a global position estimate..."
        await bounded(
            "global position estimate",
            10.0,
            first(tel.subscribe_health(), lambda h: h.is_global_position_ok and h.is_home_position_ok),
        )
        # "-- Arming", then take off and hold
        await bounded("arm", 5.0, action.arm())
        await bounded("takeoff", 5.0, action.takeoff())
        await bounded("in air", 20.0, first(tel.subscribe_in_air(), bool))
        await bounded(
            "Hold after the take-off", 25.0, first(tel.subscribe_flight_mode(), lambda m: m.name == "HOLD")
        )
        # PX4 hands over to Hold within NAV_MC_ALT_RAD of the target, still climbing: let Hold finish
        await bounded(
            "climb settled", 15.0, first(tel.subscribe_velocity_ned(), lambda v: abs(v.down_m_s) < 0.1)
        )
        seen["alt_hold_m"] = (await tel.position()).relative_altitude_m
        yaw0_deg = (await tel.attitude_euler()).yaw_deg

        # "-- Setting initial setpoint", "-- Starting offboard": one setpoint, then start() at once
        await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.5))
        await bounded("offboard start", 5.0, offboard.start())
        mode = await bounded(
            "OFFBOARD in the heartbeat",
            3.0,
            first(tel.subscribe_flight_mode(), lambda m: m.name == "OFFBOARD"),
        )
        seen["offboard_mode"] = mode.name

        # "-- Turn clock-wise": a few seconds of yaw rate at hover thrust (MAVSDK streams at 20 Hz)
        await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 30.0, 0.5))
        await asyncio.sleep(3.0)
        seen["yaw_turned_deg"] = ((await tel.attitude_euler()).yaw_deg - yaw0_deg) % 360.0
        seen["mode_after_rates"] = (await tel.flight_mode()).name
        await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.5))
        await asyncio.sleep(1.0)
        seen["alt_after_rates_m"] = (await tel.position()).relative_altitude_m

        # "-- Stopping offboard": MAVSDK asks for Hold
        await bounded("offboard stop", 5.0, offboard.stop())
        await bounded(
            "Hold after offboard", 3.0, first(tel.subscribe_flight_mode(), lambda m: m.name == "HOLD")
        )
        await bounded("land", 5.0, action.land())
        await bounded("disarmed after landing", 30.0, first(tel.subscribe_armed(), lambda a: not a))
        seen["landed_state"] = (await tel.landed_state()).name
    finally:
        sdk.destroy()
    return seen


def test_mavsdk_documented_offboard_example_flies_attitude_rates(tmp_path: Path) -> None:
    proc, port = start_sitl(tmp_path)
    try:
        seen = asyncio.run(example_flight(port))
    finally:
        code = stop_sitl(proc)
    assert code == 0, proc.stderr.read().decode()
    assert seen["offboard_mode"] == "OFFBOARD" and seen["mode_after_rates"] == "OFFBOARD"
    # 30 deg/s of yaw for 3 s: the vehicle turned (PX4's yaw loop lags; the stream started at once)
    assert 45.0 < seen["yaw_turned_deg"] < 120.0, seen
    # open-loop hover thrust from a hand-over still climbing (PX4 ends AUTO.TAKEOFF below the
    # target, rising): it stays airborne and does not run away
    assert 0.5 < seen["alt_after_rates_m"] < seen["alt_hold_m"] + 3.0, seen
    assert seen["landed_state"] == "ON_GROUND"
    ev = events(tmp_path)
    modes = [e["mode"] for e in ev if e["kind"] == "MODE"]
    assert "OFFBOARD" in modes and modes.index("OFFBOARD") < modes.index("AUTO.LAND")
    assert not [e for e in ev if e["kind"] == "FAILSAFE"], "MAVSDK's 20 Hz stream held OFFBOARD"
    assert any(e["kind"] == "DISARMED" and e["reason"] == "landing" for e in ev)
    assert not [e for e in ev if e["kind"] == "CRASH"]
    assert math.isfinite(seen["alt_hold_m"])
