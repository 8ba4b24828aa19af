"""Telemetry: which messages are due on each link (PX4's default rates) and what they say.

Two pure parts:

- :class:`StreamSchedule` per link: the interval of every stream, PX4 1.16's defaults for the
  link's kind (measured, docs/PX4-BEHAVIOUR.md), changed by SET_MESSAGE_INTERVAL
  (:func:`set_interval`: -1 stops a stream, 0 restores the default, > 0 sets the interval in
  microseconds).  :func:`due` returns the streams due at a tick, ATTITUDE last (lockstep:
  ATTITUDE closes a tick, docs/CONTRACTS.md).  Times are integer microseconds, so schedules
  are exact and deterministic; a stream due every ``I`` us fires on the first tick at or after
  each multiple of ``I``, so its mean rate is exact even when ``I`` is not a multiple of the tick.
- :func:`build` makes the pymavlink message of a stream from a :class:`TelemetryFrame`
  (the autopilot's estimate and status at one instant).  Integers are clamped to their
  field's range, so a crashed, tumbling vehicle cannot make packing raise.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import pymap3d

from sitl.mav import mavlink
from sitl.modes import FlightMode, base_mode

Vec3 = tuple[float, float, float]

ID_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
ID_SYS_STATUS = mavlink.MAVLINK_MSG_ID_SYS_STATUS
ID_SYSTEM_TIME = mavlink.MAVLINK_MSG_ID_SYSTEM_TIME
ID_GPS_RAW_INT = mavlink.MAVLINK_MSG_ID_GPS_RAW_INT
ID_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
ID_ATTITUDE_QUATERNION = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
ID_LOCAL_POSITION_NED = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
ID_GLOBAL_POSITION_INT = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
ID_HIGHRES_IMU = mavlink.MAVLINK_MSG_ID_HIGHRES_IMU
ID_DISTANCE_SENSOR = mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR
ID_BATTERY_STATUS = mavlink.MAVLINK_MSG_ID_BATTERY_STATUS
ID_AUTOPILOT_VERSION = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
ID_HOME_POSITION = mavlink.MAVLINK_MSG_ID_HOME_POSITION
ID_EXTENDED_SYS_STATE = mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE


class LinkKind(enum.Enum):
    """PX4's MAVLink instance modes used by SITL's two links."""

    ONBOARD = "onboard"  # the API / offboard link (UDP 14540)
    NORMAL = "normal"  # the GCS link (UDP 14550)


# PX4 1.16 SITL, measured (docs/PX4-BEHAVIOUR.md "Default stream rates"), Hz.
DEFAULT_RATES_HZ: Mapping[LinkKind, Mapping[int, float]] = MappingProxyType(
    {
        LinkKind.ONBOARD: MappingProxyType(
            {
                ID_HEARTBEAT: 1.0,
                ID_SYSTEM_TIME: 1.0,
                ID_ATTITUDE: 100.0,
                ID_ATTITUDE_QUATERNION: 50.0,
                ID_GLOBAL_POSITION_INT: 50.0,
                ID_HIGHRES_IMU: 50.0,
                ID_LOCAL_POSITION_NED: 30.0,
                ID_DISTANCE_SENSOR: 10.0,
                ID_GPS_RAW_INT: 8.0,
                ID_SYS_STATUS: 5.0,
                ID_EXTENDED_SYS_STATE: 5.0,
                ID_BATTERY_STATUS: 0.5,
                ID_HOME_POSITION: 0.5,
            }
        ),
        LinkKind.NORMAL: MappingProxyType(
            {
                ID_HEARTBEAT: 1.0,
                ID_ATTITUDE: 50.0,
                ID_ATTITUDE_QUATERNION: 50.0,
                ID_GLOBAL_POSITION_INT: 50.0,
                ID_LOCAL_POSITION_NED: 50.0,
                ID_DISTANCE_SENSOR: 0.5,
                ID_GPS_RAW_INT: 5.0,
                ID_SYS_STATUS: 1.0,
                ID_EXTENDED_SYS_STATE: 1.0,
                ID_BATTERY_STATUS: 0.5,
                ID_HOME_POSITION: 0.5,
            }
        ),
    }
)

#: Every message a stream can carry (SET_MESSAGE_INTERVAL works for these on either link).
STREAMABLE_IDS: frozenset[int] = frozenset(DEFAULT_RATES_HZ[LinkKind.ONBOARD]) | frozenset(
    DEFAULT_RATES_HZ[LinkKind.NORMAL]
)
#: Messages REQUEST_MESSAGE (512) can produce once.
REQUESTABLE_IDS: frozenset[int] = STREAMABLE_IDS | {ID_AUTOPILOT_VERSION}

# Order within a tick: slow status first, ATTITUDE strictly last (lockstep contract).
_ORDER = (
    ID_HEARTBEAT,
    ID_SYSTEM_TIME,
    ID_SYS_STATUS,
    ID_EXTENDED_SYS_STATE,
    ID_BATTERY_STATUS,
    ID_HOME_POSITION,
    ID_GPS_RAW_INT,
    ID_GLOBAL_POSITION_INT,
    ID_LOCAL_POSITION_NED,
    ID_DISTANCE_SENSOR,
    ID_HIGHRES_IMU,
    ID_ATTITUDE_QUATERNION,
    ID_ATTITUDE,
)


def _interval_us(rate_hz: float) -> int:
    return max(1, round(1e6 / rate_hz))


@dataclass(frozen=True, slots=True)
class StreamSchedule:
    """One link's streams: ``(msg_id, interval_us, next_due_us)`` in tick order (ATTITUDE last).

    A stopped stream is absent.  ``min_next_us`` is the earliest due time (a quick "nothing due").
    """

    kind: LinkKind
    entries: tuple[tuple[int, int, int], ...]
    min_next_us: int

    @property
    def interval_us(self) -> Mapping[int, int]:
        return MappingProxyType({mid: iv for mid, iv, _ in self.entries})

    @property
    def next_us(self) -> Mapping[int, int]:
        return MappingProxyType({mid: n for mid, _, n in self.entries})


_RANK = {mid: i for i, mid in enumerate(_ORDER)}


def _schedule(kind: LinkKind, entries: list[tuple[int, int, int]]) -> StreamSchedule:
    entries.sort(key=lambda e: _RANK[e[0]])
    return StreamSchedule(kind, tuple(entries), min((e[2] for e in entries), default=2**62))


def default_schedule(kind: LinkKind, t_us: int = 0) -> StreamSchedule:
    """PX4's default streams for ``kind``, all due first at ``t_us``."""
    return _schedule(kind, [(mid, _interval_us(hz), t_us) for mid, hz in DEFAULT_RATES_HZ[kind].items()])


def due(schedule: StreamSchedule, t_us: int) -> tuple[StreamSchedule, tuple[int, ...]]:
    """The streams due at ``t_us`` (ATTITUDE last) and the schedule advanced past them.

    A stream that fired at ``n`` is next due at ``n + interval``; if the loop fell more than an
    interval behind, the stream restarts from ``t_us`` instead of bursting.
    """
    if t_us < schedule.min_next_us:
        return schedule, ()
    fired = []
    entries = []
    min_next = 2**62
    for mid, iv, n in schedule.entries:
        if n <= t_us:
            fired.append(mid)
            n += iv
            if n <= t_us:
                n = t_us + iv
        entries.append((mid, iv, n))
        if n < min_next:
            min_next = n
    return StreamSchedule(schedule.kind, tuple(entries), min_next), tuple(fired)


def set_interval(
    schedule: StreamSchedule, msg_id: int, interval_us: float, t_us: int
) -> tuple[StreamSchedule, int]:
    """MAV_CMD_SET_MESSAGE_INTERVAL on this link: the new schedule and the MAV_RESULT.

    ``interval_us``: -1 stops the stream, 0 restores PX4's default for the link (which may be
    "not streamed"), > 0 streams every ``interval_us`` microseconds (capped by the tick rate).
    Unknown message ids and non-finite or other negative intervals are DENIED.
    """
    if msg_id not in STREAMABLE_IDS:
        return schedule, mavlink.MAV_RESULT_DENIED
    if not math.isfinite(interval_us) or (interval_us < 0 and interval_us != -1):
        return schedule, mavlink.MAV_RESULT_DENIED
    entries = [e for e in schedule.entries if e[0] != msg_id]
    if interval_us == 0:
        default_hz = DEFAULT_RATES_HZ[schedule.kind].get(msg_id)
        if default_hz is not None:
            entries.append((msg_id, _interval_us(default_hz), t_us))
    elif interval_us > 0:
        entries.append((msg_id, max(1, round(interval_us)), t_us))
    return _schedule(schedule.kind, entries), mavlink.MAV_RESULT_ACCEPTED


def rate_hz(schedule: StreamSchedule, msg_id: int) -> float:
    """Configured rate of a stream (0 if stopped)."""
    iv = schedule.interval_us.get(msg_id)
    return 0.0 if iv is None else 1e6 / iv


# ------------------------------------------------------------------------------ geodesy
class LocalGeodetic:
    """NED (m, from a geodetic origin) -> WGS-84 (deg, deg, m AMSL), exact to < 1 mm, fast.

    ``pymap3d.ned2geodetic`` costs ~100 us per call (numpy scalars), too much at 50 Hz on two
    links.  This converter evaluates pymap3d exactly at a reference point and uses its local
    Jacobian (central differences of pymap3d, 1 m) within ``radius_m`` of that point; beyond it,
    it re-anchors at the new point with pymap3d.  The neglected second-order term is at most
    radius^2 / (2 R_earth) (0.2 mm at 50 m); tests/sitl/test_telemetry.py checks it against
    pymap3d.  Deterministic: the anchors depend only on the sequence of positions converted.
    """

    def __init__(self, lat0_deg: float, lon0_deg: float, alt0_m: float, radius_m: float = 50.0) -> None:
        self.origin = (lat0_deg, lon0_deg, alt0_m)
        self._radius_m = radius_m
        self._anchor(0.0, 0.0, 0.0)

    def _exact(self, n: float, e: float, d: float) -> tuple[float, float, float]:
        lat, lon, alt = pymap3d.ned2geodetic(n, e, d, *self.origin)
        return float(lat), float(lon), float(alt)

    def _anchor(self, n: float, e: float, d: float) -> None:
        self._ref = (n, e, d)
        self._ref_geo = self._exact(n, e, d)
        pn, mn = self._exact(n + 1.0, e, d), self._exact(n - 1.0, e, d)
        pe, me = self._exact(n, e + 1.0, d), self._exact(n, e - 1.0, d)
        pd, md = self._exact(n, e, d + 1.0), self._exact(n, e, d - 1.0)
        self._jac = tuple(
            tuple(0.5 * (a[i] - b[i]) for a, b in ((pn, mn), (pe, me), (pd, md))) for i in range(3)
        )

    def to_geodetic(self, p_ned_m: Vec3) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) of a NED point; non-finite input gives NaNs."""
        n, e, d = p_ned_m
        if not (math.isfinite(n) and math.isfinite(e) and math.isfinite(d)):
            return (math.nan, math.nan, math.nan)
        rn, re, rd = self._ref
        dn, de, dd = n - rn, e - re, d - rd
        if dn * dn + de * de + dd * dd > self._radius_m * self._radius_m:
            self._anchor(n, e, d)
            return self._ref_geo
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._jac
        lat0, lon0, alt0 = self._ref_geo
        return (
            lat0 + a0 * dn + a1 * de + a2 * dd,
            lon0 + b0 * dn + b1 * de + b2 * dd,
            alt0 + c0 * dn + c1 * de + c2 * dd,
        )


# ------------------------------------------------------------------------- message content
@dataclass(frozen=True, slots=True)
class GpsFix:
    """A GPS receiver reading (geodetic, WGS-84; velocity NED)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    vel_ned_m_s: Vec3
    fix_type: int = mavlink.GPS_FIX_TYPE_3D_FIX
    satellites: int = 16
    h_acc_m: float = 0.02
    v_acc_m: float = 0.04
    vel_acc_m_s: float = 0.02


#: What GPS_RAW_INT reports without a fix (``[sensors] gps_outages_s``): no position, no satellites.
NO_FIX = GpsFix(0.0, 0.0, 0.0, (0.0, 0.0, 0.0), mavlink.GPS_FIX_TYPE_NO_FIX, 0, 655.34, 655.34, 655.34)


@dataclass(frozen=True, slots=True)
class TelemetryFrame:
    """What the autopilot reports at one instant (its estimate, not the truth).

    Local position is NED relative to home (the boot position); geodetic values are WGS-84.
    """

    t_us: int
    armed: bool
    mode: FlightMode
    system_status: int
    landed_state: int
    q_wxyz: tuple[float, float, float, float]
    euler_rad: Vec3  # roll, pitch, yaw (ZYX)
    rate_frd_rad_s: Vec3
    p_local_ned_m: Vec3
    v_ned_m_s: Vec3
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    home_lat_deg: float
    home_lon_deg: float
    home_alt_amsl_m: float
    gps: GpsFix
    accel_frd_m_s2: Vec3
    gyro_frd_rad_s: Vec3
    baro_alt_amsl_m: float
    range_m: float | None  # downward rangefinder; None = no valid reading
    range_min_m: float = 0.1
    range_max_m: float = 40.0
    battery_remaining_pct: int = 100
    battery_voltage_v: float = 16.2
    prearm_ok: bool = True
    time_unix_us: int = 0

    @property
    def time_boot_ms(self) -> int:
        return round(self.t_us / 1000)


def _clamp_int(x: float, lo: int, hi: int, default: int = 0) -> int:
    if not math.isfinite(x):
        return default
    return lo if x < lo else hi if x > hi else round(x)


def _f(x: float) -> float:
    """A float that packs (NaN/inf are legal float32 on the wire; only huge values overflow)."""
    if -3.0e38 <= x <= 3.0e38:  # the common case in one comparison (False for NaN)
        return float(x)
    if math.isfinite(x):
        return math.copysign(3.0e38, x)
    return float(x)


def _i16(x: float) -> int:
    return _clamp_int(x, -32768, 32767)


def _i32(x: float) -> int:
    return _clamp_int(x, -(2**31), 2**31 - 1)


def _cdeg(yaw_rad: float) -> int:
    if not math.isfinite(yaw_rad):
        return 65535
    return round(math.degrees(yaw_rad) * 100.0) % 36000


# SYS_STATUS sensor bits the SITL has (gyro, accel, mag, baro, GPS, rangefinder, rate/attitude
# control, position control, motors, AHRS, battery, pre-arm check).
_S = mavlink
_SENSORS_PRESENT = (
    _S.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | _S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | _S.MAV_SYS_STATUS_SENSOR_3D_MAG
    | _S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | _S.MAV_SYS_STATUS_SENSOR_GPS
    | _S.MAV_SYS_STATUS_SENSOR_LASER_POSITION
    | _S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | _S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | _S.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | _S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | _S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | _S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | _S.MAV_SYS_STATUS_AHRS
    | _S.MAV_SYS_STATUS_SENSOR_BATTERY
    | _S.MAV_SYS_STATUS_PREARM_CHECK
)


def heartbeat(f: TelemetryFrame) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR,
        mavlink.MAV_AUTOPILOT_PX4,
        base_mode(f.armed),
        f.mode.custom_mode,
        f.system_status,
        3,
    )


def sys_status(f: TelemetryFrame) -> mavlink.MAVLink_message:
    health = _SENSORS_PRESENT if f.prearm_ok else _SENSORS_PRESENT & ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
    return mavlink.MAVLink_sys_status_message(
        _SENSORS_PRESENT,
        _SENSORS_PRESENT,
        health,
        250,
        _clamp_int(f.battery_voltage_v * 1000.0, 0, 65534),
        -1,
        _clamp_int(f.battery_remaining_pct, -1, 100),
        0,
        0,
        0,
        0,
        0,
        0,
    )


def system_time(f: TelemetryFrame) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_system_time_message(
        max(0, f.time_unix_us), _clamp_int(f.time_boot_ms, 0, 2**32 - 1)
    )


def gps_raw_int(f: TelemetryFrame) -> mavlink.MAVLink_message:
    g = f.gps
    vn, ve, _ = g.vel_ned_m_s
    speed = math.hypot(vn, ve)
    cog = _cdeg(math.atan2(ve, vn)) if speed > 0.2 else 65535
    return mavlink.MAVLink_gps_raw_int_message(
        f.t_us,
        g.fix_type,
        _i32(g.lat_deg * 1e7),
        _i32(g.lon_deg * 1e7),
        _i32(g.alt_amsl_m * 1000.0),
        _clamp_int(g.h_acc_m * 100.0 / 1.0, 0, 65534),  # eph ~ HDOP*100: report h_acc in cm
        _clamp_int(g.v_acc_m * 100.0, 0, 65534),
        _clamp_int(speed * 100.0, 0, 65534),
        cog,
        g.satellites,
        _i32(g.alt_amsl_m * 1000.0),
        _clamp_int(g.h_acc_m * 1000.0, 0, 2**32 - 1),
        _clamp_int(g.v_acc_m * 1000.0, 0, 2**32 - 1),
        _clamp_int(g.vel_acc_m_s * 1000.0, 0, 2**32 - 1),
        0,
        0,
    )


def attitude(f: TelemetryFrame) -> mavlink.MAVLink_message:
    r, p, y = f.euler_rad
    wx, wy, wz = f.rate_frd_rad_s
    return mavlink.MAVLink_attitude_message(f.time_boot_ms, _f(r), _f(p), _f(y), _f(wx), _f(wy), _f(wz))


def attitude_quaternion(f: TelemetryFrame) -> mavlink.MAVLink_message:
    w, x, y, z = f.q_wxyz
    wx, wy, wz = f.rate_frd_rad_s
    return mavlink.MAVLink_attitude_quaternion_message(
        f.time_boot_ms, _f(w), _f(x), _f(y), _f(z), _f(wx), _f(wy), _f(wz), [0.0, 0.0, 0.0, 0.0]
    )


def local_position_ned(f: TelemetryFrame) -> mavlink.MAVLink_message:
    x, y, z = f.p_local_ned_m
    vx, vy, vz = f.v_ned_m_s
    return mavlink.MAVLink_local_position_ned_message(
        f.time_boot_ms, _f(x), _f(y), _f(z), _f(vx), _f(vy), _f(vz)
    )


def global_position_int(f: TelemetryFrame) -> mavlink.MAVLink_message:
    vx, vy, vz = f.v_ned_m_s
    return mavlink.MAVLink_global_position_int_message(
        f.time_boot_ms,
        _i32(f.lat_deg * 1e7),
        _i32(f.lon_deg * 1e7),
        _i32(f.alt_amsl_m * 1000.0),
        _i32((f.alt_amsl_m - f.home_alt_amsl_m) * 1000.0),
        _i16(vx * 100.0),
        _i16(vy * 100.0),
        _i16(vz * 100.0),
        _cdeg(f.euler_rad[2]),
    )


def highres_imu(f: TelemetryFrame) -> mavlink.MAVLink_message:
    ax, ay, az = f.accel_frd_m_s2
    gx, gy, gz = f.gyro_frd_rad_s
    # ISA pressure at the baro altitude (hPa), for completeness of the message.
    pressure_hpa = (
        1013.25 * (1.0 - 2.25577e-5 * f.baro_alt_amsl_m) ** 5.25588 if f.baro_alt_amsl_m < 40000 else 0.0
    )
    return mavlink.MAVLink_highres_imu_message(
        f.t_us,
        _f(ax),
        _f(ay),
        _f(az),
        _f(gx),
        _f(gy),
        _f(gz),
        0.21,
        0.0,
        0.43,  # a plausible magnetic field (gauss) near Zurich
        _f(pressure_hpa),
        0.0,
        _f(f.baro_alt_amsl_m),
        20.0,
        0x1FFF,
        0,
    )


def distance_sensor(f: TelemetryFrame) -> mavlink.MAVLink_message:
    min_cm = _clamp_int(f.range_min_m * 100.0, 0, 65535)
    max_cm = _clamp_int(f.range_max_m * 100.0, 0, 65535)
    if f.range_m is None or not math.isfinite(f.range_m):
        current_cm, quality = _clamp_int(max_cm + 1, 0, 65535), 1  # 1 = invalid signal
    else:
        current_cm, quality = _clamp_int(f.range_m * 100.0, 0, 65535), 100
    return mavlink.MAVLink_distance_sensor_message(
        f.time_boot_ms,
        min_cm,
        max_cm,
        current_cm,
        mavlink.MAV_DISTANCE_SENSOR_LASER,
        0,
        mavlink.MAV_SENSOR_ROTATION_PITCH_270,  # 25: facing down
        255,
        0.0,
        0.0,
        [0.0, 0.0, 0.0, 0.0],
        quality,
    )


def battery_status(f: TelemetryFrame) -> mavlink.MAVLink_message:
    cells = [_clamp_int(f.battery_voltage_v * 1000.0, 0, 65534)] + [65535] * 9
    return mavlink.MAVLink_battery_status_message(
        0,
        mavlink.MAV_BATTERY_FUNCTION_ALL,
        mavlink.MAV_BATTERY_TYPE_LIPO,
        32767,
        cells,
        -1,
        -1,
        -1,
        _clamp_int(f.battery_remaining_pct, -1, 100),
        0,
        mavlink.MAV_BATTERY_CHARGE_STATE_OK,
        [0, 0, 0, 0],
        0,
        0,
    )


def home_position(f: TelemetryFrame) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_home_position_message(
        _i32(f.home_lat_deg * 1e7),
        _i32(f.home_lon_deg * 1e7),
        _i32(f.home_alt_amsl_m * 1000.0),
        0.0,
        0.0,
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        f.t_us,
    )


def extended_sys_state(f: TelemetryFrame) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, f.landed_state)


#: PX4 v1.16.0 official: major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE_OFFICIAL.
FLIGHT_SW_VERSION = (1 << 24) | (16 << 16) | (0 << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)


def autopilot_version(f: TelemetryFrame) -> mavlink.MAVLink_message:
    del f  # constant content
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES,
        FLIGHT_SW_VERSION,
        0,
        0,
        0,
        [0] * 8,
        [0] * 8,
        [0] * 8,
        0,
        0,
        0x0000_5349_544C_0001,  # "SITL" 1
        [0] * 18,
    )


BUILDERS: Mapping[int, Callable[[TelemetryFrame], mavlink.MAVLink_message]] = MappingProxyType(
    {
        ID_HEARTBEAT: heartbeat,
        ID_SYS_STATUS: sys_status,
        ID_SYSTEM_TIME: system_time,
        ID_GPS_RAW_INT: gps_raw_int,
        ID_ATTITUDE: attitude,
        ID_ATTITUDE_QUATERNION: attitude_quaternion,
        ID_LOCAL_POSITION_NED: local_position_ned,
        ID_GLOBAL_POSITION_INT: global_position_int,
        ID_HIGHRES_IMU: highres_imu,
        ID_DISTANCE_SENSOR: distance_sensor,
        ID_BATTERY_STATUS: battery_status,
        ID_HOME_POSITION: home_position,
        ID_EXTENDED_SYS_STATE: extended_sys_state,
        ID_AUTOPILOT_VERSION: autopilot_version,
    }
)


def build(msg_id: int, frame: TelemetryFrame) -> mavlink.MAVLink_message:
    """The message of stream ``msg_id`` for ``frame`` (KeyError for ids not in BUILDERS)."""
    return BUILDERS[msg_id](frame)


def statustext(severity: int, text: str) -> mavlink.MAVLink_message:
    """STATUSTEXT (text cut to the field's 50 bytes)."""
    return mavlink.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50], 0, 0)
