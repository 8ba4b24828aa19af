"""Randomised flight conditions: the ``[campaign]`` table of a mission file.

Each key of ``[campaign]`` names one condition (units in the name) and gives its distribution:

    [campaign]
    wind_speed_m_s = { uniform = [0.0, 4.0] }         # low, high
    wind_from_deg = { uniform = [0.0, 360.0] }
    disturbance_force_n = { normal = [0.1, 0.05], min = 0.0 }   # mean, sigma; optional clip
    camera_drop_probability = { choice = [0.0, 0.2, 0.5] }
    sensor_noise_scale = 1.5                           # a plain value: fixed for every seed

Every seed draws each condition from its own generator,
``numpy.random.default_rng(SeedSequence(seed, spawn_key=(crc32(name),)))``, so a condition's
value depends only on the seed and its own name (adding a condition never changes another's
draws).  :func:`apply_conditions` writes the drawn values into the mission's tables (a pure
function of the TOML document); the runner flies the result.  Unknown names, unknown
distributions and impossible parameters are refused with the file and the key.

The conditions and the tables they set (see :data:`CONDITIONS`):

- ``wind_speed_m_s``, ``wind_from_deg``: ``[world] wind_ned_m_s`` = -speed (cos d, sin d, 0),
  d the direction the wind blows from, clockwise from north (meteorological convention).
- ``disturbance_force_n``, ``disturbance_torque_n_m``: the amplitude on every axis,
  ``[disturbances] force_frd_n`` / ``torque_frd_n_m`` (constant kind) and
  ``sin_force_amplitude_n`` / ``sin_torque_amplitude_n_m`` (sinusoidal kind).
- ``platform_speed_m_s``, ``platform_yaw_rate_rad_s``: ``[platform] speed_m_s`` and
  ``yaw_rate_rad_s`` (refused for a trajectory that does not use them, e.g. "paper").
- ``camera_drop_probability``, ``camera_latency_s``, ``camera_noise_sigma``: ``[camera]``.
- ``sensor_noise_scale``: multiplies every sigma of ``[sensors]``; ``gps_sigma_m``,
  ``gps_velocity_sigma_m_s``, ``range_sigma_m``: set those ``[sensors]`` keys (after the scale).
- ``initial_offset_n_m``, ``initial_offset_e_m``: added to ``[vehicle] initial_position_ned_m``.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from missionfile import Mission, MissionFileError

Value = float | int | str | bool


@dataclass(frozen=True, slots=True)
class Uniform:
    low: float
    high: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True, slots=True)
class Normal:
    mean: float
    sigma: float
    min: float = -math.inf
    max: float = math.inf

    def draw(self, rng: np.random.Generator) -> float:
        return float(np.clip(rng.normal(self.mean, self.sigma), self.min, self.max))


@dataclass(frozen=True, slots=True)
class Choice:
    options: tuple[Value, ...]

    def draw(self, rng: np.random.Generator) -> Value:
        return self.options[int(rng.integers(len(self.options)))]


@dataclass(frozen=True, slots=True)
class Fixed:
    value: Value

    def draw(self, rng: np.random.Generator) -> Value:
        return self.value


Distribution = Uniform | Normal | Choice | Fixed

# condition name -> (allowed range of its values, one line of what it sets)
CONDITIONS: dict[str, tuple[tuple[float, float], str]] = {
    "wind_speed_m_s": ((0.0, 50.0), "[world] wind_ned_m_s (with wind_from_deg)"),
    "wind_from_deg": ((-360.0, 720.0), "[world] wind_ned_m_s (direction the wind blows from)"),
    "disturbance_force_n": ((-10.0, 10.0), "[disturbances] force amplitude on every axis"),
    "disturbance_torque_n_m": ((-2.0, 2.0), "[disturbances] torque amplitude on every axis"),
    "platform_speed_m_s": ((0.0, 30.0), "[platform] speed_m_s"),
    "platform_yaw_rate_rad_s": ((-2.0, 2.0), "[platform] yaw_rate_rad_s"),
    "camera_drop_probability": ((0.0, 1.0), "[camera] drop_probability"),
    "camera_latency_s": ((0.0, 2.0), "[camera] latency_s"),
    "camera_noise_sigma": ((0.0, 100.0), "[camera] noise_sigma"),
    "sensor_noise_scale": ((0.0, 100.0), "every sigma of [sensors]"),
    "gps_sigma_m": ((0.0, 20.0), "[sensors] gps_sigma_m"),
    "gps_velocity_sigma_m_s": ((0.0, 10.0), "[sensors] gps_velocity_sigma_m_s"),
    "range_sigma_m": ((0.0, 5.0), "[sensors] range_sigma_m"),
    "initial_offset_n_m": ((-50.0, 50.0), "[vehicle] initial_position_ned_m north offset"),
    "initial_offset_e_m": ((-50.0, 50.0), "[vehicle] initial_position_ned_m east offset"),
}

# defaults of the tables the conditions touch, when the mission does not give them: the dataclass
# defaults of sitl/config.py (missions/paper.toml's values); `sensor_noise_scale` scales every noise
# sigma of [sensors], i.e. every SensorConfig field named `*_sigma_<unit>` (docs/CONTRACTS.md "Names")
_USES_SPEED = ("line", "turn", "stop_and_go")
_USES_YAW_RATE = ("turn",)


@dataclass(frozen=True, slots=True)
class CampaignSpec:
    """The bound ``[campaign]`` table: one distribution per condition, sorted by name."""

    source: str
    distributions: tuple[tuple[str, Distribution], ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.distributions)


def _number(source: str, key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise MissionFileError(source, key, f"must be a finite number (got {v!r})")
    return float(v)


def _in_range(source: str, key: str, name: str, v: Value) -> None:
    lo, hi = CONDITIONS[name][0]
    if isinstance(v, str | bool) or not lo <= float(v) <= hi:
        raise MissionFileError(source, key, f"values must be numbers in [{lo:g}, {hi:g}] (got {v!r})")


def _distribution(source: str, name: str, raw: Any) -> Distribution:
    key = f"[campaign] {name}"
    if not isinstance(raw, dict):
        v = _number(source, key, raw)
        _in_range(source, key, name, v)
        return Fixed(v)
    kinds = [k for k in ("uniform", "normal", "choice") if k in raw]
    extra = sorted(set(raw) - {"uniform", "normal", "choice", "min", "max"})
    if len(kinds) != 1 or extra:
        raise MissionFileError(
            source,
            key,
            "must be a number or one of { uniform = [low, high] }, { normal = [mean, sigma], min = .., "
            f"max = .. }}, {{ choice = [a, b, ...] }} (got {raw!r})",
        )
    kind = kinds[0]
    args = raw[kind]
    if not isinstance(args, list):
        raise MissionFileError(source, f"{key}.{kind}", f"must be an array (got {args!r})")
    if kind != "normal" and ("min" in raw or "max" in raw):
        raise MissionFileError(source, key, "min/max clip only a normal distribution")
    if kind == "choice":
        if not args:
            raise MissionFileError(source, f"{key}.choice", "must not be empty")
        opts = tuple(_number(source, f"{key}.choice[{i}]", a) for i, a in enumerate(args))
        for o in opts:
            _in_range(source, key, name, o)
        return Choice(opts)
    if len(args) != 2:
        want = "[low, high]" if kind == "uniform" else "[mean, sigma]"
        raise MissionFileError(source, f"{key}.{kind}", f"must be {want} (got {args!r})")
    a, b = (_number(source, f"{key}.{kind}[{i}]", x) for i, x in enumerate(args))
    if kind == "uniform":
        if not a <= b:
            raise MissionFileError(source, f"{key}.uniform", f"low must be <= high (got {args!r})")
        _in_range(source, key, name, a)
        _in_range(source, key, name, b)
        return Uniform(a, b)
    if b < 0:
        raise MissionFileError(source, f"{key}.normal", f"sigma must be >= 0 (got {b!r})")
    lo, hi = CONDITIONS[name][0]
    clip_lo = _number(source, f"{key}.min", raw["min"]) if "min" in raw else lo
    clip_hi = _number(source, f"{key}.max", raw["max"]) if "max" in raw else hi
    if not clip_lo <= clip_hi:
        raise MissionFileError(source, key, f"min must be <= max (got {clip_lo}, {clip_hi})")
    _in_range(source, f"{key}.min", name, clip_lo)
    _in_range(source, f"{key}.max", name, clip_hi)
    return Normal(a, b, clip_lo, clip_hi)


def campaign_spec(mission: Mission) -> CampaignSpec:
    """Bind ``[campaign]`` (absent: no randomised condition); refuses what cannot be flown."""
    raw = mission.table("campaign")
    dists = []
    for name in sorted(raw):
        if name not in CONDITIONS:
            known = ", ".join(sorted(CONDITIONS))
            raise MissionFileError(
                mission.source, f"[campaign] {name}", f"unknown condition (known: {known})"
            )
        dists.append((name, _distribution(mission.source, name, raw[name])))
    trajectory = mission.table("platform").get("trajectory", "paper")
    for name, uses in (("platform_speed_m_s", _USES_SPEED), ("platform_yaw_rate_rad_s", _USES_YAW_RATE)):
        if name in raw and trajectory not in uses:
            raise MissionFileError(
                mission.source,
                f"[campaign] {name}",
                f'has no effect on [platform] trajectory = "{trajectory}" (used by: {", ".join(uses)})',
            )
    return CampaignSpec(mission.source, tuple(dists))


def rng_for(seed: int, name: str) -> np.random.Generator:
    """The generator of one condition for one seed: independent of every other condition."""
    return np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=(zlib.crc32(name.encode()),)))


def draw(spec: CampaignSpec, seed: int) -> dict[str, Value]:
    """The conditions of one seed (a pure function of the spec and the seed)."""
    return {name: dist.draw(rng_for(seed, name)) for name, dist in spec.distributions}


def overlay(doc: Mapping[str, Any], patch: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy of ``doc`` with ``patch``'s tables merged in (patch values win)."""
    out = copy.deepcopy(dict(doc))
    for key, value in patch.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = overlay(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def apply_conditions(doc: Mapping[str, Any], conditions: Mapping[str, Value]) -> dict[str, Any]:
    """The mission document with ``conditions`` written into its tables; ``[campaign]`` removed."""
    from sitl.config import SensorConfig, VehicleConfig, WorldConfig

    out = {k: copy.deepcopy(v) for k, v in doc.items() if k != "campaign"}
    c = dict(conditions)

    def table(name: str) -> dict[str, Any]:
        return out.setdefault(name, {})

    if "wind_speed_m_s" in c or "wind_from_deg" in c:
        speed = float(c.get("wind_speed_m_s", 0.0))
        d = math.radians(float(c.get("wind_from_deg", 0.0)))
        up = table("world").get("wind_ned_m_s", WorldConfig().wind_ned_m_s)[2]
        table("world")["wind_ned_m_s"] = [-speed * math.cos(d), -speed * math.sin(d), float(up)]
    if "disturbance_force_n" in c:
        a = float(c["disturbance_force_n"])
        table("disturbances")["force_frd_n"] = [a, a, a]
        table("disturbances")["sin_force_amplitude_n"] = a
    if "disturbance_torque_n_m" in c:
        a = float(c["disturbance_torque_n_m"])
        table("disturbances")["torque_frd_n_m"] = [a, a, a]
        table("disturbances")["sin_torque_amplitude_n_m"] = a
    for name, key in (("platform_speed_m_s", "speed_m_s"), ("platform_yaw_rate_rad_s", "yaw_rate_rad_s")):
        if name in c:
            table("platform")[key] = float(c[name])
    for name, key in (
        ("camera_drop_probability", "drop_probability"),
        ("camera_latency_s", "latency_s"),
        ("camera_noise_sigma", "noise_sigma"),
    ):
        if name in c:
            table("camera")[key] = float(c[name])
    if "sensor_noise_scale" in c:
        k = float(c["sensor_noise_scale"])
        defaults = SensorConfig()
        sensors = table("sensors")
        for key in (f.name for f in dataclasses.fields(SensorConfig) if "_sigma_" in f.name):
            sensors[key] = float(sensors.get(key, getattr(defaults, key))) * k
    for key in ("gps_sigma_m", "gps_velocity_sigma_m_s", "range_sigma_m"):
        if key in c:
            table("sensors")[key] = float(c[key])
    if "initial_offset_n_m" in c or "initial_offset_e_m" in c:
        p = list(table("vehicle").get("initial_position_ned_m", VehicleConfig().initial_position_ned_m))
        p[0] = float(p[0]) + float(c.get("initial_offset_n_m", 0.0))
        p[1] = float(p[1]) + float(c.get("initial_offset_e_m", 0.0))
        table("vehicle")["initial_position_ned_m"] = [float(x) for x in p]
    return out
