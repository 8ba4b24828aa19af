"""What the companion knows of the world, folded from the MAVLink messages it receives.

Pure: :func:`fold` takes the current :class:`InputState` and one decoded pymavlink
message and returns the next state; the accessors (:func:`vehicle_position`,
:func:`relative_gps_ned_m`, :func:`platform_velocity_ned_m_s`, :func:`chi`, :func:`height_m`) read
it at the time of an attitude sample, and ``CompanionCore._flight_inputs`` (companion/core.py)
builds the flight core's :class:`~companion.flight.FlightInputs` from them.

Time is the autopilot's: ``t_s`` is the latest ``time_boot_ms`` (or ``time_usec``)
seen from the autopilot (1/1). Messages from other systems (the platform, sysid 2)
are stamped with the autopilot time at which they arrived, because their own clocks
are not ours. Freshness limits decide when a source is stale (then it reads None).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pymap3d
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from companion.descentparams import NAMES as MANAGED_PARAMS
from companion.descentparams import decode_value
from companion.mathutil import frozen_replacer

AUTOPILOT = (1, 1)
CAMERA = (1, 100)
PLATFORM_SYSID = 2

LANDED_ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
PREARM_BIT = mavlink.MAV_SYS_STATUS_PREARM_CHECK


@dataclass(frozen=True, slots=True)
class Freshness:
    """How old each source may be before it counts as missing (s)."""

    gps_s: float = 0.5
    platform_s: float = 1.0
    land_auth_s: float = 1.5  # docs/CONTRACTS.md: no fresh LAND_AUTH for 1.5 s means refused
    range_s: float = 0.5


@dataclass(frozen=True, slots=True)
class Fix:
    """A geodetic fix with its NED velocity, stamped in autopilot time."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    v_ned_m_s: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class InputState:
    """The latest of each input, all in autopilot time (s)."""

    t_s: float = 0.0
    heartbeat_t_s: float | None = None
    armed: bool = False
    mode: str = "UNKNOWN"
    base_mode: int = 0
    custom_mode: int = 0
    landed_state: int = mavlink.MAV_LANDED_STATE_UNDEFINED
    prearm_ok: bool = False
    euler_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rate_frd_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    attitude_t_s: float | None = None
    p_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    v_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    position_t_s: float | None = None
    vehicle_fix: Fix | None = None
    platform_fix: Fix | None = None
    platform_heartbeat_t_s: float | None = None
    chi: bool = False
    land_auth_t_s: float | None = None
    height_m: float | None = None  # above what is below, from the rangefinder (tilt-corrected)
    range_t_s: float | None = None
    hover_thrust: float | None = None
    camera_heartbeat_t_s: float | None = None  # the camera (1/100) has been heard
    params: tuple[tuple[str, float], ...] = ()  # PARAM_VALUEs of the parameters the companion manages


_evolve = frozen_replacer(InputState)  # dataclasses.replace, a sixth of its cost: one call per message


def _time_of(msg) -> float | None:
    """Autopilot time carried by a message, if it carries one."""
    t_ms = getattr(msg, "time_boot_ms", None)
    if t_ms is not None:
        return t_ms / 1000.0
    t_us = getattr(msg, "time_usec", None)
    if t_us is not None and t_us > 0:
        return t_us / 1e6
    return None


def fold(s: InputState, msg) -> InputState:
    """Fold one received message into the state (unknown or foreign messages leave it unchanged)."""
    src = (msg.get_srcSystem(), msg.get_srcComponent())
    kind = msg.get_type()
    if src == AUTOPILOT:
        t = _time_of(msg)
        if t is not None and t > s.t_s:
            s = _evolve(s, t_s=t)
        return _fold_autopilot(s, kind, msg)
    if src[0] == PLATFORM_SYSID:
        return _fold_platform(s, kind, msg)
    if src == CAMERA and kind == "HEARTBEAT":
        return _evolve(s, camera_heartbeat_t_s=s.t_s)
    return s


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def _fold_autopilot(s: InputState, kind: str, msg) -> InputState:  # noqa: C901 (complexity 16: to be split, issue 13)
    if kind == "ATTITUDE":
        e = (msg.roll, msg.pitch, msg.yaw)
        w = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        if not _finite(*e, *w):
            return s
        return _evolve(s, euler_rad=e, rate_frd_rad_s=w, attitude_t_s=msg.time_boot_ms / 1000.0)
    if kind == "LOCAL_POSITION_NED":
        p = (msg.x, msg.y, msg.z)
        v = (msg.vx, msg.vy, msg.vz)
        if not _finite(*p, *v):
            return s
        return _evolve(s, p_ned_m=p, v_ned_m_s=v, position_t_s=msg.time_boot_ms / 1000.0)
    if kind == "GLOBAL_POSITION_INT":
        return _evolve(s, vehicle_fix=_fix(s.t_s, msg))
    if kind == "HEARTBEAT":
        if msg.autopilot != mavlink.MAV_AUTOPILOT_PX4:
            return s
        return _evolve(
            s,
            heartbeat_t_s=s.t_s,
            armed=bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
            mode=mavutil.interpret_px4_mode(msg.base_mode, msg.custom_mode),
            base_mode=msg.base_mode,
            custom_mode=msg.custom_mode,
        )
    if kind == "EXTENDED_SYS_STATE":
        return _evolve(s, landed_state=msg.landed_state)
    if kind == "SYS_STATUS":
        return _evolve(s, prearm_ok=bool(msg.onboard_control_sensors_health & PREARM_BIT))
    if kind == "DISTANCE_SENSOR":
        if msg.orientation != mavlink.MAV_SENSOR_ROTATION_PITCH_270:
            return s
        d_m = msg.current_distance / 100.0
        if not (msg.min_distance <= msg.current_distance <= msg.max_distance):
            return _evolve(s, height_m=None, range_t_s=s.t_s)
        roll, pitch, _ = s.euler_rad
        return _evolve(s, height_m=d_m * math.cos(roll) * math.cos(pitch), range_t_s=s.t_s)
    if kind == "PARAM_VALUE" and msg.param_id == "MPC_THR_HOVER" and 0.0 < msg.param_value < 1.0:
        return _evolve(s, hover_thrust=float(msg.param_value))
    if kind == "PARAM_VALUE" and msg.param_id in MANAGED_PARAMS:
        value = decode_value(msg)
        if math.isfinite(value):
            kept = tuple(p for p in s.params if p[0] != msg.param_id)
            return _evolve(s, params=(*kept, (msg.param_id, value)))
    return s


def _fix(t_s: float, msg) -> Fix:
    return Fix(
        t_s=t_s,
        lat_deg=msg.lat * 1e-7,
        lon_deg=msg.lon * 1e-7,
        alt_amsl_m=msg.alt * 1e-3,
        v_ned_m_s=(msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0),
    )


def _fold_platform(s: InputState, kind: str, msg) -> InputState:
    if kind == "GLOBAL_POSITION_INT":
        return _evolve(s, platform_fix=_fix(s.t_s, msg))
    if kind == "NAMED_VALUE_INT" and msg.name == "LAND_AUTH":
        return _evolve(s, chi=msg.value == 1, land_auth_t_s=s.t_s)
    if kind == "HEARTBEAT":
        return _evolve(s, platform_heartbeat_t_s=s.t_s)
    return s


def _fresh(t_now: float, t_then: float | None, limit_s: float) -> bool:
    return t_then is not None and t_now - t_then <= limit_s


def relative_gps_ned_m(s: InputState, fresh: Freshness) -> tuple[float, float, float] | None:
    """Eq. (1)/(2) input: p = p_R - p_Q from the platform's and the vehicle's GPS fixes (NED, m).

    The platform fix is older than the vehicle's (10 Hz against 50 Hz); it is carried to the
    vehicle fix's time with the platform's own velocity.
    """
    q, r = s.vehicle_fix, s.platform_fix
    if q is None or r is None:
        return None
    if not (_fresh(s.t_s, q.t_s, fresh.gps_s) and _fresh(s.t_s, r.t_s, fresh.platform_s)):
        return None
    n, e, d = pymap3d.geodetic2ned(r.lat_deg, r.lon_deg, r.alt_amsl_m, q.lat_deg, q.lon_deg, q.alt_amsl_m)
    lead = q.t_s - r.t_s
    return (
        float(n) + r.v_ned_m_s[0] * lead,
        float(e) + r.v_ned_m_s[1] * lead,
        float(d) + r.v_ned_m_s[2] * lead,
    )


def platform_velocity_ned_m_s(s: InputState, fresh: Freshness) -> tuple[float, float, float] | None:
    """The platform's broadcast GPS velocity, or None when stale."""
    r = s.platform_fix
    if r is None or not _fresh(s.t_s, r.t_s, fresh.platform_s):
        return None
    return r.v_ned_m_s


def chi(s: InputState, fresh: Freshness) -> bool:
    """Landing authorisation: granted only while a fresh LAND_AUTH = 1 is in hand."""
    return s.chi and _fresh(s.t_s, s.land_auth_t_s, fresh.land_auth_s)


def height_m(s: InputState, fresh: Freshness) -> float | None:
    """Vertical distance to what is below (rangefinder slant range times cos(roll) cos(pitch))."""
    return s.height_m if _fresh(s.t_s, s.range_t_s, fresh.range_s) else None


def vehicle_position(
    s: InputState, t_s: float
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Local NED position and velocity carried from the last LOCAL_POSITION_NED to ``t_s``."""
    if s.position_t_s is None:
        return s.p_ned_m, s.v_ned_m_s
    lead = max(0.0, min(t_s - s.position_t_s, 0.1))
    p, v = s.p_ned_m, s.v_ned_m_s
    return (p[0] + v[0] * lead, p[1] + v[1] * lead, p[2] + v[2] * lead), v
