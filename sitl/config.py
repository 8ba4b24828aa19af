"""Configuration of the SITL's physical world, bound from the mission file's SITL tables.

Each dataclass mirrors one table of ``missions/paper.toml`` (its defaults *are* that
file's values) and checks itself in ``__post_init__``: a bad value raises ``ValueError``
naming the key and the reason, which :func:`missionfile.bind` turns into a
``MissionFileError`` naming the file and the table.  :func:`load_physics` binds all five,
and the battery's ``[battery]`` (sitl/battery.py, absent from the bundled missions: its
defaults), into one frozen :class:`PhysicsConfig`.

Other SITL modules own their own config dataclasses (camera, autopilot, link); this
module only holds the physical world: ``[world]``, ``[vehicle]``, ``[platform]``,
``[disturbances]`` and ``[sensors]``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace

from missionfile import Mission, MissionFileError, bind
from sitl.battery import BatteryConfig

Vec3 = tuple[float, float, float]


def _finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite (got {value!r})")


def _positive(name: str, value: float) -> None:
    _finite(name, value)
    if value <= 0.0:
        raise ValueError(f"{name} must be > 0 (got {value!r})")


def _non_negative(name: str, value: float) -> None:
    _finite(name, value)
    if value < 0.0:
        raise ValueError(f"{name} must be >= 0 (got {value!r})")


def _finite_vec(name: str, vec: tuple[float, ...]) -> None:
    for i, v in enumerate(vec):
        _finite(f"{name}[{i}]", v)


# --------------------------------------------------------------------------- [world]
@dataclass(frozen=True, slots=True)
class WorldConfig:
    """``[world]``: geodetic origin, ground plane, gravity, wind and the contact limits.

    The NED origin is the deck top centre at t = 0 (docs/CONTRACTS.md); the ground plane is
    ``z = ground_z_m`` (positive: below the origin).  Touchdown on the deck (or a landing on
    the ground) is safe when the relative vertical speed, the relative horizontal speed and
    the tilt are all within the three limits; otherwise the contact is a crash.
    """

    origin_lat_deg: float = 47.397742
    origin_lon_deg: float = 8.545594
    origin_alt_amsl_m: float = 488.0
    ground_z_m: float = 1.5
    gravity_m_s2: float = 9.8  # the paper's g
    wind_ned_m_s: Vec3 = (0.0, 0.0, 0.0)  # steady wind; drag acts on the air-relative velocity
    touchdown_max_vz_m_s: float = 1.0
    touchdown_max_vh_m_s: float = 1.0
    touchdown_max_tilt_deg: float = 35.0

    def __post_init__(self) -> None:
        _finite("origin_lat_deg", self.origin_lat_deg)
        _finite("origin_lon_deg", self.origin_lon_deg)
        _finite("origin_alt_amsl_m", self.origin_alt_amsl_m)
        if not -90.0 <= self.origin_lat_deg <= 90.0:
            raise ValueError(f"origin_lat_deg must be in [-90, 90] (got {self.origin_lat_deg})")
        if not -180.0 <= self.origin_lon_deg <= 180.0:
            raise ValueError(f"origin_lon_deg must be in [-180, 180] (got {self.origin_lon_deg})")
        _finite("ground_z_m", self.ground_z_m)
        _positive("gravity_m_s2", self.gravity_m_s2)
        _finite_vec("wind_ned_m_s", self.wind_ned_m_s)
        _positive("touchdown_max_vz_m_s", self.touchdown_max_vz_m_s)
        _positive("touchdown_max_vh_m_s", self.touchdown_max_vh_m_s)
        _positive("touchdown_max_tilt_deg", self.touchdown_max_tilt_deg)
        if self.touchdown_max_tilt_deg >= 90.0:
            raise ValueError(f"touchdown_max_tilt_deg must be < 90 (got {self.touchdown_max_tilt_deg})")


# --------------------------------------------------------------------------- [vehicle]
class Airframe(enum.Enum):
    """``[vehicle] airframe``: which preset gives the values of the keys a mission leaves out."""

    PAPER = "paper"  # the paper's quadrotor (Ghommam & Saad, Section IV): the field defaults below
    PX4_SIH = "px4-sih"  # PX4 1.16 SIH quadrotor X (sihsim_quadx), its SIH_* defaults


@dataclass(frozen=True, slots=True)
class VehicleConfig:
    """``[vehicle]``: the quadrotor airframe (X configuration, PX4 motor numbering).

    ``airframe`` picks a preset (:data:`AIRFRAME_PRESETS`): keys the mission gives override it.
    ``rotational_drag_n_m_s`` is a body torque -K omega (PX4 SIH_KDW; the paper has none).

    ``thrust_to_weight`` sets the maximum collective thrust T_max = thrust_to_weight * m * g;
    each rotor is limited to [0, T_max / 4].  ``yaw_moment_per_thrust_m`` is the rotor drag
    torque per newton of rotor thrust.  Drag is ``-(c1 + c2 |v_air|) v_air`` in NED.
    ``initial_position_ned_m`` is the CoG at boot (resting on the ground: z = ground_z - feet).
    """

    airframe: Airframe = Airframe.PAPER
    mass_kg: float = 1.1
    inertia_kg_m2: Vec3 = (0.013, 0.024, 0.037)
    thrust_to_weight: float = 2.0
    arm_length_m: float = 0.17
    motor_time_constant_s: float = 0.015
    yaw_moment_per_thrust_m: float = 0.05  # PX4 CA_ROTOR_KM; yaw authority 0.05 m g > tau_w,z
    drag_linear_n_per_m_s: float = 0.05
    drag_quadratic_n_per_m2_s2: float = 0.03
    rotational_drag_n_m_s: float = 0.0
    feet_below_cog_m: float = 0.15
    initial_position_ned_m: Vec3 = (-4.0, -2.0, 1.35)
    initial_yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        _positive("mass_kg", self.mass_kg)
        for i, j in enumerate(self.inertia_kg_m2):
            _positive(f"inertia_kg_m2[{i}]", j)
        jx, jy, jz = self.inertia_kg_m2
        tol = 1e-9 * (jx + jy + jz)
        if jx > jy + jz + tol or jy > jx + jz + tol or jz > jx + jy + tol:
            raise ValueError(
                f"inertia_kg_m2 = {self.inertia_kg_m2} violates the triangle inequality of principal "
                "inertias (each must be <= the sum of the other two; the paper's Jz is a typo, see "
                "docs/PAPER-MAP.md D3: use Jz ~ 0.035)"
            )
        _finite("thrust_to_weight", self.thrust_to_weight)
        if self.thrust_to_weight <= 1.0:
            raise ValueError(f"thrust_to_weight must be > 1 to hover (got {self.thrust_to_weight})")
        _positive("arm_length_m", self.arm_length_m)
        _positive("motor_time_constant_s", self.motor_time_constant_s)
        _positive("yaw_moment_per_thrust_m", self.yaw_moment_per_thrust_m)
        _non_negative("drag_linear_n_per_m_s", self.drag_linear_n_per_m_s)
        _non_negative("drag_quadratic_n_per_m2_s2", self.drag_quadratic_n_per_m2_s2)
        _non_negative("rotational_drag_n_m_s", self.rotational_drag_n_m_s)
        _non_negative("feet_below_cog_m", self.feet_below_cog_m)
        _finite_vec("initial_position_ned_m", self.initial_position_ned_m)
        _finite("initial_yaw_deg", self.initial_yaw_deg)


#: PX4 1.16 SIH defaults (SIH_MASS 1 kg, SIH_IXX/IYY/IZZ, SIH_T_MAX 5 N and SIH_Q_MAX 0.1 N m per
#: rotor, SIH_L_ROLL = SIH_L_PITCH 0.2 m, SIH_KDV 1 N/(m/s), SIH_KDW 0.025 N m/(rad/s), SIH_T_TAU
#: 0.05 s) in this model's keys.  SIH's roll moment is L_ROLL T_i per rotor, ours arm/sqrt(2) T_i,
#: so arm = L_ROLL sqrt(2); the yaw moment per thrust is Q_MAX / T_MAX; thrust_to_weight =
#: 4 T_MAX / (m g) with the world's g = 9.8 (hover thrust 0.49, as recorded).
SIH_AIRFRAME: dict[str, object] = {
    "mass_kg": 1.0,
    "inertia_kg_m2": (0.025, 0.025, 0.030),
    "thrust_to_weight": 4.0 * 5.0 / (1.0 * 9.8),
    "arm_length_m": 0.2 * math.sqrt(2.0),
    "motor_time_constant_s": 0.05,
    "yaw_moment_per_thrust_m": 0.1 / 5.0,
    "drag_linear_n_per_m_s": 1.0,
    "drag_quadratic_n_per_m2_s2": 0.0,
    "rotational_drag_n_m_s": 0.025,
}

#: Airframe -> the VehicleConfig values it changes from the field defaults ("paper").
AIRFRAME_PRESETS: dict[Airframe, dict[str, object]] = {Airframe.PAPER: {}, Airframe.PX4_SIH: SIH_AIRFRAME}


def vehicle_for_airframe(airframe: Airframe | str, **overrides: object) -> VehicleConfig:
    """The ``[vehicle]`` of a preset with ``overrides`` on top (what a mission table gives)."""
    kind = Airframe(airframe.value if isinstance(airframe, Airframe) else airframe)
    values = {**AIRFRAME_PRESETS[kind], **overrides, "airframe": kind}
    return VehicleConfig(**values)  # type: ignore[arg-type]


def _bind_vehicle(mission: Mission | None) -> VehicleConfig:
    """``[vehicle]`` with the preset of its ``airframe`` key under the keys it gives."""
    bound = bind(mission, "vehicle", VehicleConfig)
    preset = AIRFRAME_PRESETS[bound.airframe]
    if not preset:
        return bound
    given = set(mission.table("vehicle")) if mission is not None else set()
    values = {k: v for k, v in preset.items() if k not in given}
    try:
        return replace(bound, **values)  # type: ignore[arg-type]
    except ValueError as exc:
        raise MissionFileError(mission.source if mission else "<defaults>", "[vehicle]", str(exc)) from None


# --------------------------------------------------------------------------- [platform]
class Trajectory(enum.Enum):
    """The platform's path (sitl/platform.py gives the closed forms)."""

    PAPER = "paper"  # p_R(t) = [0.5 t, 2 sin 0.2t + 2 cos 0.2t, 0] (Section IV)
    LINE = "line"  # constant speed and heading
    TURN = "turn"  # constant speed and yaw rate (a circle)
    STOP_AND_GO = "stop_and_go"  # straight line: ramp up, cruise, ramp down, stand still, repeat
    SEGMENTS = "segments"  # piecewise (duration_s, speed_m_s, yaw_rate_rad_s)
    ACCELERATE = "accelerate"  # at rest, then constant acceleration to a cruise speed
    FIGURE8 = "figure8"  # a lemniscate of Gerono (closed, speed varies by sqrt 2)


@dataclass(frozen=True, slots=True)
class PlatformConfig:
    """``[platform]``: the moving deck (a box) and its trajectory and authorisation schedule.

    Trajectory keys (unused keys are ignored by the other trajectories):

    - ``start_ned_m``, ``heading_deg``: deck top centre and heading at t = 0 (all but "paper").
    - ``speed_m_s``: cruise speed ("line", "turn", "stop_and_go").
    - ``yaw_rate_rad_s``: turn rate ("turn"; positive = clockwise seen from above).
    - ``move_s``, ``stop_s``, ``accel_max_m_s2``: "stop_and_go" cruises for move_s, stands for
      stop_s, with cosine speed ramps whose peak acceleration is accel_max_m_s2.
    - ``segments``: [[duration_s, speed_m_s, yaw_rate_rad_s], ...] ("segments"); the platform
      stops after the last segment.
    - "accelerate": stands at start until ``accel_start_s``, then accelerates along heading_deg
      at ``accel_max_m_s2`` up to ``speed_m_s`` and cruises.
    - "figure8": a figure-8 ``figure8_length_m`` long (tip to tip) along heading_deg, centred on
      start; ``speed_m_s`` is its top speed (at the crossing; V / sqrt 2 at the tips, 0.47 V at the slowest).

    ``auth_schedule`` = [[t_s, chi], ...] sorted by time: chi (0/1) holds from t_s on; before
    the first entry chi = 0.
    """

    trajectory: Trajectory = Trajectory.PAPER
    deck_length_m: float = 4.0
    deck_width_m: float = 2.0
    deck_height_m: float = 1.5
    start_ned_m: Vec3 = (0.0, 0.0, 0.0)
    heading_deg: float = 0.0
    speed_m_s: float = 5.0
    yaw_rate_rad_s: float = 0.3
    move_s: float = 10.0
    stop_s: float = 5.0
    accel_max_m_s2: float = 1.0
    segments: tuple[tuple[float, float, float], ...] = ()
    accel_start_s: float = 0.0
    figure8_length_m: float = 40.0
    auth_schedule: tuple[tuple[float, int], ...] = ((0.0, 0), (15.0, 1))

    def __post_init__(self) -> None:
        _positive("deck_length_m", self.deck_length_m)
        _positive("deck_width_m", self.deck_width_m)
        _positive("deck_height_m", self.deck_height_m)
        _finite_vec("start_ned_m", self.start_ned_m)
        _finite("heading_deg", self.heading_deg)
        _non_negative("speed_m_s", self.speed_m_s)
        _finite("yaw_rate_rad_s", self.yaw_rate_rad_s)
        _positive("move_s", self.move_s)
        _non_negative("stop_s", self.stop_s)
        _positive("accel_max_m_s2", self.accel_max_m_s2)
        _non_negative("accel_start_s", self.accel_start_s)
        _positive("figure8_length_m", self.figure8_length_m)
        for i, seg in enumerate(self.segments):
            if len(seg) != 3:
                raise ValueError(f"segments[{i}] must be [duration_s, speed_m_s, yaw_rate_rad_s]")
            duration_s, speed_m_s, yaw_rate = seg
            _positive(f"segments[{i}] duration_s", duration_s)
            _non_negative(f"segments[{i}] speed_m_s", speed_m_s)
            _finite(f"segments[{i}] yaw_rate_rad_s", yaw_rate)
        if self.trajectory is Trajectory.SEGMENTS and not self.segments:
            raise ValueError('segments must not be empty when trajectory = "segments"')
        last_t = -math.inf
        for i, entry in enumerate(self.auth_schedule):
            if len(entry) != 2:
                raise ValueError(f"auth_schedule[{i}] must be [t_s, chi]")
            t_s, chi = entry
            _finite(f"auth_schedule[{i}] t_s", t_s)
            if chi not in (0, 1):
                raise ValueError(f"auth_schedule[{i}] chi must be 0 or 1 (got {chi!r})")
            if t_s < last_t:
                raise ValueError(f"auth_schedule must be sorted by time (entry {i} at {t_s} s)")
            last_t = t_s


# ----------------------------------------------------------------------- [disturbances]
class DisturbanceKind(enum.Enum):
    """The paper's disturbance f_D, tau_w (docs/PAPER-MAP.md, section 2)."""

    OFF = "off"
    CONSTANT = "constant"  # f_D = force_frd_n, tau_w = torque_frd_n_m
    SINUSOIDAL = "sinusoidal"  # Fig. 9: a sin(w t) on every axis, plus a sin(w_slow t) on tau_y


class ForceFrame(enum.Enum):
    """Frame of f_D: the equations put it in {B} (docs/PAPER-MAP.md D13); "ned" is the text's reading."""

    FRD = "frd"
    NED = "ned"


@dataclass(frozen=True, slots=True)
class DisturbanceConfig:
    """``[disturbances]``: f_D (N) and tau_w (N m), a pure function of time (sitl/disturbances.py)."""

    kind: DisturbanceKind = DisturbanceKind.CONSTANT
    force_frd_n: Vec3 = (0.1, 0.1, 0.1)
    torque_frd_n_m: Vec3 = (0.2, 0.2, 0.2)
    force_frame: ForceFrame = ForceFrame.FRD
    sin_force_amplitude_n: float = 0.1
    sin_torque_amplitude_n_m: float = 0.1
    sin_omega_rad_s: float = math.pi
    sin_slow_omega_rad_s: float = math.pi / 15.0

    def __post_init__(self) -> None:
        _finite_vec("force_frd_n", self.force_frd_n)
        _finite_vec("torque_frd_n_m", self.torque_frd_n_m)
        _finite("sin_force_amplitude_n", self.sin_force_amplitude_n)
        _finite("sin_torque_amplitude_n_m", self.sin_torque_amplitude_n_m)
        _non_negative("sin_omega_rad_s", self.sin_omega_rad_s)
        _non_negative("sin_slow_omega_rad_s", self.sin_slow_omega_rad_s)


# --------------------------------------------------------------------------- [sensors]
class RangeGlitch(enum.Enum):
    """What a glitched rangefinder reading reports (``[sensors] range_glitch_kinds``)."""

    SPIKE = "spike"  # a false echo: uniform in [range_min_m, range_max_m], whatever the truth
    ZERO = "zero"  # 0 m (below range_min_m, reported as a reading all the same)
    MAX = "max"  # range_max_m: no echo although a surface is in reach


def _windows(name: str, windows: tuple[tuple[float, float], ...]) -> None:
    last_end = -math.inf
    for i, (start_s, end_s) in enumerate(windows):
        _non_negative(f"{name}[{i}] start_s", start_s)
        _finite(f"{name}[{i}] end_s", end_s)
        if end_s <= start_s:
            raise ValueError(
                f"{name}[{i}] must be [start_s, end_s] with end_s > start_s (got {[start_s, end_s]})"
            )
        if start_s < last_end:
            raise ValueError(f"{name} must be sorted and not overlap (entry {i} starts at {start_s} s)")
        last_end = end_s


@dataclass(frozen=True, slots=True)
class SensorConfig:
    """``[sensors]``: noise (1 sigma) of the paper's Section IV plus ranges and rates, and faults.

    The paper gives the GPS, AHRS and altitude sigmas; gyro noise is docs/PAPER-MAP.md D28's;
    accelerometer and baro noise are our choice (the paper has none).

    Faults (issue 9; none by default):

    - ``gps_outages_s`` = [[start_s, end_s], ...] (sim time, sorted, end exclusive): the
      vehicle's GPS has no fix.  GPS_RAW_INT reports fix type NO_FIX without a position and
      GLOBAL_POSITION_INT is not sent; the autopilot's own estimate (LOCAL_POSITION_NED, its
      position control) holds the last GPS error, a dead reckoning without drift.
    - ``platform_gps_outages_s``: the same for the platform's GPS (no GLOBAL_POSITION_INT
      from system 2).
    - ``range_glitch_probability``: each rangefinder reading (20 Hz) is replaced, with this
      probability, by a glitch drawn uniformly from ``range_glitch_kinds`` (:class:`RangeGlitch`),
      which the sensor reports as a valid reading.  The draws come from a stream of their own,
      so the other sensors' noise is the same as without glitches.
    """

    gps_sigma_m: float = 0.02
    gps_velocity_sigma_m_s: float = 0.02
    roll_pitch_sigma_rad: float = 5.2e-4
    yaw_sigma_rad: float = 1.75e-3
    gyro_sigma_rad_s: float = 0.003
    range_sigma_m: float = 0.09
    range_min_m: float = 0.1
    range_max_m: float = 40.0
    accel_sigma_m_s2: float = 0.05
    baro_sigma_m: float = 0.1
    gps_rate_hz: float = 10.0
    gps_outages_s: tuple[tuple[float, float], ...] = ()
    platform_gps_outages_s: tuple[tuple[float, float], ...] = ()
    range_glitch_probability: float = 0.0
    range_glitch_kinds: tuple[RangeGlitch, ...] = (RangeGlitch.SPIKE, RangeGlitch.ZERO, RangeGlitch.MAX)

    def __post_init__(self) -> None:
        for name in (
            "gps_sigma_m",
            "gps_velocity_sigma_m_s",
            "roll_pitch_sigma_rad",
            "yaw_sigma_rad",
            "gyro_sigma_rad_s",
            "range_sigma_m",
            "accel_sigma_m_s2",
            "baro_sigma_m",
        ):
            _non_negative(name, getattr(self, name))
        _non_negative("range_min_m", self.range_min_m)
        _positive("range_max_m", self.range_max_m)
        if self.range_max_m <= self.range_min_m:
            raise ValueError(f"range_max_m ({self.range_max_m}) must be > range_min_m ({self.range_min_m})")
        _positive("gps_rate_hz", self.gps_rate_hz)
        _windows("gps_outages_s", self.gps_outages_s)
        _windows("platform_gps_outages_s", self.platform_gps_outages_s)
        _finite("range_glitch_probability", self.range_glitch_probability)
        if not 0.0 <= self.range_glitch_probability <= 1.0:
            raise ValueError(
                f"range_glitch_probability must be in [0, 1] (got {self.range_glitch_probability})"
            )
        if not self.range_glitch_kinds:
            raise ValueError(f"range_glitch_kinds must name at least one of {[g.value for g in RangeGlitch]}")


# ------------------------------------------------------------------------------ bundle
@dataclass(frozen=True, slots=True)
class PhysicsConfig:
    """The six physical tables of a mission, bound and validated."""

    world: WorldConfig = field(default_factory=WorldConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    platform: PlatformConfig = field(default_factory=PlatformConfig)
    disturbances: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)


def load_physics(mission: Mission | None) -> PhysicsConfig:
    """Bind ``[world]``, ``[vehicle]``, ``[platform]``, ``[disturbances]``, ``[sensors]``,
    ``[battery]``.

    ``None`` gives the defaults (= missions/paper.toml).  Raises ``MissionFileError`` naming
    the file and key for unknown keys or bad values.
    """
    return PhysicsConfig(
        world=bind(mission, "world", WorldConfig),
        vehicle=_bind_vehicle(mission),
        platform=bind(mission, "platform", PlatformConfig),
        disturbances=bind(mission, "disturbances", DisturbanceConfig),
        sensors=bind(mission, "sensors", SensorConfig),
        battery=bind(mission, "battery", BatteryConfig),
    )
