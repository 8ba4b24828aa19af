"""The SITL on the wire, as PX4 1.16 behaves (docs/PX4-COMMANDER.md), with raw pymavlink over real UDP.

Each test runs a real :class:`sitl.app.SitlApp` on a thread (or ``python -m sitl`` as a
subprocess) bound to ephemeral ports on 127.0.0.1, and talks to it with pymavlink framing.
"""

from __future__ import annotations

import math
import os
import random
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from mavsign import timestamp_at
from sitl.app import SitlApp
from sitl.autopilot_config import AutopilotConfig, LinkConfig, ShellConfig, SitlConfig
from sitl.link import BadInput, LinkName

pytestmark = pytest.mark.timeout(60)
NAN = math.nan
REPO = Path(__file__).resolve().parents[2]


# ----------------------------------------------------------------------------- helpers
class Client:
    """A MAVLink endpoint on 127.0.0.1 (ephemeral port) with pymavlink framing."""

    def __init__(
        self, sysid: int = 1, compid: int = 191, mav_type: int = mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    ) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, sysid, compid)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.mav_type = mav_type
        self.peer: tuple[str, int] | None = None
        self.first_bytes: list[int] = []
        self.statustexts: list[str] = []  # every STATUSTEXT received, in order

    def close(self) -> None:
        self.sock.close()

    def recv(self, timeout: float) -> list[mavlink.MAVLink_message]:
        """Frames of the next datagram (empty on timeout)."""
        self.sock.settimeout(max(timeout, 1e-4))
        try:
            data, addr = self.sock.recvfrom(65535)
        except TimeoutError:
            return []
        self.peer = addr
        self.first_bytes.append(data[0])
        msgs = [m for m in (self.parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        self.statustexts.extend(m.text for m in msgs if m.get_type() == "STATUSTEXT")
        return msgs

    def wait(self, pred: Callable[[mavlink.MAVLink_message], bool], timeout: float = 3.0):
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            for m in self.recv(left):
                if pred(m):
                    return m
        return None

    def drain(self) -> None:
        """Discard what is already queued on the socket."""
        self.sock.setblocking(False)
        try:
            while True:
                self.sock.recvfrom(65535)
        except BlockingIOError:
            pass
        finally:
            self.sock.setblocking(True)

    def collect(self, seconds: float) -> list[tuple[float, mavlink.MAVLink_message]]:
        out = []
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            now = time.monotonic()
            out.extend((now, m) for m in self.recv(left))
        return out

    def connect(self, timeout: float = 3.0) -> mavlink.MAVLink_message:
        hb = self.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1, timeout)
        assert hb is not None, "no heartbeat from the SITL"
        self.heartbeat()
        return hb

    def send(self, msg: mavlink.MAVLink_message) -> None:
        assert self.peer is not None
        self.sock.sendto(msg.pack(self.mav), self.peer)

    def send_raw(self, data: bytes) -> None:
        assert self.peer is not None
        self.sock.sendto(data, self.peer)

    def heartbeat(self) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(self.mav_type, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def command(self, command: int, *params: float, target=(1, 1)) -> None:
        p = list(params) + [NAN] * (7 - len(params))
        self.send(mavlink.MAVLink_command_long_message(target[0], target[1], command, 0, *p))

    def acks(self, command: int, n: int = 1, timeout: float = 2.0) -> list[int]:
        out: list[int] = []
        end = time.monotonic() + timeout
        while len(out) < n and (left := end - time.monotonic()) > 0:
            for m in self.recv(left):
                if m.get_type() == "COMMAND_ACK" and m.command == command:
                    assert (m.get_srcSystem(), m.get_srcComponent()) == (1, 1)
                    assert (m.target_system, m.target_component) == (
                        self.mav.srcSystem,
                        self.mav.srcComponent,
                    )
                    out.append(m.result)
        return out

    def set_mode(self, mode: str) -> None:
        base, main, sub = mavutil.px4_map[mode]
        self.command(mavlink.MAV_CMD_DO_SET_MODE, base, main, sub)

    def setpoint(
        self, thrust: float, rates=(0.0, 0.0, 0.0), time_boot_ms: int = 0, type_mask: int = 128
    ) -> None:
        self.send(
            mavlink.MAVLink_set_attitude_target_message(
                time_boot_ms, 1, 1, type_mask, [0.0, 0.0, 0.0, 0.0], rates[0], rates[1], rates[2], thrust
            )
        )

    def wait_mode(self, mode: str, timeout: float = 2.5):
        """The first heartbeat of the autopilot showing ``mode`` (pymavlink's name), or None."""
        return self.wait(
            lambda m: (
                m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1 and mavutil.mode_string_v10(m) == mode
            ),
            timeout,
        )


@contextmanager
def running(app: SitlApp) -> Iterator[SitlApp]:
    """``app.run()`` on a thread for the block; then stopped, joined and closed, and whatever
    ``run`` raised raised here."""
    errors: list[BaseException] = []

    def target() -> None:
        try:
            app.run()
        except BaseException as exc:  # surfaced below
            errors.append(exc)

    th = threading.Thread(target=target, daemon=True)
    th.start()
    try:
        yield app
    finally:
        app.stop()
        th.join(timeout=10)
        app.close()
    assert not th.is_alive()
    assert not errors, errors


@contextmanager
def running_app(
    lockstep: bool = False,
    autopilot: AutopilotConfig | None = None,
    sitl: SitlConfig | None = None,
    out_dir: Path | None = None,
    gcs_type: int = mavlink.MAV_TYPE_GCS,
) -> Iterator[tuple[SitlApp, Client, Client]]:
    """An in-process SITL on a thread, with an offboard client and a GCS client."""
    off = Client()
    gcs = Client(sysid=255, compid=190, mav_type=gcs_type)
    shell = ShellConfig(
        autopilot=autopilot or AutopilotConfig(),
        link=LinkConfig(offboard_port=off.port, gcs_port=gcs.port, offboard_bind_port=0, gcs_bind_port=0),
        sitl=sitl or SitlConfig(),
    )
    try:
        with running(SitlApp(None, lockstep=lockstep, shell=shell, out_dir=out_dir)) as app:
            yield app, off, gcs
    finally:
        off.close()
        gcs.close()


def sim_rate_hz(msgs: list, window_s: float) -> float:
    """Rate of a stream from its messages' own time stamps (time_boot_ms or time_usec)."""
    if len(msgs) < 2:
        return len(msgs) / window_s
    t = [m.time_boot_ms / 1e3 if hasattr(m, "time_boot_ms") else m.time_usec / 1e6 for m in msgs]
    return (len(msgs) - 1) / (t[-1] - t[0])


def stream_setpoints(client: Client, seconds: float, thrust: float, rate_hz: float = 50.0, **kw) -> float:
    """Stream setpoints for ``seconds`` (draining the socket); returns the wall time of the last."""
    end = time.monotonic() + seconds
    last = time.monotonic()
    while time.monotonic() < end:
        client.setpoint(thrust, **kw)
        last = time.monotonic()
        client.recv(1.0 / rate_hz)
        while time.monotonic() - last < 1.0 / rate_hz:
            client.recv(max(1e-3, 1.0 / rate_hz - (time.monotonic() - last)))
    return last


def arm(client: Client) -> None:
    client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert client.acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == [mavlink.MAV_RESULT_ACCEPTED]
    assert client.wait(
        lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1 and m.base_mode == 157, 3
    )


# ----------------------------------------------------------------------------- identity
def test_heartbeat_identity_from_boot_on_both_links() -> None:
    with running_app() as (_app, off, gcs):
        for c in (off, gcs):
            hb = c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1, 3.0)
            assert hb is not None, "both links are live from boot, before any client talks"
            assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
            assert (hb.type, hb.autopilot, hb.base_mode) == (2, 12, 29)
            assert hb.system_status == mavlink.MAV_STATE_STANDBY
            assert mavutil.mode_string_v10(hb) == "LOITER"
            assert set(c.first_bytes) == {mavlink.PROTOCOL_MARKER_V2}, "MAVLink 2 frames only"
        # the offboard link carries the platform too (sysid 2, a ground rover)
        rover = off.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 2, 2.0)
        assert rover is not None and rover.type == mavlink.MAV_TYPE_GROUND_ROVER


def test_arm_is_acked_then_the_armed_heartbeat_follows() -> None:
    with running_app() as (_app, off, _gcs):
        off.connect()
        off.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)  # params 2..7 NaN, as MAVSDK
        t_cmd = time.monotonic()
        assert off.acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == [mavlink.MAV_RESULT_ACCEPTED]
        assert time.monotonic() - t_cmd < 0.1
        hb = off.wait(
            lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1 and m.base_mode == 157, 3
        )
        assert hb is not None and hb.system_status == mavlink.MAV_STATE_ACTIVE
        assert time.monotonic() - t_cmd > 0.3  # "a little later", as PX4
        off.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
        assert off.acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == [mavlink.MAV_RESULT_ACCEPTED]
        assert off.wait(
            lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1 and m.base_mode == 29, 2.5
        )


def test_do_set_mode_is_acked_twice_and_only_the_heartbeat_proves_it() -> None:
    with running_app() as (_app, off, _gcs):
        off.connect()
        off.set_mode("POSCTL")
        assert off.acks(mavlink.MAV_CMD_DO_SET_MODE, n=2) == [mavlink.MAV_RESULT_ACCEPTED] * 2
        assert off.wait(
            lambda m: (
                m.get_type() == "HEARTBEAT"
                and m.get_srcSystem() == 1
                and mavutil.mode_string_v10(m) == "POSCTL"
            ),
            2.5,
        )
        off.set_mode("MISSION")  # not flown here
        assert off.acks(mavlink.MAV_CMD_DO_SET_MODE, n=2) == [
            mavlink.MAV_RESULT_ACCEPTED,
            mavlink.MAV_RESULT_DENIED,
        ]


# ----------------------------------------------------------------------------- offboard
def test_offboard_gating_flight_and_loss_failsafe() -> None:
    """Recordings 5 and 6 of PX4 1.16 (docs/PX4-COMMANDER.md): OFFBOARD without any setpoint is
    ACCEPTED then TEMPORARILY_REJECTED; one setpoint and DO_SET_MODE at once -> ACCEPTED twice and
    the next heartbeat shows OFFBOARD; on loss, STATUSTEXT CRITICAL "Failsafe activated" to the
    GCS-type link only, then POSCTL."""
    with running_app() as (app, off, gcs):
        off.connect()
        gcs.connect()  # a GCS-type heartbeat: STATUSTEXT flows to it
        arm(off)
        off.set_mode("OFFBOARD")  # armed, no setpoint ever
        assert off.acks(mavlink.MAV_CMD_DO_SET_MODE, n=2) == [
            mavlink.MAV_RESULT_ACCEPTED,
            mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
        ]
        assert off.wait_mode("OFFBOARD", timeout=1.2) is None, "mode unchanged"
        assert app.state.mode.value == "LOITER"
        off.setpoint(0.5)  # one setpoint, then DO_SET_MODE in the same millisecond (MAVSDK's start())
        off.set_mode("OFFBOARD")
        t_cmd = time.monotonic()
        assert off.acks(mavlink.MAV_CMD_DO_SET_MODE, n=2) == [mavlink.MAV_RESULT_ACCEPTED] * 2
        z0 = app.vehicle.p_ned_m[2]
        hb = None
        end = time.monotonic() + 1.5
        while hb is None and time.monotonic() < end:  # keep streaming, as MAVSDK does at 20 Hz
            off.setpoint(0.5)
            hb = off.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1, 0.05)
        assert hb is not None and hb.custom_mode == 0x00060000, "the next heartbeat shows OFFBOARD"
        assert time.monotonic() - t_cmd < 1.5
        stream_setpoints(off, 1.0, thrust=0.7)  # thrust/weight 2: 0.7 climbs
        # refused setpoints: NaN, inf, out of range -> ignored, still OFFBOARD and level
        for bad in (NAN, math.inf, 5.0, -1.0):
            off.setpoint(bad)
        off.setpoint(0.6, rates=(NAN, 0.0, 0.0))
        last = stream_setpoints(off, 0.5, thrust=0.6)
        assert z0 - app.vehicle.p_ned_m[2] > 1.0, "climbed more than 1 m"
        assert app.bad_input.get("SET_ATTITUDE_TARGET refused: not_finite") == 3
        assert app.bad_input.get("SET_ATTITUDE_TARGET refused: thrust_out_of_range") == 2
        text = gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and m.text == "Failsafe activated", 3.0)
        assert text is not None and text.severity == mavlink.MAV_SEVERITY_CRITICAL
        lag = time.monotonic() - last
        assert 0.9 < lag < 1.6, f"failsafe {lag:.2f} s after the last setpoint (PX4: 1.1 s)"
        hb = off.wait(
            lambda m: (
                m.get_type() == "HEARTBEAT"
                and m.get_srcSystem() == 1
                and mavutil.mode_string_v10(m) == "POSCTL"
            ),
            2.5,
        )
        assert hb is not None and hb.base_mode == 157  # position hold, still armed (PX4 1.16 default)
        assert off.statustexts == [], "a companion (type 18) gets no STATUSTEXT, as on PX4"


def test_offboard_loss_action_land_from_params() -> None:
    with running_app(autopilot=AutopilotConfig(COM_OBL_RC_ACT=4, COM_OF_LOSS_T=0.5)) as (app, off, _gcs):
        off.connect()
        arm(off)
        off.setpoint(0.5)
        off.set_mode("OFFBOARD")
        assert off.acks(mavlink.MAV_CMD_DO_SET_MODE, n=2) == [mavlink.MAV_RESULT_ACCEPTED] * 2
        stream_setpoints(off, 0.8, thrust=0.7)
        assert off.wait(
            lambda m: (
                m.get_type() == "HEARTBEAT"
                and m.get_srcSystem() == 1
                and mavutil.mode_string_v10(m) == "LAND"
            ),
            3.0,
        )
        assert app.state.failsafe


# ----------------------------------------------------------------------------- commands
def test_request_message_capabilities_and_home() -> None:
    with running_app() as (_app, off, _gcs):
        off.connect()
        off.command(mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
        av = off.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION", 2.0)
        assert av is not None and av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        off.command(mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_HOME_POSITION))
        home = off.wait(lambda m: m.get_type() == "HOME_POSITION", 2.0)
        gpi = off.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == 1, 2.0)
        assert (
            abs(home.latitude - gpi.lat) < 20 and abs(home.longitude - gpi.lon) < 20
        )  # boot position = home
        off.command(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0)
        assert off.acks(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES) == [mavlink.MAV_RESULT_ACCEPTED]
        off.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 9999.0)
        assert off.acks(mavlink.MAV_CMD_REQUEST_MESSAGE) == [mavlink.MAV_RESULT_DENIED]


def test_unknown_commands_are_unsupported_long_and_int() -> None:
    with running_app() as (_app, off, _gcs):
        off.connect()
        off.command(31000, 1.0)
        assert off.acks(31000) == [mavlink.MAV_RESULT_UNSUPPORTED]
        off.send(mavlink.MAVLink_command_int_message(1, 1, 0, 31001, 0, 0, NAN, NAN, NAN, NAN, 0, 0, NAN))
        assert off.acks(31001) == [mavlink.MAV_RESULT_UNSUPPORTED]
        # COMMAND_INT works for real commands too: DO_SET_MODE with NaN extras
        base, main, sub = mavutil.px4_map["POSCTL"]
        off.send(mavlink.MAVLink_command_int_message(1, 1, 0, 176, 0, 0, base, main, sub, NAN, 0, 0, NAN))
        assert off.acks(176, n=2) == [mavlink.MAV_RESULT_ACCEPTED] * 2


def test_commands_for_another_system_are_dropped_silently() -> None:
    with running_app() as (app, off, _gcs):
        off.connect()
        off.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target=(7, 1))
        assert off.acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, timeout=0.6) == []
        assert not app.state.arming
        assert app.bad_input.get("message for another system") == 1


def test_set_message_interval_rates_are_measured() -> None:
    with running_app() as (_app, off, gcs):
        off.connect()

        def rate(name: str, seconds: float = 1.0) -> float:
            """Messages per second of sim time (their own time stamps: robust to a loaded machine)."""
            off.drain()
            msgs = [m for _, m in off.collect(seconds) if m.get_type() == name and m.get_srcSystem() == 1]
            return sim_rate_hz(msgs, seconds)

        assert rate("ATTITUDE", 1.0) == pytest.approx(100.0, rel=0.05)
        off.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT), 50_000.0)
        assert off.acks(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL) == [mavlink.MAV_RESULT_ACCEPTED]
        assert rate("GPS_RAW_INT") == pytest.approx(20.0, rel=0.05)
        off.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT), -1.0)
        assert off.acks(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL) == [mavlink.MAV_RESULT_ACCEPTED]
        assert rate("GPS_RAW_INT", 1.0) == 0.0
        off.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT), 0.0)
        assert off.acks(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL) == [mavlink.MAV_RESULT_ACCEPTED]
        assert rate("GPS_RAW_INT") == pytest.approx(8.0, rel=0.05)
        # the GCS link keeps its own (normal) rates
        gcs.drain()
        gcs_msgs = gcs.collect(1.0)
        gcs_att = [m for _, m in gcs_msgs if m.get_type() == "ATTITUDE"]
        assert sim_rate_hz(gcs_att, 1.0) == pytest.approx(50.0, rel=0.05)
        assert not any(m.get_type() == "HIGHRES_IMU" for _, m in gcs_msgs)


def acks_for(client: Client, command: int, target: tuple[int, int], timeout: float = 2.0) -> list[int]:
    """Results of the COMMAND_ACKs for ``command`` addressed to ``target`` that ``client`` receives."""
    out: list[int] = []
    end = time.monotonic() + timeout
    while not out and (left := end - time.monotonic()) > 0:
        for m in client.recv(left):
            if (
                m.get_type() == "COMMAND_ACK"
                and m.command == command
                and (m.target_system, m.target_component) == target
            ):
                out.append(m.result)
    return out


def test_a_stranger_cannot_stop_the_heartbeat_or_the_control_stream() -> None:
    """Unsigned links: SET_MESSAGE_INTERVAL on HEARTBEAT is FAILED as on PX4; stopping ATTITUDE on
    the offboard link is DENIED to anyone but the companion; and the stranger's datagrams do not
    divert the links: answers and streams stay with the peers first heard (docs/SIGNING.md)."""
    with running_app() as (app, off, gcs):
        off.connect()
        gcs.connect()
        stranger = Client(sysid=7, compid=1)
        try:
            for link_client in (off, gcs):
                stranger.peer = link_client.peer
                stranger.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0.0, -1.0)
                assert acks_for(link_client, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (7, 1)) == [
                    mavlink.MAV_RESULT_FAILED
                ]
            stranger.peer = off.peer
            for interval_us in (-1.0, 1e6):
                stranger.command(
                    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(mavlink.MAVLINK_MSG_ID_ATTITUDE), interval_us
                )
                assert acks_for(off, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (7, 1)) == [
                    mavlink.MAV_RESULT_DENIED
                ]
            # the companion's own stream is the companion's to set
            off.command(
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(mavlink.MAVLINK_MSG_ID_ATTITUDE), 20_000.0
            )
            assert off.acks(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL) == [mavlink.MAV_RESULT_ACCEPTED]
            for c in (off, gcs):
                c.drain()
                msgs = [m for _, m in c.collect(1.3) if m.get_srcSystem() == 1 and m.get_srcComponent() == 1]
                assert [m for m in msgs if m.get_type() == "HEARTBEAT"], "the heartbeat goes on"
            att = [m for _, m in off.collect(1.0) if m.get_type() == "ATTITUDE"]
            assert sim_rate_hz(att, 1.0) == pytest.approx(50.0, rel=0.05)
            assert stranger.recv(0.2) == [], "nothing was diverted to the stranger"
        finally:
            stranger.close()
        assert app.bad_input["SET_MESSAGE_INTERVAL refused: not from a GCS or the companion"] == 2


def round_trip(client: Client) -> None:
    """A request answered on ``client``'s link: everything it sent before has been handled."""
    client.send(mavlink.MAVLink_param_request_read_message(1, 1, b"SIH_MASS", -1))
    assert client.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SIH_MASS", 2.0)


def test_parameters_are_set_only_by_a_ground_station_or_the_companion() -> None:
    with running_app() as (app, off, gcs):
        off.connect()
        gcs.connect()
        round_trip(gcs)  # its GCS-type heartbeat is known: STATUSTEXT goes to it
        stranger = Client(sysid=42, compid=1)
        try:
            stranger.peer = off.peer
            stranger.send(
                mavlink.MAVLink_param_set_message(
                    1, 1, b"MIS_TAKEOFF_ALT", 40.0, mavlink.MAV_PARAM_TYPE_REAL32
                )
            )
            pv = off.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT", 2.0)
            assert pv is not None and pv.param_value == pytest.approx(2.5), (
                "answered with the unchanged value"
            )
        finally:
            stranger.close()
        assert app.settings.MIS_TAKEOFF_ALT == 2.5
        text = gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and "MIS_TAKEOFF_ALT" in m.text, 2.0)
        assert text is not None and text.severity == mavlink.MAV_SEVERITY_WARNING
        assert app.bad_input["PARAM_SET refused: not from a GCS or the companion"] == 1
        # the companion (1/191) may
        off.send(
            mavlink.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", 4.0, mavlink.MAV_PARAM_TYPE_REAL32)
        )
        pv = off.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT", 2.0)
        assert pv is not None and pv.param_value == pytest.approx(4.0) and app.settings.MIS_TAKEOFF_ALT == 4.0


# ----------------------------------------------------------------------------- params, mission
def test_parameter_protocol() -> None:
    with running_app() as (app, _off, gcs):
        gcs.connect()
        gcs.send(mavlink.MAVLink_param_request_list_message(1, 1))
        values = {}
        end = time.monotonic() + 2.0
        while time.monotonic() < end and (
            not values or len(values) < next(iter(values.values())).param_count
        ):
            for m in gcs.recv(0.2):
                if m.get_type() == "PARAM_VALUE":
                    values[m.param_id] = m
        assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_THR_HOVER", "SIH_T_MAX", "MIS_TAKEOFF_ALT"} <= set(
            values
        )
        assert len(values) == values["COM_OF_LOSS_T"].param_count
        assert values["MPC_THR_HOVER"].param_value == pytest.approx(0.5)
        gcs.send(
            mavlink.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 2.0, mavlink.MAV_PARAM_TYPE_REAL32)
        )
        pv = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OF_LOSS_T", 2.0)
        assert pv.param_value == pytest.approx(2.0) and app.settings.COM_OF_LOSS_T == 2.0
        # INT32 bytewise, as QGroundControl sends it for PX4
        five = struct.unpack("<f", struct.pack("<i", 5))[0]
        gcs.send(
            mavlink.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", five, mavlink.MAV_PARAM_TYPE_INT32)
        )
        pv = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OBL_RC_ACT", 2.0)
        assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 5
        assert int(app.settings.loss_action) == 5
        # refused: out of range -> the unchanged value comes back
        gcs.send(
            mavlink.MAVLink_param_set_message(1, 1, b"MPC_THR_HOVER", 7.0, mavlink.MAV_PARAM_TYPE_REAL32)
        )
        pv = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MPC_THR_HOVER", 2.0)
        assert pv.param_value == pytest.approx(0.5)
        gcs.send(
            mavlink.MAVLink_param_set_message(1, 1, b"MC_ROLLRATE_P", 30.0, mavlink.MAV_PARAM_TYPE_REAL32)
        )
        pv = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MC_ROLLRATE_P", 2.0)
        assert pv.param_value == pytest.approx(30.0) and app.control.rate_ctl.pid.kp_s[0] == pytest.approx(
            30.0
        )
        gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"SIH_MASS", -1))
        pv = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SIH_MASS", 2.0)
        assert pv.param_value == pytest.approx(1.1)


def test_mission_list_is_empty_and_timesync_answers() -> None:
    with running_app() as (_app, _off, gcs):
        gcs.connect()
        for mission_type in (0, 1, 2):
            gcs.send(mavlink.MAVLink_mission_request_list_message(1, 1, mission_type))
            mc = gcs.wait(lambda m: m.get_type() == "MISSION_COUNT", 2.0)
            assert mc.count == 0 and mc.mission_type == mission_type
            assert (mc.target_system, mc.target_component) == (255, 190)
        gcs.send(mavlink.MAVLink_timesync_message(0, 123456789))
        ts = gcs.wait(lambda m: m.get_type() == "TIMESYNC", 2.0)
        assert ts.ts1 == 123456789 and ts.tc1 > 0


# ----------------------------------------------------------------------------- the platform
def test_platform_system_messages() -> None:
    with running_app() as (_app, off, gcs):
        off.connect()
        off.drain()
        msgs = [m for _, m in off.collect(2.0) if m.get_srcSystem() == 2]
        gpi = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
        auth = [m for m in msgs if m.get_type() == "NAMED_VALUE_INT"]
        assert sim_rate_hz(gpi, 2.0) == pytest.approx(10.0, rel=0.05), "GLOBAL_POSITION_INT at 10 Hz"
        assert sim_rate_hz(auth, 2.0) == pytest.approx(5.0, rel=0.05), "LAND_AUTH at 5 Hz"
        assert all(a.name == "LAND_AUTH" and a.value == 0 for a in auth)
        assert all(m.get_srcComponent() == 1 for m in msgs)
        # the deck top centre moves at (0.5, ~0.4) m/s on the paper's trajectory
        assert 40 <= gpi[-1].vx <= 60
        gcs.drain()
        assert not [m for _, m in gcs.collect(0.5) if m.get_srcSystem() == 2], (
            "routed to the companion's link"
        )


# ----------------------------------------------------------------------------- bad input
def valid_frame(mav: mavlink.MAVLink) -> bytes:
    return bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav))


def test_bad_input_is_dropped_counted_and_harmless() -> None:
    rnd = random.Random(7)
    with running_app() as (app, off, _gcs):
        off.connect()
        good = valid_frame(off.mav)
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0xFF
        truncated = good[:-4]
        # a well-formed frame of message id 60000 (not in the common dialect)
        unknown = bytearray(good)
        unknown[7], unknown[8], unknown[9] = 0x60, 0xEA, 0x00
        for _ in range(20):
            off.send_raw(bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 300))))
        off.send_raw(bytes(bad_crc))
        off.send_raw(truncated)
        off.send_raw(bytes(unknown))
        off.send_raw(b"\xfd")
        off.send_raw(truncated + good)  # the next frame in a datagram survives a bad one before it
        # an arm command with a broken CRC must not arm
        arm_frame = bytearray(
            mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(off.mav)
        )
        arm_frame[-2] ^= 0x55
        off.send_raw(bytes(arm_frame))
        time.sleep(0.3)
        c = app.links[LinkName.OFFBOARD].counters
        assert c.bad[BadInput.BAD_CRC] >= 2
        assert c.bad[BadInput.TRUNCATED] >= 2
        assert c.bad[BadInput.UNKNOWN_ID] >= 1
        assert c.bad[BadInput.GARBAGE] >= 1
        assert not app.state.arming
        assert off.connect() is not None, "heartbeat continues"
        arm(off)  # and the link still works


def test_cli_subprocess_boots_in_hold_and_stops_cleanly_on_sigterm(tmp_path: Path) -> None:
    off, gcs = Client(), Client(sysid=255, compid=190, mav_type=mavlink.MAV_TYPE_GCS)
    mission = tmp_path / "m.toml"
    text = (REPO / "missions" / "paper.toml").read_text()
    text = text.replace("offboard_port = 14540", f"offboard_port = {off.port}\noffboard_bind_port = 0")
    text = text.replace("gcs_port = 14550", f"gcs_port = {gcs.port}\ngcs_bind_port = 0")
    mission.write_text(text)
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl", str(mission), "--out", str(out), "--no-camera"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        hb = off.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1, 15.0)
        assert hb is not None and mavutil.mode_string_v10(hb) == "LOITER" and hb.base_mode == 29
        assert gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1, 3.0) is not None
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0, proc.stderr.read().decode()
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)
        off.close()
        gcs.close()
    events = (out / "events.jsonl").read_text().splitlines()
    assert '"kind":"BOOT"' in events[0] and '"kind":"STOP"' in events[-1]
    header = (out / "truth.csv").read_text().splitlines()[0]
    assert header.startswith("t_s,p_n_m,p_e_m,p_d_m")


def test_cli_refuses_a_bad_mission_with_file_and_key(tmp_path: Path) -> None:
    mission = tmp_path / "bad.toml"
    mission.write_text("[autopilot]\nCOM_OF_LOSS_T = -3.0\n")
    res = subprocess.run(
        [sys.executable, "-m", "sitl", str(mission)], cwd=REPO, capture_output=True, timeout=30
    )
    assert res.returncode == 2
    assert b"bad.toml" in res.stderr and b"COM_OF_LOSS_T" in res.stderr


def test_signing_refuses_unsigned_commands_and_setpoints() -> None:
    key = bytes(range(1, 33))
    off = Client()
    shell = ShellConfig(
        link=LinkConfig(
            offboard_port=off.port, gcs_enabled=False, offboard_bind_port=0, signing_key_hex=key.hex()
        )
    )
    app = SitlApp(None, shell=shell)
    th = threading.Thread(target=app.run, daemon=True)
    th.start()
    try:
        off.parser.signing.secret_key = key  # verify what the SITL sends
        hb = off.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1, 3.0)
        assert hb is not None and hb._signed, "outgoing frames are signed"
        off.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)  # unsigned
        assert off.acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, timeout=0.6) == []
        assert app.links[LinkName.OFFBOARD].counters.bad[BadInput.BAD_SIGNATURE] == 1
        off.mav.signing.secret_key = key
        off.mav.signing.sign_outgoing = True
        off.mav.signing.timestamp = timestamp_at(time.time())
        off.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        assert off.acks(mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == [mavlink.MAV_RESULT_ACCEPTED]
    finally:
        app.stop()
        th.join(timeout=10)
        app.close()
        off.close()


def test_a_mavutil_ground_station_connects_like_mavproxy() -> None:
    """pymavlink's mavutil (MAVProxy's link layer) on the GCS link: heartbeat, mode names,
    parameter download, empty mission, arm and mode change through its PX4 helpers."""
    probe = Client()
    port = probe.port
    probe.close()
    off = Client()
    shell = ShellConfig(
        link=LinkConfig(offboard_port=off.port, gcs_port=port, offboard_bind_port=0, gcs_bind_port=0)
    )
    app = SitlApp(None, shell=shell)
    th = threading.Thread(target=app.run, daemon=True)
    th.start()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    try:
        hb = gcs.wait_heartbeat(timeout=5)
        assert hb is not None and gcs.flightmode == "LOITER"
        assert gcs.target_system == 1  # mavutil then addresses component 0 (broadcast): answered by 1/1
        gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        gcs.param_fetch_all()
        end = time.monotonic() + 5
        while time.monotonic() < end and (not gcs.param_state or len(gcs.params) < len(app.params)):
            gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
        assert len(gcs.params) == len(app.params) and gcs.params["COM_OF_LOSS_T"] == pytest.approx(1.0)
        gcs.waypoint_request_list_send()
        assert gcs.recv_match(type="MISSION_COUNT", blocking=True, timeout=2).count == 0
        gcs.arducopter_arm()
        assert (
            gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=2).result == mavlink.MAV_RESULT_ACCEPTED
        )
        gcs.set_mode("POSCTL")
        end = time.monotonic() + 4
        while time.monotonic() < end and gcs.flightmode != "POSCTL":
            gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        assert gcs.flightmode == "POSCTL"
        end = time.monotonic() + 3
        while time.monotonic() < end and not gcs.motors_armed():
            gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        assert gcs.motors_armed()
        assert "STATUSTEXT" in gcs.messages  # e.g. "Armed by external command", to a GCS-type link
    finally:
        gcs.close()
        app.stop()
        th.join(timeout=10)
        app.close()
        off.close()


def _random_value(rnd: random.Random) -> float:
    return rnd.choice(
        [NAN, math.inf, -math.inf, 0.0, -1.0, 1.0, 1e30, -1e30, 21196.0, rnd.uniform(-1e4, 1e4)]
    )


def test_fuzzed_well_framed_messages_never_crash_the_autopilot() -> None:
    """Thousands of well-framed messages with hostile values: refused or answered, never a crash."""
    rnd = random.Random(5)
    commands = [400, 176, 22, 21, 20, 511, 512, 520, 410, 519, 246, 31000, 0, 65535]
    with running_app() as (app, off, gcs):
        off.connect()
        gcs.connect()
        for i in range(1500):
            kind = rnd.randrange(7)
            tgt_sys = rnd.choice([0, 1, 1, 1, 2, 255])
            tgt_comp = rnd.choice([0, 1, 1, 100, 191, 255])
            if kind == 0:
                msg = mavlink.MAVLink_command_long_message(
                    tgt_sys,
                    tgt_comp,
                    rnd.choice(commands),
                    rnd.randrange(256),
                    *[_random_value(rnd) for _ in range(7)],
                )
            elif kind == 1:
                msg = mavlink.MAVLink_command_int_message(
                    tgt_sys,
                    tgt_comp,
                    rnd.randrange(22),
                    rnd.choice(commands),
                    0,
                    0,
                    *[_random_value(rnd) for _ in range(4)],
                    rnd.randrange(-(2**31), 2**31),
                    rnd.randrange(-(2**31), 2**31),
                    _random_value(rnd),
                )
            elif kind == 2:
                msg = mavlink.MAVLink_set_attitude_target_message(
                    rnd.randrange(2**32),
                    tgt_sys,
                    tgt_comp,
                    rnd.randrange(256),
                    [_random_value(rnd) for _ in range(4)],
                    *[_random_value(rnd) for _ in range(4)],
                )
            elif kind == 3:
                name = bytes(rnd.randrange(1, 128) for _ in range(rnd.randrange(1, 17)))
                if rnd.random() < 0.5:
                    name = rnd.choice([b"COM_OF_LOSS_T", b"COM_OBL_RC_ACT", b"MPC_THR_HOVER", b"SIH_MASS"])
                msg = mavlink.MAVLink_param_set_message(
                    tgt_sys, tgt_comp, name, _random_value(rnd), rnd.randrange(12)
                )
            elif kind == 4:
                msg = mavlink.MAVLink_param_request_read_message(
                    tgt_sys, tgt_comp, b"COM_OF_LOSS_T", rnd.randrange(-32768, 32768)
                )
            elif kind == 5:
                msg = mavlink.MAVLink_mission_request_list_message(tgt_sys, tgt_comp, rnd.randrange(256))
            else:
                msg = mavlink.MAVLink_timesync_message(
                    rnd.randrange(-(2**63), 2**63), rnd.randrange(-(2**63), 2**63)
                )
            (off if rnd.random() < 0.7 else gcs).send(msg)
            if i % 100 == 0:
                off.recv(0.001)
                gcs.recv(0.001)
        # still alive and answering; the hostile values were refused and counted
        time.sleep(0.2)
        assert sum(v for k, v in app.bad_input.items() if "refused" in k) > 50, app.bad_input
        assert not any("Error" in k for k in app.bad_input), app.bad_input  # no handler blew up
        off.drain()
        off.command(31000)
        assert off.acks(31000) == [mavlink.MAV_RESULT_UNSUPPORTED]
        assert off.connect() is not None
    # running_app asserts that the SITL thread raised nothing
