"""PX4 flight modes and their wire encoding (HEARTBEAT custom_mode / base_mode).

PX4 packs its mode into HEARTBEAT.custom_mode as ``main << 16 | sub << 24``
(px4_custom_mode.h).  The (main, sub) pairs are taken from pymavlink's own table
``mavutil.px4_map`` so that the SITL and pymavlink's decoder
(``mavutil.interpret_px4_mode`` / ``mavutil.mode_string_v10``) cannot disagree;
tests/sitl/test_modes.py proves the round trip for every mode.
"""

from __future__ import annotations

import enum

from sitl.mav import mavlink, mavutil

#: base_mode PX4 reports: CUSTOM_MODE_ENABLED | AUTO | GUIDED | STABILIZE = 29 (docs/PX4-BEHAVIOUR.md).
BASE_MODE_DISARMED = (
    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
)
#: ... plus SAFETY_ARMED (128) when armed: 157.
BASE_MODE_ARMED = BASE_MODE_DISARMED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED


class FlightMode(enum.Enum):
    """The PX4 modes the SITL flies; the value is pymavlink's name for the mode."""

    MANUAL = "MANUAL"
    ALTCTL = "ALTCTL"
    POSCTL = "POSCTL"
    OFFBOARD = "OFFBOARD"
    AUTO_TAKEOFF = "TAKEOFF"
    AUTO_LOITER = "LOITER"
    AUTO_RTL = "RTL"
    AUTO_LAND = "LAND"

    @property
    def main_sub(self) -> tuple[int, int]:
        """PX4's (main mode, sub mode) numbers, from ``mavutil.px4_map``."""
        _, main, sub = mavutil.px4_map[self.value]
        return int(main), int(sub)

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode for this mode: ``main << 16 | sub << 24``."""
        main, sub = self.main_sub
        return (main << 16) | (sub << 24)

    @property
    def px4_name(self) -> str:
        """PX4's name for the mode as shown by QGroundControl/commander (e.g. ``AUTO.LOITER``)."""
        return _PX4_NAMES[self]


_PX4_NAMES = {
    FlightMode.MANUAL: "MANUAL",
    FlightMode.ALTCTL: "ALTCTL",
    FlightMode.POSCTL: "POSCTL",
    FlightMode.OFFBOARD: "OFFBOARD",
    FlightMode.AUTO_TAKEOFF: "AUTO.TAKEOFF",
    FlightMode.AUTO_LOITER: "AUTO.LOITER",
    FlightMode.AUTO_RTL: "AUTO.RTL",
    FlightMode.AUTO_LAND: "AUTO.LAND",
}

_BY_MAIN_SUB = {m.main_sub: m for m in FlightMode}


def mode_from_main_sub(main: int, sub: int) -> FlightMode | None:
    """The mode a DO_SET_MODE (param2 = main, param3 = sub) asks for, or None if not flown here.

    Modes without sub modes (POSCTL, OFFBOARD, ...) ignore ``sub`` as PX4 does.
    """
    mode = _BY_MAIN_SUB.get((main, sub))
    if mode is not None:
        return mode
    mode = _BY_MAIN_SUB.get((main, 0))
    if mode is not None and main != mavutil.PX4_CUSTOM_MAIN_MODE_AUTO:
        return mode
    return None


def mode_from_custom_mode(custom_mode: int) -> FlightMode | None:
    """Inverse of :attr:`FlightMode.custom_mode` (None for modes not flown here)."""
    return mode_from_main_sub((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


def base_mode(armed: bool) -> int:
    """HEARTBEAT.base_mode PX4 sends: 29 disarmed, 157 armed."""
    return BASE_MODE_ARMED if armed else BASE_MODE_DISARMED
