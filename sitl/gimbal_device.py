"""The gimbal on the wire (MAVLink gimbal protocol v2): the device 1/154 and the autopilot's manager.

Device (system 1, component 154, MAV_COMP_ID_GIMBAL), a tick participant of the SITL:

- HEARTBEAT (MAV_TYPE_GIMBAL, MAV_AUTOPILOT_INVALID) at 1 Hz;
- GIMBAL_DEVICE_ATTITUDE_STATUS at ``[camera.gimbal] status_rate_hz`` (50 Hz by default),
  broadcast, ``time_boot_ms`` the sim time of the tick: ``q`` in the vehicle frame with
  ``flags`` = ROLL_LOCK | PITCH_LOCK | YAW_IN_VEHICLE_FRAME (roll and pitch are held relative to
  the horizon, yaw follows the vehicle), ``delta_yaw`` the vehicle's heading, so that
  q_earth = q_delta_yaw * q (the message's definition); angular velocities NaN (unknown),
  ``gimbal_device_id`` 0 (the device has a component of its own);
- MAV_CMD_REQUEST_MESSAGE (512) for GIMBAL_DEVICE_INFORMATION (283): COMMAND_ACK ACCEPTED, then
  the information (hardware limits in rad, capability flags: roll and pitch axes with lock,
  yaw follow); any other command addressed to 1/154 is answered MAV_RESULT_UNSUPPORTED (an
  unknown broadcast one is left to the components that know it);
- GIMBAL_DEVICE_SET_ATTITUDE is obeyed only from its manager (1/1; the spec: a device acts on
  its manager alone), with roll and pitch read from ``q`` (earth frame) and yaw ignored.

Manager (the autopilot, 1/1, as PX4's ``gimbal`` module is): the SITL hands it the gimbal
manager messages addressed to the autopilot (``takes_for_autopilot``), and it forwards what it
accepts to its device:

- MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW (1000), COMMAND_LONG or COMMAND_INT: param1 pitch (deg,
  positive up, relative to the horizon; NaN: keep), param2 yaw (deg, right of the heading; NaN
  or 0: none). Without a yaw the camera holds that pitch with its roll level; with one (this
  gimbal has no yaw axis) the optical axis is pointed along that direction through the roll
  joint, as far as the joints reach. param7 gimbal device id (0 or 154). ACCEPTED, or DENIED
  for a pitch outside what the device can hold level ([max(-90, pitch_min), min(90, pitch_max)]
  deg), a non-finite pitch or yaw other than NaN, or another device id. Rates (param3, param4) and
  flags (param5) are not acted on;
- GIMBAL_MANAGER_SET_PITCHYAW (287), the high-rate form (rad, no acknowledgement): the same
  checks; a refused one is counted and dropped;
- MAV_CMD_REQUEST_MESSAGE for GIMBAL_MANAGER_INFORMATION (280): ACCEPTED and the information
  (``gimbal_device_id`` 154, earth-frame limits).

What PX4 does that this does not: sitl/gimbal.py's module docstring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl.camera import quat_to_matrix
from sitl.gimbal import (
    GimbalCommand,
    GimbalState,
    euler_zyx,
    r_ned_cam,
    step,
    vehicle_frame_status,
)
from sitl.gimbal_config import GimbalConfig
from sitl.mav import mavlink

HEARTBEAT_PERIOD_S = 1.0
GIMBAL_COMPID = mavlink.MAV_COMP_ID_GIMBAL
STATUS_FLAGS = (
    mavlink.GIMBAL_DEVICE_FLAGS_ROLL_LOCK
    | mavlink.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
    | mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
)
DEVICE_CAPS = (
    mavlink.GIMBAL_DEVICE_CAP_FLAGS_HAS_ROLL_AXIS
    | mavlink.GIMBAL_DEVICE_CAP_FLAGS_HAS_ROLL_LOCK
    | mavlink.GIMBAL_DEVICE_CAP_FLAGS_HAS_PITCH_AXIS
    | mavlink.GIMBAL_DEVICE_CAP_FLAGS_HAS_PITCH_LOCK
    | mavlink.GIMBAL_DEVICE_CAP_FLAGS_HAS_YAW_FOLLOW
)
MANAGER_CAPS = (
    mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_ROLL_AXIS
    | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_ROLL_LOCK
    | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS
    | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_LOCK
    | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_FOLLOW
)
_NO_YAW_TOL_RAD = 1e-4


def _ms(t_s: float) -> int:
    return max(0, round(t_s * 1000.0)) & 0xFFFFFFFF


def _ack(msg: Any, result: int) -> mavlink.MAVLink_command_ack_message:
    return mavlink.MAVLink_command_ack_message(
        int(msg.command), result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
    )


@dataclass(slots=True)
class GimbalCounters:
    statuses: int = 0
    commands_accepted: int = 0
    commands_refused: int = 0
    foreign_set_attitude: int = 0  # GIMBAL_DEVICE_SET_ATTITUDE not from the manager: ignored


def pitch_range_rad(cfg: GimbalConfig) -> tuple[float, float]:
    """The earth-frame pitch the device can hold with the vehicle level (rad)."""
    lo, hi = cfg.pitch_limits_rad
    return max(-math.pi / 2, lo), min(math.pi / 2, hi)


def pitchyaw_refusal(cfg: GimbalConfig, pitch_rad: float, yaw_rad: float) -> str | None:
    """Why a pitch/yaw request cannot be obeyed (None: it can). NaN means "keep" for either."""
    if not math.isnan(pitch_rad):
        lo, hi = pitch_range_rad(cfg)
        if not math.isfinite(pitch_rad):
            return "pitch not finite"
        if not lo - 1e-9 <= pitch_rad <= hi + 1e-9:
            return f"pitch {math.degrees(pitch_rad):.1f} deg outside [{math.degrees(lo):.0f}, {math.degrees(hi):.0f}]"
    if math.isinf(yaw_rad):
        return "yaw not finite"
    return None


class GimbalDevice:
    """Component 1/154: see the module docstring. The camera reads its attitude with :meth:`r_ned_cam_at`."""

    sysid = 1
    compid = GIMBAL_COMPID

    def __init__(self, cfg: GimbalConfig) -> None:
        self.cfg = cfg
        self.state = GimbalState()
        self.command = GimbalCommand()
        self.counters = GimbalCounters()
        self._t_s: float | None = None
        self._r_ned_frd = np.eye(3)
        self._last_heartbeat_t_s: float | None = None
        self._next_status_t_s = 0.0

    # ------------------------------------------------------------------ the model
    def advance(self, t_s: float, world: Any) -> None:
        """Step the joints to t_s with the vehicle attitude of ``world`` (idempotent for one t_s)."""
        if self._t_s is not None and t_s <= self._t_s:
            return
        veh = getattr(world, "vehicle", world)
        q = getattr(veh, "q_wxyz", None) or veh.q
        r = quat_to_matrix(q)
        dt = 0.0 if self._t_s is None else t_s - self._t_s
        self.state = step(self.cfg, self.state, self.command, r, dt)
        self._r_ned_frd = r
        self._t_s = t_s

    def r_ned_cam_at(self, t_s: float, world: Any) -> np.ndarray:
        """R_C^I of the camera at t_s (OpenCV camera axes): the renderer's attitude."""
        self.advance(t_s, world)
        return r_ned_cam(self._r_ned_frd, self.state)

    def set_command(self, cmd: GimbalCommand) -> None:
        self.command = cmd

    @property
    def t_s(self) -> float:
        return self._t_s or 0.0

    # ------------------------------------------------------------------ wire
    def status(self) -> mavlink.MAVLink_gimbal_device_attitude_status_message:
        q, delta_yaw = vehicle_frame_status(self._r_ned_frd, self.state)
        nan = float("nan")
        return mavlink.MAVLink_gimbal_device_attitude_status_message(
            0, 0, _ms(self.t_s), STATUS_FLAGS, list(q), nan, nan, nan, 0, delta_yaw, nan, 0
        )

    def information(self) -> mavlink.MAVLink_gimbal_device_information_message:
        lo_r, hi_r = self.cfg.roll_limits_rad
        lo_p, hi_p = self.cfg.pitch_limits_rad
        return mavlink.MAVLink_gimbal_device_information_message(
            _ms(self.t_s),
            b"deckland",
            b"sitl-2axis",
            b"",
            1,
            1,
            154,
            DEVICE_CAPS,
            0,
            lo_r,
            hi_r,
            lo_p,
            hi_p,
            0.0,
            0.0,
            0,
            0,
        )

    def on_tick(self, t_s: float, world: Any) -> list[mavlink.MAVLink_message]:
        self.advance(t_s, world)
        out: list[mavlink.MAVLink_message] = []
        if self._last_heartbeat_t_s is None or t_s - self._last_heartbeat_t_s >= HEARTBEAT_PERIOD_S - 1e-9:
            self._last_heartbeat_t_s = t_s
            out.append(
                mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_GIMBAL, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
                )
            )
        if t_s >= self._next_status_t_s - 1e-9:
            period = 1.0 / self.cfg.status_rate_hz
            while self._next_status_t_s <= t_s + 1e-9:
                self._next_status_t_s += period
            out.append(self.status())
            self.counters.statuses += 1
        return out

    def handle(self, msg: Any) -> list[mavlink.MAVLink_message] | None:
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if getattr(msg, "target_component", 0) not in (0, self.compid):
                return None
            wants_info = (
                int(msg.command) == mavlink.MAV_CMD_REQUEST_MESSAGE
                and math.isfinite(msg.param1)
                and int(msg.param1) == mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_INFORMATION
            )
            if wants_info:
                return [_ack(msg, mavlink.MAV_RESULT_ACCEPTED), self.information()]
            if msg.target_component == 0:
                return []  # a broadcast command we do not know: the components that do answer it
            return [_ack(msg, mavlink.MAV_RESULT_UNSUPPORTED)]
        if kind == "GIMBAL_DEVICE_SET_ATTITUDE":
            if (msg.get_srcSystem(), msg.get_srcComponent()) != (1, 1):
                self.counters.foreign_set_attitude += 1
                return None
            self.set_attitude(msg.q)
        return None

    def set_attitude(self, q_wxyz: Any) -> bool:
        """GIMBAL_DEVICE_SET_ATTITUDE's q: roll and pitch (earth frame) taken, yaw ignored; NaN q: none."""
        q = [float(c) for c in q_wxyz]
        if not all(math.isfinite(c) for c in q) or sum(c * c for c in q) < 1e-6:
            return False
        roll, pitch, _ = euler_zyx(quat_to_matrix(q))
        self.set_command(GimbalCommand(roll, pitch))
        return True


class GimbalManager:
    """The autopilot's gimbal manager (1/1) for one device: see the module docstring."""

    sysid = 1
    compid = 1

    def __init__(self, device: GimbalDevice) -> None:
        self.device = device

    def takes_for_autopilot(self, msg: Any) -> bool:
        """Whether a message addressed to the autopilot is the gimbal manager's to answer."""
        kind = msg.get_type()
        if kind == "GIMBAL_MANAGER_SET_PITCHYAW":
            return True
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            cmd = int(msg.command)
            if cmd == mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW:
                return True
            return (
                cmd == mavlink.MAV_CMD_REQUEST_MESSAGE
                and math.isfinite(msg.param1)
                and int(msg.param1) == mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION
            )
        return False

    def on_tick(self, t_s: float, world: Any) -> list[mavlink.MAVLink_message]:
        return []

    def handle(self, msg: Any) -> list[mavlink.MAVLink_message] | None:
        if not self.takes_for_autopilot(msg):
            return None
        if msg.get_type() == "GIMBAL_MANAGER_SET_PITCHYAW":
            self._pitchyaw(float(msg.pitch), float(msg.yaw), int(msg.gimbal_device_id))
            return None
        if int(msg.command) == mavlink.MAV_CMD_REQUEST_MESSAGE:
            return [_ack(msg, mavlink.MAV_RESULT_ACCEPTED), self.information()]
        device_id = msg.z if msg.get_type() == "COMMAND_INT" else msg.param7
        ok = self._pitchyaw(
            math.radians(msg.param1),
            math.radians(msg.param2),
            int(device_id) if math.isfinite(device_id) else -1,
        )
        return [_ack(msg, mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED)]

    def _pitchyaw(self, pitch_rad: float, yaw_rad: float, device_id: int) -> bool:
        dev = self.device
        refusal = pitchyaw_refusal(dev.cfg, pitch_rad, yaw_rad)
        if refusal is not None or device_id not in (0, dev.compid):
            dev.counters.commands_refused += 1
            return False
        pitch = dev.command.pitch_rad if math.isnan(pitch_rad) else pitch_rad
        if math.isnan(yaw_rad) or abs(yaw_rad) <= _NO_YAW_TOL_RAD:
            dev.set_command(GimbalCommand(0.0, pitch))  # forwarded: roll held level
        else:  # a 2-axis gimbal has no yaw axis: the direction is reached through the roll joint
            dev.set_command(GimbalCommand(0.0, pitch, yaw_rad))
        dev.counters.commands_accepted += 1
        return True

    def information(self) -> mavlink.MAVLink_gimbal_manager_information_message:
        cfg = self.device.cfg
        lo_p, hi_p = pitch_range_rad(cfg)
        lo_r, hi_r = cfg.roll_limits_rad
        return mavlink.MAVLink_gimbal_manager_information_message(
            _ms(self.device.t_s), MANAGER_CAPS, self.device.compid, lo_r, hi_r, lo_p, hi_p, 0.0, 0.0
        )
