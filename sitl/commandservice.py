"""The commands the SITL's shell answers (pure): message intervals and message requests.

COMMAND_LONG and COMMAND_INT are read alike by :func:`command_params` (param1..7; a
COMMAND_INT in a global frame carries degrees * 1e7 in x and y, turned into degrees).  The
commander's own commands (:data:`sitl.autopilot.COMMANDS`: arming, modes, takeoff, land, RTL)
go to :func:`sitl.autopilot.handle_command`; :func:`handle` answers the rest, as PX4 1.16:

- MAV_CMD_SET_MESSAGE_INTERVAL (511) changes the stream schedule of the link the command came
  on (:func:`sitl.telemetry.set_interval`), unless sitl/authority.py refuses it (a stranger
  stopping the control stream: DENIED and a ``BAD_INPUT`` event; HEARTBEAT: FAILED);
- MAV_CMD_REQUEST_MESSAGE (512) sends the requested message once after the ACK (DENIED for
  ids it cannot send, and for GLOBAL_POSITION_INT without a GPS fix);
- MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (520) sends AUTOPILOT_VERSION, MAV_CMD_GET_HOME_POSITION
  (410) HOME_POSITION, each after the ACK;
- anything else is UNSUPPORTED.

The replies are the COMMAND_ACK (to the command's source) and then the message it asked for,
if any; the shell sends each as a datagram of its own, from the autopilot (1/1).
"""

from __future__ import annotations

import math

from sitl import authority
from sitl import telemetry as tm
from sitl.effects import Effect, bad_input
from sitl.mav import mavlink

Params = tuple[float, float, float, float, float, float, float]

#: COMMAND_INT frames whose x, y are latitude and longitude in degrees * 1e7.
GLOBAL_FRAMES = frozenset(
    {
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink.MAV_FRAME_GLOBAL_INT,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)

#: What the one-shot requests send: command -> message id.
_ONE_SHOT = {
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: tm.ID_AUTOPILOT_VERSION,
    mavlink.MAV_CMD_GET_HOME_POSITION: tm.ID_HOME_POSITION,
}


def command_params(msg: mavlink.MAVLink_message) -> Params:
    """param1..7 of a COMMAND_LONG or COMMAND_INT (global x, y in degrees)."""
    if msg.get_type() == "COMMAND_INT":
        x, y = msg.x, msg.y
        if msg.frame in GLOBAL_FRAMES:
            x, y = x / 1e7, y / 1e7
        return (msg.param1, msg.param2, msg.param3, msg.param4, float(x), float(y), msg.z)
    return (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)


def ack(command: int, result: int, src: tuple[int, int]) -> mavlink.MAVLink_message:
    """COMMAND_ACK of ``command`` with MAV_RESULT ``result``, addressed to ``src``."""
    return mavlink.MAVLink_command_ack_message(command, result, 0, 0, src[0], src[1])


def handle(
    schedule: tm.StreamSchedule,
    msg: mavlink.MAVLink_message,
    frame: tm.TelemetryFrame,
    *,
    offboard_link: bool,
    gps_fix: bool,
    gcs_sysids: frozenset[int] = frozenset(),
) -> tuple[tm.StreamSchedule, tuple[mavlink.MAVLink_message, ...], tuple[Effect, ...]]:
    """A command for the shell -> (the link's schedule, replies, effects).

    ``schedule``: the stream schedule of the link the command came on; ``frame``: the telemetry
    of now (its ``t_us`` is the time a changed stream restarts from); ``offboard_link``: the
    command came on the offboard link; ``gps_fix``: the estimate has a GPS fix; ``gcs_sysids``:
    the systems that have sent a GCS-type HEARTBEAT (sitl/authority.py).
    """
    command = msg.command
    params = command_params(msg)
    src = (msg.get_srcSystem(), msg.get_srcComponent())
    effects: tuple[Effect, ...] = ()
    sent: tuple[mavlink.MAVLink_message, ...] = ()
    if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
        schedule, result, effects = _set_interval(
            schedule, params, src, frame.t_us, offboard_link, gcs_sysids
        )
    elif command == mavlink.MAV_CMD_REQUEST_MESSAGE:
        mid = int(params[0]) if math.isfinite(params[0]) else -1
        if mid in tm.REQUESTABLE_IDS and (gps_fix or mid != tm.ID_GLOBAL_POSITION_INT):
            result, sent = mavlink.MAV_RESULT_ACCEPTED, (tm.build(mid, frame),)
        else:
            result = mavlink.MAV_RESULT_DENIED
    elif command in _ONE_SHOT:
        result, sent = mavlink.MAV_RESULT_ACCEPTED, (tm.build(_ONE_SHOT[command], frame),)
    else:
        result = mavlink.MAV_RESULT_UNSUPPORTED
    return schedule, (ack(command, result, src), *sent), effects


def _set_interval(
    schedule: tm.StreamSchedule,
    params: Params,
    src: tuple[int, int],
    t_us: int,
    offboard_link: bool,
    gcs_sysids: frozenset[int],
) -> tuple[tm.StreamSchedule, int, tuple[Effect, ...]]:
    mid, interval_us = params[0], params[1]
    if not math.isfinite(mid) or not math.isfinite(interval_us):
        return schedule, mavlink.MAV_RESULT_DENIED, ()
    refusal = authority.interval_refusal(
        int(mid), interval_us, src, offboard_link=offboard_link, gcs_sysids=gcs_sysids
    )
    if refusal is None:
        schedule, result = tm.set_interval(schedule, int(mid), interval_us, t_us)
        return schedule, result, ()
    result, why = refusal
    if why:
        return schedule, result, (bad_input(why, msg_id=int(mid), source=list(src)),)
    return schedule, result, ()
