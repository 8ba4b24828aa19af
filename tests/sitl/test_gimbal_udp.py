"""The gimbal device 1/154 and the autopilot's gimbal manager on the wire (gimbal protocol v2).

A real :class:`sitl.app.SitlApp` in lockstep on a thread, with its camera participants from a
mission with ``[camera] mount = "gimbal"``; the client is pymavlink's ``mavutil`` as its docs use
it (``mavlink_connection("udpin:...")``, ``wait_heartbeat``, ``recv_match``, ``*_send``), answering
every ATTITUDE so that sim time advances only as the test reads.
"""

from __future__ import annotations

import itertools
import math
import socket
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from missionfile import loads
from sitl.app import SitlApp
from sitl.autopilot_config import LinkConfig, ShellConfig
from sitl.camera import quat_to_matrix
from sitl.imagestream import camera_participants

pytestmark = pytest.mark.timeout(60)
NAN = math.nan
GIMBAL = (1, mavlink.MAV_COMP_ID_GIMBAL)
ATTITUDE_IGNORE = 128

GIMBAL_MISSION = """
[vehicle]
initial_yaw_deg = 30.0
[camera]
mount = "gimbal"
[camera.gimbal]
roll_min_deg = -40.0
roll_max_deg = 40.0
pitch_min_deg = -120.0
pitch_max_deg = 20.0
status_rate_hz = 50.0
"""


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Lockstep:
    """A mavutil connection that answers every ATTITUDE (zero thrust) and keeps what else came."""

    def __init__(self, conn) -> None:
        self.conn = conn
        self.t_ms = 0

    def run(self, until: Callable[[object], bool] | None = None, sim_s: float = 1.0) -> list:
        """Read (answering ticks) until ``until`` holds for a message, or sim_s of sim time passed."""
        end_ms = self.t_ms + round(sim_s * 1000)
        seen = []
        while self.t_ms < end_ms:
            m = self.conn.recv_match(blocking=True, timeout=5.0)
            assert m is not None, "the SITL went silent"
            if m.get_type() == "BAD_DATA":
                continue
            seen.append(m)
            if m.get_type() == "ATTITUDE" and (m.get_srcSystem(), m.get_srcComponent()) == (1, 1):
                self.t_ms = m.time_boot_ms
                self.conn.mav.set_attitude_target_send(
                    m.time_boot_ms, 1, 1, ATTITUDE_IGNORE, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0
                )
            if until is not None and until(m):
                return seen
        return seen

    def ack(self, command: int, src=(1, 1), sim_s: float = 0.5):
        def is_ack(m) -> bool:
            return m.get_type() == "COMMAND_ACK" and m.command == command

        seen = self.run(is_ack, sim_s)
        acks = [m for m in seen if is_ack(m)]
        assert acks, f"no COMMAND_ACK for {command}"
        assert (acks[0].get_srcSystem(), acks[0].get_srcComponent()) == src
        return acks[0]

    def statuses(self, sim_s: float) -> list:
        return [
            m
            for m in self.run(None, sim_s)
            if m.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS"
            and (m.get_srcSystem(), m.get_srcComponent()) == GIMBAL
        ]


@contextmanager
def gimbal_sitl(text: str = GIMBAL_MISSION) -> Iterator[Lockstep]:
    mission = loads(text, "gimbal-test.toml")
    port = _free_port()
    shell = ShellConfig(link=LinkConfig(offboard_port=port, gcs_enabled=False, offboard_bind_port=0))
    app = SitlApp(mission, lockstep=True, shell=shell)
    parts = camera_participants(mission, app.physics, seed=1)
    for p in parts:
        app.add_participant(p)
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=1, source_component=191, dialect="common"
    )
    th = threading.Thread(target=app.run, daemon=True)
    th.start()
    try:
        conn.wait_heartbeat(timeout=5)
        conn.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        yield Lockstep(conn)
    finally:
        app.stop()
        th.join(timeout=10)
        app.close()
        for p in parts:
            if hasattr(p, "close"):
                p.close()
        conn.close()
    assert not th.is_alive()


def pitch_of(status) -> float:
    """Earth-frame pitch of the camera's optical axis (rad) from a status's q (vehicle frame)."""
    r = quat_to_matrix(status.q)
    return -math.asin(max(-1.0, min(1.0, r[2, 0])))


def camera_information(ls):
    """CAMERA_INFORMATION from the camera 1/100, asked for with MAV_CMD_REQUEST_MESSAGE (the last
    message of the half second after the request)."""
    ls.conn.mav.command_long_send(
        1,
        100,
        mavlink.MAV_CMD_REQUEST_MESSAGE,
        0,
        mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION,
        0,
        0,
        0,
        0,
        0,
        0,
    )
    return ls.run(lambda m: m.get_type() == "CAMERA_INFORMATION", 0.5)[-1]


def test_heartbeat_information_and_the_camera_names_its_gimbal():
    with gimbal_sitl() as ls:
        seen = ls.run(
            lambda m: m.get_type() == "HEARTBEAT" and (m.get_srcSystem(), m.get_srcComponent()) == GIMBAL, 2.0
        )
        hb = seen[-1]
        assert hb.get_type() == "HEARTBEAT" and hb.type == mavlink.MAV_TYPE_GIMBAL
        ls.conn.mav.command_long_send(
            1,
            154,
            mavlink.MAV_CMD_REQUEST_MESSAGE,
            0,
            mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_INFORMATION,
            0,
            0,
            0,
            0,
            0,
            0,
        )
        seen = ls.run(lambda m: m.get_type() == "GIMBAL_DEVICE_INFORMATION", 0.5)
        acks = [m for m in seen if m.get_type() == "COMMAND_ACK"]
        assert [(a.result, a.get_srcComponent()) for a in acks] == [(mavlink.MAV_RESULT_ACCEPTED, 154)]
        info = seen[-1]
        assert (info.get_srcSystem(), info.get_srcComponent()) == GIMBAL
        assert info.roll_min == pytest.approx(math.radians(-40.0)) and info.roll_max == pytest.approx(
            math.radians(40.0)
        )
        assert info.pitch_min == pytest.approx(math.radians(-120.0)) and info.pitch_max == pytest.approx(
            math.radians(20.0)
        )
        assert info.cap_flags & mavlink.GIMBAL_DEVICE_CAP_FLAGS_HAS_PITCH_AXIS
        assert not info.cap_flags & mavlink.GIMBAL_DEVICE_CAP_FLAGS_HAS_YAW_AXIS
        cam = camera_information(ls)
        assert cam.get_type() == "CAMERA_INFORMATION" and cam.gimbal_device_id == 154
        ls.conn.mav.command_long_send(
            1,
            1,
            mavlink.MAV_CMD_REQUEST_MESSAGE,
            0,
            mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION,
            0,
            0,
            0,
            0,
            0,
            0,
        )
        seen = ls.run(lambda m: m.get_type() == "GIMBAL_MANAGER_INFORMATION", 0.5)
        mgr = seen[-1]
        assert (mgr.get_srcSystem(), mgr.get_srcComponent()) == (1, 1) and mgr.gimbal_device_id == 154
        assert mgr.pitch_min == pytest.approx(-math.pi / 2) and mgr.pitch_max == pytest.approx(
            math.radians(20.0)
        )


def test_status_at_50_hz_looking_down_in_the_vehicle_frame():
    with gimbal_sitl() as ls:
        st = ls.statuses(1.0)
        t = [m.time_boot_ms for m in st]
        assert len(st) >= 49 and all(b - a == 20 for a, b in itertools.pairwise(t)), t[
            :10
        ]  # 50 Hz on the sim clock
        m = st[-1]
        assert m.flags == (
            mavlink.GIMBAL_DEVICE_FLAGS_ROLL_LOCK
            | mavlink.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
            | mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
        )
        assert (m.target_system, m.target_component, m.gimbal_device_id) == (0, 0, 0)
        # level vehicle, camera down: q_vehicle = Ry(-90 deg); delta_yaw the heading (30 deg)
        s = math.sqrt(0.5)
        np.testing.assert_allclose(np.abs(m.q), [s, 0.0, s, 0.0], atol=1e-4)
        assert m.delta_yaw == pytest.approx(math.radians(30.0), abs=1e-3)
        r_earth = np.array(
            [
                [math.cos(m.delta_yaw), -math.sin(m.delta_yaw), 0],
                [math.sin(m.delta_yaw), math.cos(m.delta_yaw), 0],
                [0, 0, 1],
            ]
        ) @ quat_to_matrix(m.q)
        np.testing.assert_allclose(r_earth[:, 0], [0, 0, 1], atol=1e-4)  # optical axis down
        assert math.isnan(m.angular_velocity_x)


def test_manager_pitchyaw_command_moves_the_camera_within_its_rate():
    with gimbal_sitl() as ls:
        ls.run(None, 0.2)
        ls.conn.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0, -30.0, NAN, NAN, NAN, 0, 0, 0
        )
        assert ls.ack(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW).result == mavlink.MAV_RESULT_ACCEPTED
        st = ls.statuses(1.0)
        pitches = [math.degrees(pitch_of(m)) for m in st]
        assert pitches[-1] == pytest.approx(-30.0, abs=0.1)
        steps = [abs(b - a) for a, b in itertools.pairwise(pitches)]
        assert max(steps) <= 180.0 * 0.02 + 1e-3  # 180 deg/s over 20 ms
        # the high-rate message form, addressed to the autopilot, in rad
        ls.conn.mav.gimbal_manager_set_pitchyaw_send(1, 1, 0, 0, math.radians(-80.0), NAN, NAN, NAN)
        st = ls.statuses(1.0)
        assert math.degrees(pitch_of(st[-1])) == pytest.approx(-80.0, abs=0.1)
        # NaN pitch: keep (the protocol's "ignored")
        ls.conn.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0, NAN, 0.0, NAN, NAN, 0, 0, 154
        )
        assert ls.ack(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW).result == mavlink.MAV_RESULT_ACCEPTED
        assert math.degrees(pitch_of(ls.statuses(0.3)[-1])) == pytest.approx(-80.0, abs=0.1)


def test_a_yaw_is_reached_through_the_roll_joint():
    """No yaw axis, but a direction off the heading is a pitch plus a roll of the outer joint."""
    with gimbal_sitl() as ls:
        ls.run(None, 0.1)
        ls.conn.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0, -60.0, 30.0, NAN, NAN, 0, 0, 0
        )
        assert ls.ack(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW).result == mavlink.MAV_RESULT_ACCEPTED
        m = ls.statuses(1.0)[-1]
        axis = quat_to_matrix(m.q)[:, 0]  # the optical axis in the vehicle frame
        p, y = math.radians(-60.0), math.radians(30.0)
        np.testing.assert_allclose(
            axis, [math.cos(p) * math.cos(y), math.cos(p) * math.sin(y), -math.sin(p)], atol=1e-3
        )


@pytest.mark.parametrize(
    "pitch_deg, yaw_deg, device",
    [(-100.0, NAN, 0), (45.0, NAN, 0), (math.inf, NAN, 0), (-40.0, math.inf, 0), (-40.0, NAN, 99)],
)
def test_out_of_range_or_infinite_angles_or_another_device_are_denied(pitch_deg, yaw_deg, device):
    with gimbal_sitl() as ls:
        ls.run(None, 0.1)
        ls.conn.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0, pitch_deg, yaw_deg, NAN, NAN, 0, 0, device
        )
        assert ls.ack(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW).result == mavlink.MAV_RESULT_DENIED
        ls.conn.mav.gimbal_manager_set_pitchyaw_send(
            1, 1, 0, device, math.radians(pitch_deg), math.radians(yaw_deg), NAN, NAN
        )
        assert math.degrees(pitch_of(ls.statuses(0.3)[-1])) == pytest.approx(-90.0, abs=0.1)  # still down


def test_unknown_commands_to_the_device_are_unsupported_and_only_the_manager_drives_it():
    with gimbal_sitl() as ls:
        ls.run(None, 0.1)
        for cmd in (mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, mavlink.MAV_CMD_DO_MOUNT_CONTROL):
            ls.conn.mav.command_long_send(1, 154, cmd, 0, 0, 0, 0, 0, 0, 0, 0)
            assert ls.ack(cmd, src=GIMBAL).result == mavlink.MAV_RESULT_UNSUPPORTED
        # a REQUEST_MESSAGE for something the device does not have
        ls.conn.mav.command_long_send(1, 154, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, NAN, 0, 0, 0, 0, 0, 0)
        assert ls.ack(mavlink.MAV_CMD_REQUEST_MESSAGE, src=GIMBAL).result == mavlink.MAV_RESULT_UNSUPPORTED
        # GIMBAL_DEVICE_SET_ATTITUDE straight from the companion: a device obeys its manager only
        q = [math.cos(math.radians(-15)), 0.0, math.sin(math.radians(-15)), 0.0]  # pitch -30 deg
        ls.conn.mav.gimbal_device_set_attitude_send(
            1, 154, mavlink.GIMBAL_DEVICE_FLAGS_PITCH_LOCK, q, NAN, NAN, NAN
        )
        assert math.degrees(pitch_of(ls.statuses(0.5)[-1])) == pytest.approx(-90.0, abs=0.1)


def test_without_the_gimbal_the_autopilot_has_no_gimbal_manager():
    with gimbal_sitl('[camera]\nmount = "fixed"\n') as ls:
        seen = ls.run(None, 1.5)
        assert not [m for m in seen if m.get_srcComponent() == 154]
        ls.conn.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0, -30.0, NAN, NAN, NAN, 0, 0, 0
        )
        assert ls.ack(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW).result == mavlink.MAV_RESULT_UNSUPPORTED
        cam = camera_information(ls)
        assert cam.get_type() == "CAMERA_INFORMATION" and cam.gimbal_device_id == 0


def test_an_unknown_mount_is_refused_naming_file_and_key():
    from missionfile import MissionFileError
    from sitl.camera_config import load_camera_config

    with pytest.raises(MissionFileError, match=r"bad\.toml.*\[camera\] mount.*fixed.*gimbal"):
        load_camera_config(loads('[camera]\nmount = "wobbly"\n', "bad.toml"))
