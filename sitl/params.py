"""The parameter protocol's store: the SITL's own settings, readable and settable as PX4 params.

Pure: a :class:`ParamStore` is an immutable table of :class:`ParamSpec` and current values;
:func:`set_param` returns a new store.  The wire encoding follows PX4: REAL32 values are sent
as floats, INT32 values *bytewise* in the float field (the 4 bytes of the int32 reinterpreted
as a float32), which is what QGroundControl and MAVSDK expect from an autopilot of type PX4.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from sitl.mav import mavlink


class ParamType(enum.IntEnum):
    """MAV_PARAM_TYPE of a parameter (PX4 has only these two)."""

    INT32 = mavlink.MAV_PARAM_TYPE_INT32
    REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


class SetOutcome(enum.Enum):
    """What became of a PARAM_SET; PX4 answers every accepted or refused set with PARAM_VALUE."""

    ACCEPTED = "accepted"
    UNKNOWN = "unknown"  # no such parameter: no PARAM_VALUE (PX4 stays silent)
    READ_ONLY = "read_only"  # answered with the unchanged value
    OUT_OF_RANGE = "out_of_range"  # answered with the unchanged value
    NOT_FINITE = "not_finite"  # answered with the unchanged value


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter: its name (<= 16 chars), type, default, bounds and meaning."""

    name: str
    ptype: ParamType
    default: float
    min_value: float = -math.inf
    max_value: float = math.inf
    writable: bool = True
    allowed: tuple[int, ...] = ()  # for enumerated INT32 params; empty = any in [min, max]
    description: str = ""

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= 16 or not self.name.isascii():
            raise ValueError(f"param name {self.name!r}: must be 1..16 ASCII characters")
        if not self.accepts(self.default):
            raise ValueError(f"param {self.name}: default {self.default!r} is outside its own bounds")

    def accepts(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        if self.ptype is ParamType.INT32 and value != int(value):
            return False
        if not self.min_value <= value <= self.max_value:
            return False
        return not (self.allowed and int(value) not in self.allowed)


@dataclass(frozen=True, slots=True)
class ParamStore:
    """The parameter table: specs in index order and the current values by name."""

    specs: tuple[ParamSpec, ...]
    values: Mapping[str, float]

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def __len__(self) -> int:
        return len(self.specs)

    def index_of(self, name: str) -> int | None:
        for i, spec in enumerate(self.specs):
            if spec.name == name:
                return i
        return None

    def spec(self, name: str) -> ParamSpec | None:
        i = self.index_of(name)
        return None if i is None else self.specs[i]


def make_store(specs: Iterable[ParamSpec], values: Mapping[str, float] | None = None) -> ParamStore:
    """A store of ``specs`` at their defaults, overridden by ``values`` (checked like a PARAM_SET)."""
    specs = tuple(specs)
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate parameter names in {names}")
    current = {s.name: float(s.default) for s in specs}
    for name, value in (values or {}).items():
        spec = next((s for s in specs if s.name == name), None)
        if spec is None:
            raise ValueError(f"param {name}: unknown")
        if not spec.accepts(float(value)):
            raise ValueError(f"param {name}: {value!r} is outside [{spec.min_value}, {spec.max_value}]")
        current[name] = float(value)
    return ParamStore(specs=specs, values=MappingProxyType(current))


def set_param(store: ParamStore, name: str, value: float) -> tuple[ParamStore, SetOutcome]:
    """Set ``name`` to ``value`` (already decoded); refusals leave the store unchanged."""
    spec = store.spec(name)
    if spec is None:
        return store, SetOutcome.UNKNOWN
    if not spec.writable:
        return store, SetOutcome.READ_ONLY
    if not math.isfinite(value):
        return store, SetOutcome.NOT_FINITE
    if not spec.accepts(value):
        return store, SetOutcome.OUT_OF_RANGE
    new_values = dict(store.values)
    new_values[name] = float(value)
    return ParamStore(specs=store.specs, values=MappingProxyType(new_values)), SetOutcome.ACCEPTED


# ------------------------------------------------------------------------------ wire format
_INT_WIRE_TYPES = frozenset(
    {
        mavlink.MAV_PARAM_TYPE_UINT8,
        mavlink.MAV_PARAM_TYPE_INT8,
        mavlink.MAV_PARAM_TYPE_UINT16,
        mavlink.MAV_PARAM_TYPE_INT16,
        mavlink.MAV_PARAM_TYPE_UINT32,
        mavlink.MAV_PARAM_TYPE_INT32,
    }
)


def encode_wire(spec: ParamSpec, value: float) -> float:
    """The float that goes into PARAM_VALUE.param_value (INT32 bytewise, as PX4)."""
    if spec.ptype is ParamType.INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_wire(spec: ParamSpec, wire_value: float, wire_type: int) -> float:
    """The value a PARAM_SET means: int types are read bytewise, REAL32 as a number.

    A REAL32 sent for an INT32 parameter (a client using C-cast encoding) is taken as a number.
    """
    if spec.ptype is ParamType.INT32 and wire_type in _INT_WIRE_TYPES:
        if not math.isfinite(wire_value) and not math.isnan(wire_value):
            return wire_value
        try:
            return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
        except (OverflowError, struct.error):
            return math.nan
    return float(wire_value)


def param_value_message(store: ParamStore, index: int) -> mavlink.MAVLink_param_value_message:
    """PARAM_VALUE for the parameter at ``index``."""
    spec = store.specs[index]
    return mavlink.MAVLink_param_value_message(
        param_id=spec.name.encode("ascii"),
        param_value=encode_wire(spec, store.values[spec.name]),
        param_type=int(spec.ptype),
        param_count=len(store.specs),
        param_index=index,
    )


def param_id_text(raw: bytes | str) -> str:
    """PARAM_*.param_id as text (NUL padded, at most 16 chars; undecodable bytes give '')."""
    if isinstance(raw, str):
        return raw.split("\x00", 1)[0]
    try:
        return raw.split(b"\x00", 1)[0].decode("ascii")
    except UnicodeDecodeError:
        return ""


# ------------------------------------------------------------------------- the SITL's table
#: Rate-controller gains exposed as PX4's names: (param suffix, PidRateConfig field).
RATE_GAIN_FIELDS = (("P", "kp_s"), ("I", "ki_s2"), ("D", "kd_s"))
RATE_AXES = ("MC_ROLLRATE", "MC_PITCHRATE", "MC_YAWRATE")
_RATE_GAIN_BOUNDS = {"P": (0.1, 200.0), "I": (0.0, 2000.0), "D": (0.0, 0.1)}


def rate_gain_values(store: ParamStore) -> dict[str, Any]:
    """PidRateConfig field -> (roll, pitch, yaw) from the MC_*RATE_* parameters of ``store``."""
    return {
        field: tuple(store[f"{axis}_{suffix}"] for axis in RATE_AXES) for suffix, field in RATE_GAIN_FIELDS
    }


#: Bounds of the px4 law's parameters (PX4's own ranges where PX4 gives them).
_PX4_BOUNDS: dict[str, tuple[float, float]] = {
    "P": (0.01, 0.5 * 4.0), "I": (0.0, 10.0), "D": (0.0, 0.1), "K": (0.01, 5.0), "FF": (0.0, 1.0),
    "INT_LIM": (0.0, 1.0), "MC_YAW_TQ_CUTOFF": (0.0, 10.0), "IMU_GYRO_CUTOFF": (0.0, 1000.0),
    "IMU_DGYRO_CUTOFF": (0.0, 1000.0), "IMU_GYRO_RATEMAX": (100, 2000),
}  # fmt: skip


def _px4_bounds(name: str) -> tuple[float, float]:
    if name in _PX4_BOUNDS:
        return _PX4_BOUNDS[name]
    if name.endswith("INT_LIM"):
        return _PX4_BOUNDS["INT_LIM"]
    return _PX4_BOUNDS[name.rsplit("_", 1)[1]]


def px4_rate_specs(px4_cfg) -> tuple[ParamSpec, ...]:
    """The px4 rate law's parameters (a :class:`sitl.ratecontrol.Px4RateConfig`), PX4 names and units."""
    from sitl.ratecontrol import PX4_RATE_PARAM_NAMES

    out = []
    for name in PX4_RATE_PARAM_NAMES:
        lo, hi = _px4_bounds(name)
        value = getattr(px4_cfg, name)
        ptype = ParamType.INT32 if name == "IMU_GYRO_RATEMAX" else ParamType.REAL32
        out.append(ParamSpec(name, ptype, value, lo, max(hi, value), description="PX4 rate loop (px4 law)"))
    return tuple(out)


def px4_rate_values(store: ParamStore) -> dict[str, Any]:
    """The px4 law's parameters present in ``store`` (name -> value, IMU_GYRO_RATEMAX as int)."""
    from sitl.ratecontrol import PX4_RATE_PARAM_NAMES

    out: dict[str, float] = {}
    for name in PX4_RATE_PARAM_NAMES:
        if name in store.values:
            v = store[name]
            out[name] = int(v) if name == "IMU_GYRO_RATEMAX" else v
    return out


def sitl_param_specs(autopilot_cfg, physics_cfg, rate_pid=None, rate_px4=None) -> tuple[ParamSpec, ...]:
    """The parameters the SITL exposes, PX4 names, defaults from the mission.

    Writable: the commander's (COM_*, MIS_TAKEOFF_ALT), MPC_THR_HOVER (the normalised hover
    thrust clients use to scale thrust; the SITL's own controllers are model-based) and the
    rate-loop gains MC_{ROLL,PITCH,YAW}RATE_{P,I,D} of the PID rate controller (PX4's names,
    but the SITL's units: normalised by the inertia, torque = J * gain * signal, see
    sitl/ratecontrol.py); read-only: the airframe's (SIH_*: mass, inertia, per-rotor maximum
    thrust), which the physics fixed at boot.  ``autopilot_cfg`` is an
    :class:`sitl.autopilot_config.AutopilotConfig`, ``physics_cfg`` a
    :class:`sitl.config.PhysicsConfig`, ``rate_pid`` a :class:`sitl.ratecontrol.PidRateConfig`
    (default: its defaults).  With the px4 rate law (``rate_controller_for``) the
    rate parameters are instead PX4's own, by PX4's names and in PX4's units (``px4_rate_specs``
    of ``rate_px4``, default :func:`sitl.world.px4_rate_config_for` the airframe).
    """
    from sitl.autopilot_config import RateControllerKind, rate_controller_for

    px4_law = rate_controller_for(autopilot_cfg, physics_cfg.vehicle.airframe) is RateControllerKind.PX4
    if rate_pid is None:
        from sitl.ratecontrol import PidRateConfig

        rate_pid = PidRateConfig()
    if px4_law:
        if rate_px4 is None:
            from sitl.world import px4_rate_config_for

            rate_px4 = px4_rate_config_for(physics_cfg)
        rate_specs: tuple[ParamSpec, ...] = px4_rate_specs(rate_px4)
    else:
        rate_specs = _pid_rate_specs(rate_pid)
    a = autopilot_cfg
    v = physics_cfg.vehicle
    g = physics_cfg.world.gravity_m_s2
    hover = a.MPC_THR_HOVER if a.MPC_THR_HOVER is not None else 1.0 / v.thrust_to_weight
    rotor_max_n = v.thrust_to_weight * v.mass_kg * g / 4.0
    r32, i32 = ParamType.REAL32, ParamType.INT32
    return (
        ParamSpec("COM_OF_LOSS_T", r32, a.COM_OF_LOSS_T, 0.001, 60.0, description="offboard loss timeout, s"),
        ParamSpec(
            "COM_OBL_RC_ACT",
            i32,
            a.COM_OBL_RC_ACT,
            0,
            7,
            allowed=(0, 3, 4, 5),
            description="offboard loss action: 0 position, 3 return, 4 land, 5 hold",
        ),
        ParamSpec(
            "COM_DISARM_LAND", r32, a.COM_DISARM_LAND, -1.0, 20.0, description="auto-disarm after landing, s"
        ),
        ParamSpec(
            "COM_DISARM_PRFLT", r32, a.COM_DISARM_PRFLT, -1.0, 60.0, description="preflight auto-disarm, s"
        ),
        ParamSpec(
            "MIS_TAKEOFF_ALT", r32, a.MIS_TAKEOFF_ALT, 0.01, 100.0, description="default takeoff altitude, m"
        ),
        ParamSpec(
            "RTL_RETURN_ALT", r32, a.RTL_RETURN_ALT, 0.5, 200.0, description="RTL altitude above home, m"
        ),
        ParamSpec("MPC_THR_HOVER", r32, hover, 0.05, 0.95, description="normalised hover thrust"),
        ParamSpec("SIH_MASS", r32, v.mass_kg, writable=False, description="vehicle mass, kg"),
        *(
            ParamSpec(
                f"SIH_I{a}{a}", r32, inertia, writable=False, description=f"inertia {a.lower()}, kg m^2"
            )
            for a, inertia in zip("XYZ", v.inertia_kg_m2, strict=True)
        ),
        ParamSpec("SIH_T_MAX", r32, rotor_max_n, writable=False, description="max thrust per rotor, N"),
        ParamSpec(
            "SIH_Q_MAX",
            r32,
            v.yaw_moment_per_thrust_m * rotor_max_n,
            writable=False,
            description="max yaw torque per rotor, N m",
        ),
        *(  # the X airframe: each rotor sits at 45 degrees to both axes
            ParamSpec(
                f"SIH_L_{axis.upper()}",
                r32,
                v.arm_length_m * math.sqrt(0.5),
                writable=False,
                description=f"{axis} moment arm per rotor, m",
            )
            for axis in ("roll", "pitch")
        ),
        ParamSpec(
            "SIH_KDV", r32, v.drag_linear_n_per_m_s, writable=False, description="linear drag, N/(m/s)"
        ),
        ParamSpec(
            "SIH_KDW",
            r32,
            v.rotational_drag_n_m_s,
            writable=False,
            description="rotational drag, N m/(rad/s)",
        ),
        ParamSpec(
            "SIH_T_TAU", r32, v.motor_time_constant_s, writable=False, description="motor time constant, s"
        ),
        ParamSpec("MAV_SYS_ID", i32, 1, writable=False, description="system id"),
        ParamSpec("MAV_TYPE", i32, 2, writable=False, description="MAV_TYPE_QUADROTOR"),
        ParamSpec("SYS_AUTOSTART", i32, 10040, writable=False, description="airframe: SIH quadrotor X"),
        *rate_specs,
    )


def _pid_rate_specs(rate_pid) -> tuple[ParamSpec, ...]:
    """MC_*RATE_{P,I,D} of the pid law (J-normalised, the SITL's own units)."""
    return tuple(
        ParamSpec(
            f"{axis}_{suffix}",
            ParamType.REAL32,
            getattr(rate_pid, field)[i],
            *_RATE_GAIN_BOUNDS[suffix],
            description=f"rate loop {suffix} gain ({field}, J-normalised)",
        )
        for i, axis in enumerate(RATE_AXES)
        for suffix, field in RATE_GAIN_FIELDS
    )
