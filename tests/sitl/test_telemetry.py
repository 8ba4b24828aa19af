"""Telemetry scheduling (PX4 default rates, SET_MESSAGE_INTERVAL) and message content."""

from __future__ import annotations

import math
import random

import pymap3d
import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl import telemetry as tm
from sitl.modes import FlightMode

TICK_US = 10_000


def rates_over(schedule: tm.StreamSchedule, seconds: float) -> tuple[dict[int, float], list[tuple[int, ...]]]:
    counts: dict[int, int] = {}
    ticks = []
    for k in range(round(seconds * 1e6 / TICK_US)):
        schedule, ids = tm.due(schedule, k * TICK_US)
        ticks.append(ids)
        for i in ids:
            counts[i] = counts.get(i, 0) + 1
    return {i: n / seconds for i, n in counts.items()}, ticks


@pytest.mark.parametrize("kind", list(tm.LinkKind))
def test_default_rates_are_px4s(kind: tm.LinkKind) -> None:
    measured, _ = rates_over(tm.default_schedule(kind), 10.0)
    assert set(measured) == set(tm.DEFAULT_RATES_HZ[kind])
    for mid, hz in tm.DEFAULT_RATES_HZ[kind].items():
        assert measured[mid] == pytest.approx(hz, rel=0.02, abs=0.11), mavlink.mavlink_map[mid].msgname


def test_onboard_link_table_matches_px4_facts() -> None:
    r = tm.DEFAULT_RATES_HZ[tm.LinkKind.ONBOARD]
    assert r[tm.ID_ATTITUDE] == 100 and r[tm.ID_HIGHRES_IMU] == 50 and r[tm.ID_LOCAL_POSITION_NED] == 30
    assert r[tm.ID_DISTANCE_SENSOR] == 10 and r[tm.ID_GPS_RAW_INT] == 8 and r[tm.ID_SYS_STATUS] == 5
    g = tm.DEFAULT_RATES_HZ[tm.LinkKind.NORMAL]
    assert tm.ID_HIGHRES_IMU not in g and tm.ID_SYSTEM_TIME not in g and g[tm.ID_ATTITUDE] == 50


def test_attitude_is_always_last_in_a_tick() -> None:
    _, ticks = rates_over(tm.default_schedule(tm.LinkKind.ONBOARD), 2.0)
    for ids in ticks:
        assert ids[-1] == tm.ID_ATTITUDE
        assert tm.ID_ATTITUDE not in ids[:-1]


def test_set_interval_changes_stops_and_restores() -> None:
    s = tm.default_schedule(tm.LinkKind.ONBOARD)
    s, res = tm.set_interval(s, tm.ID_GPS_RAW_INT, 200_000, 0)  # 5 Hz
    assert res == mavlink.MAV_RESULT_ACCEPTED
    assert rates_over(s, 10.0)[0][tm.ID_GPS_RAW_INT] == pytest.approx(5.0, abs=0.11)
    s, res = tm.set_interval(s, tm.ID_GPS_RAW_INT, -1, 0)
    assert res == mavlink.MAV_RESULT_ACCEPTED
    assert tm.ID_GPS_RAW_INT not in rates_over(s, 2.0)[0]
    s, res = tm.set_interval(s, tm.ID_GPS_RAW_INT, 0, 0)  # 0 = default
    assert rates_over(s, 10.0)[0][tm.ID_GPS_RAW_INT] == pytest.approx(8.0, abs=0.11)
    # a message PX4 does not stream on the GCS link by default: 0 means "not streamed" there
    g = tm.default_schedule(tm.LinkKind.NORMAL)
    g, _ = tm.set_interval(g, tm.ID_HIGHRES_IMU, 100_000, 0)
    assert rates_over(g, 5.0)[0][tm.ID_HIGHRES_IMU] == pytest.approx(10.0, abs=0.21)
    g, _ = tm.set_interval(g, tm.ID_HIGHRES_IMU, 0, 0)
    assert tm.ID_HIGHRES_IMU not in rates_over(g, 2.0)[0]


def test_faster_than_the_tick_is_capped_at_the_tick_rate() -> None:
    s, _ = tm.set_interval(tm.default_schedule(tm.LinkKind.ONBOARD), tm.ID_LOCAL_POSITION_NED, 1000, 0)
    assert rates_over(s, 2.0)[0][tm.ID_LOCAL_POSITION_NED] == pytest.approx(100.0)


@pytest.mark.parametrize(
    ("mid", "interval"), [(9999, 1000), (tm.ID_ATTITUDE, math.nan), (tm.ID_ATTITUDE, -5)]
)
def test_bad_interval_requests_are_denied(mid: int, interval: float) -> None:
    s = tm.default_schedule(tm.LinkKind.ONBOARD)
    s2, res = tm.set_interval(s, mid, interval, 0)
    assert res == mavlink.MAV_RESULT_DENIED and s2 is s


def frame(**over) -> tm.TelemetryFrame:
    base = dict(
        t_us=1_234_567,
        armed=True,
        mode=FlightMode.OFFBOARD,
        system_status=mavlink.MAV_STATE_ACTIVE,
        landed_state=mavlink.MAV_LANDED_STATE_IN_AIR,
        q_wxyz=(1.0, 0.0, 0.0, 0.0),
        euler_rad=(0.1, -0.2, 3.0),
        rate_frd_rad_s=(0.01, 0.02, 0.03),
        p_local_ned_m=(1.0, 2.0, -3.0),
        v_ned_m_s=(0.5, -0.25, 0.1),
        lat_deg=47.397742,
        lon_deg=8.545594,
        alt_amsl_m=491.0,
        home_lat_deg=47.39774,
        home_lon_deg=8.54559,
        home_alt_amsl_m=488.0,
        gps=tm.GpsFix(47.397742, 8.545594, 491.0, (0.5, -0.25, 0.1)),
        accel_frd_m_s2=(0.0, 0.0, -9.8),
        gyro_frd_rad_s=(0.01, 0.02, 0.03),
        baro_alt_amsl_m=491.0,
        range_m=3.0,
    )
    base.update(over)
    return tm.TelemetryFrame(**base)


def roundtrip(msg):
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(mavlink.MAVLink(None, 1, 1))))


def test_messages_carry_sim_time_and_units() -> None:
    f = frame()
    att = roundtrip(tm.build(tm.ID_ATTITUDE, f))
    assert att.time_boot_ms == 1235 and att.yaw == pytest.approx(3.0)
    gpi = roundtrip(tm.build(tm.ID_GLOBAL_POSITION_INT, f))
    assert gpi.relative_alt == 3000 and (gpi.vx, gpi.vy, gpi.vz) == (50, -25, 10)
    assert gpi.hdg == round(math.degrees(3.0) * 100)
    lpn = roundtrip(tm.build(tm.ID_LOCAL_POSITION_NED, f))
    assert (lpn.x, lpn.y, lpn.z) == pytest.approx((1.0, 2.0, -3.0))
    ds = roundtrip(tm.build(tm.ID_DISTANCE_SENSOR, f))
    assert ds.orientation == 25 and ds.current_distance == 300
    hb = roundtrip(tm.build(tm.ID_HEARTBEAT, f))
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode) == (2, 12, 157, 0x00060000)
    ss = roundtrip(tm.build(tm.ID_SYS_STATUS, f))
    assert ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    ss_bad = roundtrip(tm.build(tm.ID_SYS_STATUS, frame(prearm_ok=False)))
    assert not ss_bad.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    ext = roundtrip(tm.build(tm.ID_EXTENDED_SYS_STATE, f))
    assert ext.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    imu = roundtrip(tm.build(tm.ID_HIGHRES_IMU, f))
    assert imu.time_usec == 1_234_567 and imu.zacc == pytest.approx(-9.8)
    av = roundtrip(tm.build(tm.ID_AUTOPILOT_VERSION, f))
    assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.flight_sw_version >> 24 == 1 and (av.flight_sw_version >> 16) & 0xFF == 16


def test_a_tumbling_crashed_vehicle_still_packs() -> None:
    f = frame(
        v_ned_m_s=(1e6, -1e6, math.nan),
        euler_rad=(math.inf, math.nan, -math.inf),
        lat_deg=math.nan,
        range_m=None,
        gps=tm.GpsFix(math.nan, math.inf, -1e12, (1e9, 0.0, 0.0)),
        battery_voltage_v=math.nan,
        baro_alt_amsl_m=1e9,
    )
    for mid in tm.BUILDERS:
        roundtrip(tm.build(mid, f))
    gpi = roundtrip(tm.build(tm.ID_GLOBAL_POSITION_INT, f))
    assert gpi.vx == 32767 and gpi.vy == -32768 and gpi.hdg == 65535
    ds = roundtrip(tm.build(tm.ID_DISTANCE_SENSOR, f))
    assert ds.signal_quality == 1 and ds.current_distance > ds.max_distance


def test_statustext_is_cut_to_50_bytes() -> None:
    st = roundtrip(tm.statustext(mavlink.MAV_SEVERITY_WARNING, "x" * 80))
    assert st.text == "x" * 50


def test_local_geodetic_agrees_with_pymap3d() -> None:
    lat0, lon0, alt0 = 47.397742, 8.545594, 488.0
    geo = tm.LocalGeodetic(lat0, lon0, alt0)
    rnd = random.Random(3)
    p = [0.0, 0.0, 0.0]
    for _ in range(3000):  # a random walk, like a flight, plus jumps
        if rnd.random() < 0.01:
            p = [rnd.uniform(-2000, 2000), rnd.uniform(-2000, 2000), rnd.uniform(-100, 2)]
        p = [p[0] + rnd.gauss(0, 0.5), p[1] + rnd.gauss(0, 0.5), p[2] + rnd.gauss(0, 0.1)]
        lat, lon, alt = geo.to_geodetic(tuple(p))
        elat, elon, ealt = pymap3d.ned2geodetic(*p, lat0, lon0, alt0)
        n, e, d = pymap3d.geodetic2ned(lat, lon, alt, elat, elon, ealt)
        assert math.sqrt(n * n + e * e + d * d) < 1e-3
    assert all(math.isnan(x) for x in geo.to_geodetic((math.nan, 0.0, 0.0)))
