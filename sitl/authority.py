"""Who may change what on the SITL when the link is not signed (pure).

Without MAVLink 2 signing anyone on loopback can talk to the autopilot; the SITL then still
refuses the two requests that let a stranger blind or re-tune the vehicle for its rightful
peers (docs/SIGNING.md "Without signing"):

- **SET_MESSAGE_INTERVAL** (511) on HEARTBEAT is refused with FAILED, as PX4 1.16 answers it
  (a 10 Hz request was answered FAILED and the heartbeat stayed at 1 Hz), except interval 0
  ("the default"), which changes nothing.  Stopping or slowing below :data:`MIN_CONTROL_RATE_HZ`
  the control stream, ATTITUDE on the offboard link (the lockstep tick), is DENIED to anyone but
  the companion (1/191) whose stream it is.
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


def interval_refusal(msg_id: int, interval_us: float, src: Source, *, offboard_link: bool) -> int | None:
    """The MAV_RESULT refusing a SET_MESSAGE_INTERVAL, or None if it may go ahead.

    ``interval_us`` as in the command: -1 stops, 0 restores the default, > 0 sets the interval.
    """
    if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
        return None if interval_us == 0 else mavlink.MAV_RESULT_FAILED
    if offboard_link and msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE and src != COMPANION:
        stops = interval_us == -1 or interval_us > 1e6 / MIN_CONTROL_RATE_HZ
        if stops:
            return mavlink.MAV_RESULT_DENIED
    return None
