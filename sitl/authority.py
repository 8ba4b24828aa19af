"""Who may change what on the SITL when the link is not signed (pure).

Without MAVLink 2 signing anyone on loopback can talk to the autopilot; the SITL then still
refuses the two requests that let a stranger blind or re-tune the vehicle for its rightful
peers (docs/SIGNING.md "Without signing"):

- **SET_MESSAGE_INTERVAL** (511) on HEARTBEAT is refused with FAILED, as PX4 1.16 answers it
  (a 10 Hz request was answered FAILED and the heartbeat stayed at 1 Hz), except interval 0
  ("the default"), which changes nothing.  Stopping or slowing below :data:`MIN_CONTROL_RATE_HZ`
  the control stream, ATTITUDE on the offboard link (the lockstep tick), is DENIED to anyone but
  the companion (1/191) whose stream it is, and a stranger (neither a ground station nor the
  companion) may change no stream at all (only restore a default).
- **PARAM_SET** is taken only from a ground station (system 255, or a system that has sent a
  HEARTBEAT of type GCS) or from the companion (1/191).

Identities are the MAVLink source (system, component) of the request.
"""

from __future__ import annotations

from sitl.mav import mavlink

#: The companion computer's identity (docs/CONTRACTS.md "Wire identities").
COMPANION = (1, 191)
#: The ground station's conventional system id (QGroundControl, MAVProxy, MAVSDK as a GCS).
GCS_SYSID = 255
#: Below this rate the control stream counts as stopped.
MIN_CONTROL_RATE_HZ = 10.0

Source = tuple[int, int]


def is_ground_station(src: Source, gcs_sysids: frozenset[int]) -> bool:
    """System 255, or a system that has sent a GCS-type HEARTBEAT."""
    return src[0] == GCS_SYSID or src[0] in gcs_sysids


def may_set_param(src: Source, gcs_sysids: frozenset[int]) -> bool:
    """PARAM_SET is taken from a ground station or the companion only."""
    return src == COMPANION or is_ground_station(src, gcs_sysids)


#: why a SET_MESSAGE_INTERVAL was refused (the bad-input reasons of the STOP event)
STRANGER_INTERVAL = "SET_MESSAGE_INTERVAL refused: not from a GCS or the companion"
STOPS_PEER_STREAM = "SET_MESSAGE_INTERVAL refused: would stop another peer's stream"


def interval_refusal(
    msg_id: int,
    interval_us: float,
    src: Source,
    *,
    offboard_link: bool,
    gcs_sysids: frozenset[int] = frozenset(),
) -> tuple[int, str] | None:
    """(the MAV_RESULT refusing a SET_MESSAGE_INTERVAL, why; "" for PX4's own answer), or None if
    it may go ahead.

    ``interval_us`` as in the command: -1 stops, 0 restores the default, > 0 sets the interval.
    A stranger (neither a ground station nor the companion) may only restore a default: the
    streams are the companion's and the ground station's (it could otherwise stop the position
    stream the companion flies on, as it could stop HEARTBEAT on real PX4).
    """
    if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
        return None if interval_us == 0 else (mavlink.MAV_RESULT_FAILED, "")
    if interval_us != 0 and src != COMPANION and not is_ground_station(src, gcs_sysids):
        return mavlink.MAV_RESULT_DENIED, STRANGER_INTERVAL
    if offboard_link and msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE and src != COMPANION:
        stops = interval_us == -1 or interval_us > 1e6 / MIN_CONTROL_RATE_HZ
        if stops:
            return mavlink.MAV_RESULT_DENIED, STOPS_PEER_STREAM
    return None
