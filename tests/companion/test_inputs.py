"""Folding received MAVLink into what the companion knows: autopilot time, freshness, eq. (1) from two GPS fixes."""

import math

import pymap3d
import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion import inputs as inp

LAT0, LON0, ALT0 = 47.397742, 8.545594, 488.0


def wire(msg, sysid=1, compid=1):
    """Pack and decode through real MAVLink 2 framing, as the link would."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(mav)))


def attitude(t_ms, roll=0.0, pitch=0.0, yaw=0.0):
    return wire(mavlink.MAVLink_attitude_message(t_ms, roll, pitch, yaw, 0.0, 0.0, 0.0))


def gpi(t_ms, n, e, d, v=(0.0, 0.0, 0.0), sysid=1):
    lat, lon, alt = pymap3d.ned2geodetic(n, e, d, LAT0, LON0, ALT0)
    return wire(
        mavlink.MAVLink_global_position_int_message(
            t_ms, round(lat * 1e7), round(lon * 1e7), round(alt * 1000), 0,
            round(v[0] * 100), round(v[1] * 100), round(v[2] * 100), 0,
        ),
        sysid=sysid,
    )  # fmt: skip


def test_autopilot_time_comes_from_the_messages_and_never_goes_back():
    s = inp.fold(inp.InputState(), attitude(1500))
    assert s.t_s == 1.5
    s = inp.fold(s, attitude(1200))
    assert s.t_s == 1.5


def test_relative_position_from_two_gps_fixes_is_platform_minus_vehicle():
    s = inp.InputState()
    s = inp.fold(s, attitude(1000))
    s = inp.fold(s, gpi(1000, 3.0, -4.0, 0.0, sysid=2))  # platform
    s = inp.fold(s, gpi(1000, -1.0, 2.0, -2.5))  # vehicle, 2.5 m above the origin
    p = inp.relative_gps_ned_m(s, inp.Freshness())
    assert p == pytest.approx((4.0, -6.0, 2.5), abs=0.02)  # 1e-7 deg and mm quantisation


def test_platform_fix_is_carried_forward_with_its_own_velocity():
    s = inp.fold(inp.InputState(), attitude(1000))
    s = inp.fold(s, gpi(1000, 0.0, 0.0, 0.0, v=(2.0, 0.0, 0.0), sysid=2))
    s = inp.fold(s, attitude(1100))
    s = inp.fold(s, gpi(1100, 0.0, 0.0, 0.0))
    p = inp.relative_gps_ned_m(s, inp.Freshness())
    assert p[0] == pytest.approx(0.2, abs=0.02)


def test_stale_sources_read_as_missing_and_land_auth_expires_after_1_5_s():
    s = inp.fold(inp.InputState(), attitude(1000))
    s = inp.fold(s, wire(mavlink.MAVLink_named_value_int_message(1000, b"LAND_AUTH", 1), sysid=2))
    assert inp.chi(s, inp.Freshness())
    s = inp.fold(s, attitude(2400))
    assert inp.chi(s, inp.Freshness())
    s = inp.fold(s, attitude(2600))
    assert not inp.chi(s, inp.Freshness()), "no fresh LAND_AUTH for 1.5 s means refused"
    assert inp.platform_velocity_ned_m_s(s, inp.Freshness()) is None


def test_land_auth_from_the_vehicle_itself_is_not_the_platforms():
    s = inp.fold(
        inp.InputState(), wire(mavlink.MAVLink_named_value_int_message(0, b"LAND_AUTH", 1), sysid=1, compid=5)
    )
    assert not s.chi


def test_downward_range_is_converted_from_slant_to_vertical():
    roll, pitch = math.radians(20.0), math.radians(-10.0)
    s = inp.fold(inp.InputState(), attitude(1000, roll, pitch))
    ds = mavlink.MAVLink_distance_sensor_message(
        1000, 10, 4000, 300, mavlink.MAV_DISTANCE_SENSOR_LASER, 0, 25, 0
    )
    s = inp.fold(s, wire(ds))
    assert inp.height_m(s, inp.Freshness()) == pytest.approx(3.0 * math.cos(roll) * math.cos(pitch), abs=1e-6)


def test_heartbeat_mode_is_read_with_pymavlinks_px4_interpretation():
    custom = (4 << 16) | (3 << 24)  # AUTO.LOITER
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 157, custom, 4, 3)
    s = inp.fold(inp.InputState(), wire(hb))
    assert s.mode == "LOITER" and s.armed


def test_non_finite_attitude_is_refused():
    s = inp.fold(inp.InputState(), attitude(1000, 0.1))
    s2 = inp.fold(s, attitude(1010, float("nan")))
    assert s2.euler_rad == s.euler_rad
