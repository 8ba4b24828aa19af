"""Near-deck loss of the companion ends safe: autopilot parameters set for the descent, restored after.

Measured (issue 9): killed 0.49 m above a deck moving at 5 m/s, the companion's last setpoint was
flown for COM_OF_LOSS_T = 1 s (the vehicle sank onto the deck) and then PX4's default loss action,
Position mode (COM_OBL_RC_ACT = 0), braked against the *ground* while the deck drove on: a crash.

PX4's offboard-loss actions (COM_OBL_RC_ACT): 0 Position, 1 Altitude, 2 Manual, 3 Return,
4 Land, 5 Hold, 6 Terminate, 7 Disarm. Every one but Return holds or descends over the ground
point where the loss happened, which the deck is leaving; Land and Hold would also sit on a deck
that moves. Return (AUTO.RTL) first climbs to RTL_RETURN_ALT above home, vertically, and then flies
home and lands there: the one action that climbs away from the deck, and home (the take-off
point) is a place to land that does not move. So during the descent the companion sets

    COM_OF_LOSS_T  = ``descent_offboard_loss_s`` (default 0.3 s: three times the setpoint gap a
                     healthy link shows, so that one late datagram does not trip it)
    COM_OBL_RC_ACT = 3 (Return)

by PARAM_SET at the DESCENT entry, after reading their values, and restores those values once the
vehicle has landed (or the descent is abandoned). Every PARAM_SET is repeated until the
autopilot's PARAM_VALUE shows the value (``DescentParams`` is the plan; the core sends).
``descent_offboard_loss_s = 0`` leaves the autopilot's parameters alone.
"""

from __future__ import annotations

import math
import struct

from pymavlink.dialects.v20 import common as mavlink

RETURN = 3  # COM_OBL_RC_ACT: Return (AUTO.RTL)
NAMES = ("COM_OF_LOSS_T", "COM_OBL_RC_ACT")
TYPES = {"COM_OF_LOSS_T": mavlink.MAV_PARAM_TYPE_REAL32, "COM_OBL_RC_ACT": mavlink.MAV_PARAM_TYPE_INT32}


def check(descent_offboard_loss_s: float, descent_loss_action: int) -> None:
    """Validate the two ``[companion.sequencer]`` keys (ValueError naming the key)."""
    if not (math.isfinite(descent_offboard_loss_s) and 0.0 <= descent_offboard_loss_s <= 60.0):
        raise ValueError(f"descent_offboard_loss_s must be in [0, 60] s (got {descent_offboard_loss_s})")
    if descent_loss_action not in (0, 1, 2, 3, 4, 5):
        raise ValueError(
            f"descent_loss_action must be a PX4 COM_OBL_RC_ACT value 0..5 (got {descent_loss_action})"
        )


def wanted(loss_s: float, action: int, descending: bool, original: dict[str, float]) -> dict[str, float]:
    """The values the parameters should have now: the descent's while descending, else the originals
    (only those known: a parameter never read is never written)."""
    if loss_s <= 0.0:
        return {}
    if descending:
        return {"COM_OF_LOSS_T": loss_s, "COM_OBL_RC_ACT": float(action)}
    return {k: v for k, v in original.items() if k in NAMES}


def same(name: str, a: float, b: float) -> bool:
    return abs(a - b) <= (1e-4 if TYPES[name] == mavlink.MAV_PARAM_TYPE_REAL32 else 0.5)


def param_set(name: str, value: float) -> mavlink.MAVLink_param_set_message:
    """PARAM_SET to 1/1; INT32 values bytewise in the float field, as PX4 expects."""
    ptype = TYPES[name]
    wire = (
        struct.unpack("<f", struct.pack("<i", int(value)))[0]
        if ptype == mavlink.MAV_PARAM_TYPE_INT32
        else value
    )
    return mavlink.MAVLink_param_set_message(1, 1, name.encode(), wire, ptype)


def decode_value(msg) -> float:
    """A PARAM_VALUE's number (INT32 bytewise)."""
    if msg.param_type == mavlink.MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
    return float(msg.param_value)
