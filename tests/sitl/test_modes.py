"""PX4 mode encoding: every mode the SITL reports reads back correctly through pymavlink."""

from __future__ import annotations

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from sitl.modes import (
    BASE_MODE_ARMED,
    BASE_MODE_DISARMED,
    FlightMode,
    base_mode,
    mode_from_custom_mode,
    mode_from_main_sub,
)

# docs/PX4-BEHAVIOUR.md "Identity and modes": custom_mode values measured on PX4 1.16 SITL.
MEASURED_CUSTOM_MODE = {
    FlightMode.MANUAL: 0x00010000,
    FlightMode.ALTCTL: 0x00020000,
    FlightMode.POSCTL: 0x00030000,
    FlightMode.OFFBOARD: 0x00060000,
    FlightMode.AUTO_TAKEOFF: 0x02040000,
    FlightMode.AUTO_LOITER: 0x03040000,
    FlightMode.AUTO_RTL: 0x05040000,
    FlightMode.AUTO_LAND: 0x06040000,
}


@pytest.mark.parametrize("mode", list(FlightMode))
def test_custom_mode_matches_px4_measurement(mode: FlightMode) -> None:
    assert mode.custom_mode == MEASURED_CUSTOM_MODE[mode]


@pytest.mark.parametrize("mode", list(FlightMode))
@pytest.mark.parametrize("armed", [False, True])
def test_pymavlink_reads_every_mode_back(mode: FlightMode, armed: bool) -> None:
    hb = mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base_mode(armed), mode.custom_mode, 3, 3
    )
    assert mavutil.mode_string_v10(hb) == mode.value
    assert mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode) == mode.value


@pytest.mark.parametrize("mode", list(FlightMode))
def test_do_set_mode_params_from_pymavlink_map_select_the_mode(mode: FlightMode) -> None:
    """What pymavlink's set_mode_px4 would send (px4_map) selects that mode here."""
    base, main, sub = mavutil.px4_map[mode.value]
    assert base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert mode_from_main_sub(main, sub) is mode
    assert mode_from_custom_mode(mode.custom_mode) is mode


def test_base_mode_is_29_disarmed_157_armed() -> None:
    assert BASE_MODE_DISARMED == 29 and base_mode(False) == 29
    assert BASE_MODE_ARMED == 157 and base_mode(True) == 157
    assert base_mode(True) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def test_main_modes_without_sub_modes_ignore_the_sub_mode() -> None:
    assert mode_from_main_sub(6, 7) is FlightMode.OFFBOARD
    assert mode_from_main_sub(3, 1) is FlightMode.POSCTL


def test_unknown_modes_are_none() -> None:
    assert mode_from_main_sub(4, 4) is None  # AUTO.MISSION is not flown here
    assert mode_from_main_sub(4, 0) is None
    assert mode_from_main_sub(99, 0) is None
    assert mode_from_custom_mode(0) is None


def test_px4_names() -> None:
    assert FlightMode.AUTO_LOITER.px4_name == "AUTO.LOITER"
    assert FlightMode.OFFBOARD.px4_name == "OFFBOARD"
