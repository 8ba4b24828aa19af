"""The mission protocol (pure): this SITL holds no mission, fence or rally plan.

It flies no AUTO.MISSION (sitl/modes.py), so it keeps no plan and needs no state:
:func:`handle` maps one request to its replies, sent from the autopilot (1/1) on the link the
request came on, addressed back to the requester:

- MISSION_REQUEST_LIST: MISSION_COUNT of 0 items for the requested ``mission_type``
  (a ground station's download ends there);
- MISSION_CLEAR_ALL: MISSION_ACK ACCEPTED (there is nothing to clear);
- MISSION_COUNT (the start of an upload): MISSION_ACK UNSUPPORTED, so an upload ends at once.
"""

from __future__ import annotations

from sitl.mav import mavlink

#: The message types :func:`handle` answers.
MESSAGES = frozenset({"MISSION_REQUEST_LIST", "MISSION_CLEAR_ALL", "MISSION_COUNT"})


def handle(msg: mavlink.MAVLink_message) -> tuple[mavlink.MAVLink_message, ...]:
    """One mission request -> its replies."""
    mtype = msg.get_type()
    src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
    if mtype == "MISSION_REQUEST_LIST":
        return (mavlink.MAVLink_mission_count_message(src_sys, src_comp, 0, msg.mission_type),)
    if mtype not in MESSAGES:
        raise ValueError(f"missionservice.handle: {mtype} is not a mission request ({sorted(MESSAGES)})")
    result = mavlink.MAV_MISSION_ACCEPTED if mtype == "MISSION_CLEAR_ALL" else mavlink.MAV_MISSION_UNSUPPORTED
    return (mavlink.MAVLink_mission_ack_message(src_sys, src_comp, result, getattr(msg, "mission_type", 0)),)
