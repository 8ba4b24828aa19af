"""The moving platform as its own MAVLink system (sysid 2, comp 1, MAV_TYPE_GROUND_ROVER).

Per docs/CONTRACTS.md "Platform system", sent on the offboard link (to the companion):

- HEARTBEAT at 1 Hz (MAV_TYPE_GROUND_ROVER, MAV_AUTOPILOT_GENERIC);
- GLOBAL_POSITION_INT at 10 Hz from its GPS: the deck top centre with the ``[sensors]`` GPS
  noise (seeded), velocity in cm/s NED, heading in cdeg; none inside a ``[sensors]
  platform_gps_outages_s`` window;
- NAMED_VALUE_INT ``LAND_AUTH`` = chi (1 granted, 0 refused) at 5 Hz, from the mission's
  authorisation schedule (``sitl.platform.auth_at``).

:func:`platform_messages` is pure (schedule state in, schedule state and messages out);
:class:`PlatformSystem` is the tick participant the SITL app runs (it owns the RNG).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.config import PlatformConfig, SensorConfig
from sitl.mav import mavlink
from sitl.platform import PlatformState, auth_at
from sitl.sensors import in_outage
from sitl.telemetry import LocalGeodetic

SYSID = 2
COMPID = 1
HEARTBEAT_US = 1_000_000
GPS_US = 100_000  # 10 Hz
AUTH_US = 200_000  # 5 Hz


@dataclass(frozen=True, slots=True)
class PlatformSchedule:
    """Next due times (us) of the platform's three messages."""

    heartbeat_us: int = 0
    gps_us: int = 0
    auth_us: int = 0


@dataclass(frozen=True, slots=True)
class GpsNoise:
    """One GPS noise draw: position (NED m) and velocity (NED m/s) errors."""

    p_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    v_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)


def draw_gps_noise(rng: np.random.Generator, sensors: SensorConfig) -> GpsNoise:
    """Gaussian GPS errors with the ``[sensors]`` sigmas."""
    p = rng.normal(0.0, sensors.gps_sigma_m, 3) if sensors.gps_sigma_m > 0 else np.zeros(3)
    v = (
        rng.normal(0.0, sensors.gps_velocity_sigma_m_s, 3)
        if sensors.gps_velocity_sigma_m_s > 0
        else np.zeros(3)
    )
    return GpsNoise((float(p[0]), float(p[1]), float(p[2])), (float(v[0]), float(v[1]), float(v[2])))


def _i16(x: float) -> int:
    return max(-32768, min(32767, round(x))) if math.isfinite(x) else 0


def platform_heartbeat() -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_GROUND_ROVER,
        mavlink.MAV_AUTOPILOT_GENERIC,
        mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
        0,
        mavlink.MAV_STATE_ACTIVE,
        3,
    )


def platform_gps(
    t_us: int, plat: PlatformState, noise: GpsNoise, geo: LocalGeodetic
) -> mavlink.MAVLink_global_position_int_message:
    """GLOBAL_POSITION_INT of the deck top centre as its GPS sees it."""
    p = plat.p_ned_m
    n = noise.p_ned_m
    lat, lon, alt = geo.to_geodetic((p[0] + n[0], p[1] + n[1], p[2] + n[2]))
    v = plat.v_ned_m_s
    dv = noise.v_ned_m_s
    hdg = round(math.degrees(plat.yaw_rad) * 100.0) % 36000 if math.isfinite(plat.yaw_rad) else 65535
    return mavlink.MAVLink_global_position_int_message(
        (t_us + 500) // 1000,
        round(lat * 1e7),
        round(lon * 1e7),
        round(alt * 1000.0),
        round(-(p[2] + n[2]) * 1000.0),
        _i16((v[0] + dv[0]) * 100.0),
        _i16((v[1] + dv[1]) * 100.0),
        _i16((v[2] + dv[2]) * 100.0),
        hdg,
    )


def land_auth(t_us: int, chi: bool) -> mavlink.MAVLink_named_value_int_message:
    return mavlink.MAVLink_named_value_int_message((t_us + 500) // 1000, b"LAND_AUTH", 1 if chi else 0)


def platform_messages(
    sched: PlatformSchedule,
    t_us: int,
    plat: PlatformState,
    platform_cfg: PlatformConfig,
    noise: GpsNoise | None,
    geo: LocalGeodetic,
    gps_fix: bool = True,
) -> tuple[PlatformSchedule, list[mavlink.MAVLink_message]]:
    """The platform's messages due at ``t_us`` (``noise`` is used if the GPS is due; without
    ``gps_fix``, in a ``[sensors] platform_gps_outages_s`` window, its GLOBAL_POSITION_INT is not sent)."""
    out: list[mavlink.MAVLink_message] = []
    hb, gps, auth = sched.heartbeat_us, sched.gps_us, sched.auth_us
    if t_us >= hb:
        out.append(platform_heartbeat())
        hb = hb + HEARTBEAT_US if hb + HEARTBEAT_US > t_us else t_us + HEARTBEAT_US
    if t_us >= gps:
        if gps_fix:
            out.append(platform_gps(t_us, plat, noise or GpsNoise(), geo))
        gps = gps + GPS_US if gps + GPS_US > t_us else t_us + GPS_US
    if t_us >= auth:
        out.append(land_auth(t_us, auth_at(platform_cfg, t_us / 1e6)))
        auth = auth + AUTH_US if auth + AUTH_US > t_us else t_us + AUTH_US
    return PlatformSchedule(hb, gps, auth), out


def gps_due(sched: PlatformSchedule, t_us: int) -> bool:
    return t_us >= sched.gps_us


def any_due(sched: PlatformSchedule, t_us: int) -> bool:
    """True if :func:`platform_messages` has anything to send at ``t_us``."""
    return t_us >= sched.heartbeat_us or t_us >= sched.gps_us or t_us >= sched.auth_us


class PlatformSystem:
    """Tick participant: the platform's own MAVLink system (sysid 2, comp 1)."""

    sysid = SYSID
    compid = COMPID

    def __init__(
        self, platform_cfg: PlatformConfig, sensors: SensorConfig, geo: LocalGeodetic, seed: int
    ) -> None:
        self._cfg = platform_cfg
        self._sensors = sensors
        self._geo = geo
        self._rng = np.random.default_rng([seed, 2])  # its own stream: independent of the vehicle's
        self._sched = PlatformSchedule()
        self.gps_fixes_lost = 0  # GLOBAL_POSITION_INTs not sent in an outage

    def on_tick(self, t_s: float, world) -> list[mavlink.MAVLink_message]:
        t_us = round(t_s * 1e6)
        if not any_due(self._sched, t_us):  # most ticks (100 Hz against 10 / 5 / 1 Hz)
            return []
        due = gps_due(self._sched, t_us)
        noise = draw_gps_noise(self._rng, self._sensors) if due else None  # drawn in an outage too
        fix = not in_outage(self._sensors.platform_gps_outages_s, t_s)
        self.gps_fixes_lost += due and not fix
        self._sched, msgs = platform_messages(
            self._sched, t_us, world.platform, self._cfg, noise, self._geo, gps_fix=fix
        )
        return msgs

    def handle(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message] | None:
        return None  # the platform takes no commands
