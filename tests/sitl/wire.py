"""Test helper: a message as the SITL receives it, through pymavlink's real framing."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink


def received(msg: mavlink.MAVLink_message, sysid: int = 255, compid: int = 190) -> mavlink.MAVLink_message:
    """``msg`` packed by a sender (sysid, compid) and decoded again: source ids, decoded text fields."""
    sender = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(sender)))
