"""The companion's flight core: one pure step from the autopilot's sample to thrust + body rates.

``flight_step(cfg, state, inputs)`` is called on every ATTITUDE sample (~100 Hz). Run order
(docs/PAPER-MAP.md, section 2): observer (9) -> supervisor (phases, Fig. 2) -> guidance ((2)/(3) or
(48), (52)-(54)) -> homing controller (17)-(43) (or the PX4-style baseline) -> touchdown ramp;
then the guidance ODEs advance. The output thrust is in newtons (the daemon normalises it with
the autopilot's hover thrust); the rates are the setpoint for the autopilot's rate loop.

Measurement routing: vision fixes always correct the observer (with delay compensation); the GPS
difference corrects it only while no vision fix has arrived for ``vision_lost_timeout_s`` (SEARCH,
REACQUIRE, HOLD). The platform's broadcast velocity, when fresh, is fused into v_hat_R and gives
the platform heading psi_t. Without any measurement of the platform for more than
``blind_hold_s`` the vehicle hovers where it is.

Bad input: a non-finite vehicle state raises ``FlightInputError`` naming the field (the caller
keeps its last setpoint and skips the sample); a non-finite optional measurement (vision, GPS,
platform velocity, range) is dropped and counted in ``FlightDiag.rejected_inputs``.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field, replace
from typing import Any

from companion.baseline import BaselineConfig, BaselineState, baseline_start, baseline_step
from companion.disturbance import DOB_IDLE, DisturbanceConfig, DobState, RateModel, dob_step
from companion.entry import EntryConfig, envelope
from companion.guards import GuardConfig, GuardState, GuardView, guards_step
from companion.guidance import (
    UP,
    GuidanceConfig,
    GuidanceState,
    SphereMode,
    TargetMotion,
    YawMode,
    near_side_target_about,
    platform_heading,
    sphere_advance,
    sphere_start_about,
    sphere_target_about,
    to_heading_frame,
    turning_motion,
    view_geometry,
    view_pole,
    view_range_m,
    zero_motion,
)
from companion.homing import (
    AirframeConfig,
    ControlCommand,
    HomingConfig,
    HomingState,
    TrackingReference,
    VehicleSample,
    homing_start,
    homing_step,
    paper_literal_homing,
)
from companion.innerloop import InnerLoopConfig, rate_model, scheduled_baseline, scheduled_homing
from companion.intercept import InterceptConfig, drag_acceleration, intercept_velocity, lead_limited, slewed
from companion.mathutil import Vec3, frozen_maker, lowpass_gain, rotation_zyx
from companion.measurements import VisionFix
from companion.observer import (
    ObserverConfig,
    ObserverState,
    observer_correct_delayed,
    observer_correct_gps,
    observer_fuse_platform_velocity,
    observer_predict,
    observer_start,
)
from companion.supervisor import (
    VISION_PHASES,
    Phase,
    SupervisorConfig,
    SupervisorState,
    SupervisorView,
    Transition,
    supervisor_start,
    supervisor_step,
)
from companion.turnrate import TURN_START, TurnConfig, TurnState, blend_acceleration, turn_rate, turn_update
from missionfile import Mission, MissionFileError, bind

__all__ = [
    "ControllerKind",
    "FlightConfig",
    "FlightDiag",
    "FlightInputError",
    "FlightInputs",
    "FlightOutput",
    "FlightState",
    "Phase",
    "Transition",
    "flight_step",
    "initial_flight_state",
    "load_flight_config",
    "paper_literal_config",
    "schedule_gains",
]

_MAX_DT_S = 0.1  # a longer gap between samples is integrated as this much


class ControllerKind(enum.Enum):
    PAPER = "paper"  # corrected equations, the working set (docs/PAPER-MAP.md, section 4)
    PAPER_LITERAL = "paper-literal"  # corrected equations, printed gains: does not fly
    BASELINE = "baseline"  # PX4-style cascade


class FlightInputError(ValueError):
    """A sample the flight core cannot use (non-finite vehicle state)."""


@dataclass(frozen=True, slots=True)
class FlightConfig:
    """Every block's config; defaults are the working set (docs/PAPER-MAP.md, section 4)."""

    controller: ControllerKind = ControllerKind.PAPER
    airframe: AirframeConfig = field(default_factory=AirframeConfig)
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    homing: HomingConfig = field(default_factory=HomingConfig)
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)
    entry: EntryConfig = field(default_factory=EntryConfig)
    inner_loop: InnerLoopConfig = field(default_factory=InnerLoopConfig)
    guards: GuardConfig = field(default_factory=GuardConfig)
    intercept: InterceptConfig = field(default_factory=InterceptConfig)
    turn: TurnConfig = field(default_factory=TurnConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    #: the rate loop and link the disturbance observer models, (G11): set by schedule_gains
    rate_model: RateModel = field(default_factory=RateModel)


def schedule_gains(cfg: FlightConfig, measured_latency_s: float | None) -> FlightConfig:
    """The flight config with the attitude/velocity/position gains from the inner-loop bandwidth
    ((G1)-(G5), companion/innerloop.py). The link latency is the configured one, else the measured
    one, else 0."""
    loop = cfg.inner_loop
    lat = loop.link_latency_s if loop.link_latency_s >= 0.0 else (measured_latency_s or 0.0)
    cfg = replace(cfg, rate_model=rate_model(loop, lat))
    if not loop.schedule:
        return cfg
    return replace(
        cfg,
        homing=scheduled_homing(cfg.homing, loop, lat),
        baseline=scheduled_baseline(cfg.baseline, loop, lat),
        supervisor=replace(cfg.supervisor, contact_lead_s=2.0 * lat),
    )


def paper_literal_config() -> FlightConfig:
    """The 'paper-literal' preset: the printed gains in the corrected equations (homing_literal)."""
    return FlightConfig(
        controller=ControllerKind.PAPER_LITERAL,
        homing=paper_literal_homing(),
        entry=EntryConfig(ramp_s=0.0),  # as printed: no entry envelope, no guards, no gain rule
        guards=GuardConfig(enabled=False),
        inner_loop=InnerLoopConfig(schedule=False),
        disturbance=DisturbanceConfig(enabled=False),
    )


@dataclass(frozen=True, slots=True)
class _CompanionTable:
    """The keys of [companion] the flight core reads (mass_kg is shared with the daemon)."""

    controller: ControllerKind = ControllerKind.PAPER
    mass_kg: float = 1.1

    def __post_init__(self) -> None:
        if not self.mass_kg > 0.0:
            raise ValueError(f"mass_kg must be > 0 (got {self.mass_kg})")


_MINE = {  # the [companion.<block>] tables this binder owns (companion/core.py allows them too)
    "observer": ObserverConfig,
    "guidance": GuidanceConfig,
    "homing": HomingConfig,
    "baseline": BaselineConfig,
    "supervisor": SupervisorConfig,
    "entry": EntryConfig,
    "inner_loop": InnerLoopConfig,
    "guards": GuardConfig,
    "intercept": InterceptConfig,
    "turn": TurnConfig,
    "disturbance": DisturbanceConfig,
}


#: the keys of [companion] that :func:`load_flight_config` binds
FLIGHT_KEYS: frozenset[str] = frozenset({"controller", "mass_kg", *_MINE})


def load_flight_config(mission: Mission | None) -> FlightConfig:
    """Bind [companion] controller, mass_kg and the [companion.<block>] tables; errors name the key.

    Other keys of [companion] belong to the daemon's and the vision's binders, which judge them.
    With controller = "paper-literal" the printed gains are the base and any key given in
    [companion.homing] still overrides them.
    """
    others = (
        frozenset(mission.table("companion")) - {"controller", "mass_kg"}
        if mission is not None
        else frozenset()
    )
    top = bind(mission, "companion", _CompanionTable, allow=others)
    base = paper_literal_config() if top.controller is ControllerKind.PAPER_LITERAL else FlightConfig()
    parts: dict[str, Any] = {
        "controller": top.controller,
        "airframe": replace(base.airframe, mass_kg=top.mass_kg),
    }
    for name, cls in _MINE.items():
        table = f"companion.{name}"
        bound: Any = bind(mission, table, cls)
        raw = mission.table(table) if mission is not None else {}
        given = {k: getattr(bound, k) for k in raw}
        try:
            parts[name] = replace(getattr(base, name), **given)
        except ValueError as exc:
            raise MissionFileError(
                mission.source if mission else "<defaults>", f"[{table}]", str(exc)
            ) from None
    return FlightConfig(**parts)


@dataclass(frozen=True, slots=True)
class FlightInputs:
    """One sample from the autopilot (and the platform), in the autopilot's clock."""

    t_s: float
    p_ned_m: Vec3
    v_ned_m_s: Vec3
    euler_rad: Vec3  # (roll, pitch, yaw), ZYX
    rate_frd_rad_s: Vec3
    p_rel_gps_ned_m: Vec3 | None = None  # platform GPS minus vehicle GPS, NED; None when stale
    v_platform_ned_m_s: Vec3 | None = None  # the platform's broadcast velocity; None when stale
    vision: VisionFix | None = None  # a new fix since the last step
    chi: bool = False  # landing authorisation (fresh)
    landed: bool = False  # EXTENDED_SYS_STATE ON_GROUND
    height_m: float | None = None  # above what is below, from the rangefinder (vertical, not slant)


_DIAG_VECTORS = {
    "p_t_ned_m": 3,
    "p_e_ned_m": 3,
    "th_p_m_s": 3,
    "rb3e": 2,
    "mu_e_ned_m_s": 3,
    "mu_star_ned_m_s": 3,
    "theta_hat_m_s": 9,
    "sigma_hat_frd_m_s2": 3,
    "p_hat_ned_m": 3,
    "v_hat_r_ned_m_s": 3,
    "a_hat_r_ned_m_s2": 3,
    "alpha_cmd_rad_s": 3,
    "rate_sp_frd_rad_s": 3,
}


@dataclass(frozen=True, slots=True)
class FlightDiag:
    """The signals of the paper's figures (4-9) and the phase logic, for logs and CSV."""

    t_s: float
    phase_index: int
    p_t_ned_m: Vec3
    p_e_ned_m: Vec3
    th_p_m_s: Vec3
    rb3e: tuple[float, float]
    mu_e_ned_m_s: Vec3
    mu_star_ned_m_s: Vec3
    psi_e_rad: float
    rho_hat_m_s: float
    theta_hat_m_s: tuple[float, ...]
    sigma_hat_frd_m_s2: Vec3
    p_hat_ned_m: Vec3
    v_hat_r_ned_m_s: Vec3
    a_hat_r_ned_m_s2: Vec3
    ell_m: float
    lambda_t_rad: float
    rho_t_rad: float
    psi_t_rad: float
    chi: float
    alpha_cmd_rad_s: Vec3
    rate_sp_frd_rad_s: Vec3
    thrust_n: float
    saturated: float
    rejected_inputs: float
    vision_fix: float = 0.0  # 1 when a vision fix was used this step (summary: time to the first fix)

    @staticmethod
    def fields() -> tuple[str, ...]:
        """Flat column names matching ``as_row`` (vectors get _0, _1, ... suffixes)."""
        names: list[str] = []
        for f in dataclasses.fields(FlightDiag):
            n = _DIAG_VECTORS.get(f.name)
            if n is None:
                names.append(f.name)
            else:
                names.extend(f"{f.name}_{i}" for i in range(n))
        return tuple(names)

    def as_row(self) -> tuple[float, ...]:
        row: list[float] = []
        for f in dataclasses.fields(FlightDiag):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                row.extend(float(x) for x in v)
            else:
                row.append(float(v))
        return tuple(row)


_PHASE_INDEX = {p: i for i, p in enumerate(Phase)}


@dataclass(frozen=True, slots=True)
class FlightOutput:
    thrust_n: float
    rate_frd_rad_s: Vec3
    phase: Phase
    transitions: tuple[Transition, ...]
    request_disarm: bool
    diag: FlightDiag


@dataclass(frozen=True, slots=True)
class FlightState:
    t_s: float
    phase: Phase
    sup: SupervisorState
    obs: ObserverState | None
    guid: GuidanceState | None
    ctrl: HomingState | BaselineState
    yaw_hold_rad: float
    psi_t_rad: float
    t_last_platform_s: float  # last time the platform was measured (vision or GPS)
    hold_p_ned_m: Vec3 | None  # where to hover while blind
    last_p_e_norm_m: float
    last_rel_speed_m_s: float
    last_thrust_n: float
    touchdown_thrust_n: float
    rejected_inputs: int
    t_entry_s: float  # the OFFBOARD entry: the envelope (E1) opens from here
    guard: GuardState  # the divergence guards (companion/guards.py)
    pole_ned: Vec3 = UP  # the low-passed view pole (guidance.view_pole), NED
    view_error_m: float = 0.0  # low-passed |p_e| of the orbit and descent (guidance.view_geometry)
    turn: TurnState = TURN_START  # the platform's turn rate (companion/turnrate.py)
    intercept_v_h_m_s: tuple[float, float] | None = None  # the last intercept command (slew-limited)
    dob: DobState = DOB_IDLE  # the rate disturbance observer (companion/disturbance.py)


def initial_flight_state(cfg: FlightConfig, inputs: FlightInputs) -> FlightState:
    """The state at OFFBOARD entry: phase SEARCH, observer on the first measurement available."""
    _check_vehicle(inputs)
    t = inputs.t_s
    obs = None
    p0 = _first_measurement(inputs)
    if p0 is not None:
        vp = inputs.v_platform_ned_m_s if _finite3(inputs.v_platform_ned_m_s) else None
        obs = observer_start(t, p0, vp)
    yaw = inputs.euler_rad[2]
    ctrl: HomingState | BaselineState
    ctrl = baseline_start() if cfg.controller is ControllerKind.BASELINE else homing_start(t, yaw)
    psi_t = yaw
    if inputs.v_platform_ned_m_s is not None and _finite3(inputs.v_platform_ned_m_s):
        psi_t, _ = platform_heading(inputs.v_platform_ned_m_s, (0.0, 0.0, 0.0), yaw, 0.0)
    return FlightState(
        t_s=t,
        phase=Phase.SEARCH,
        sup=supervisor_start(t),
        obs=obs,
        guid=None,
        ctrl=ctrl,
        yaw_hold_rad=yaw,
        psi_t_rad=psi_t,
        t_last_platform_s=t if obs is not None else -math.inf,
        hold_p_ned_m=None if obs is not None else inputs.p_ned_m,
        last_p_e_norm_m=math.inf,
        last_rel_speed_m_s=math.inf,
        last_thrust_n=cfg.airframe.mass_kg * cfg.airframe.gravity_m_s2,
        touchdown_thrust_n=0.0,
        rejected_inputs=0,
        t_entry_s=t,
        guard=GuardState(),
    )


def flight_step(
    cfg: FlightConfig, state: FlightState, inputs: FlightInputs
) -> tuple[FlightState, FlightOutput]:
    """One control step (pure). Robust to jitter and repeated t_s (dt = 0 advances nothing).

    The stages, in order, each a pure function of what the earlier ones gave:
    :func:`measurement_stage` (clock, sanitised measurements) -> :func:`observer_stage` (9) ->
    :func:`supervisor_stage` (phases, Fig. 2; divergence guards) -> :func:`turn_stage` (the
    platform's acceleration and heading) -> :func:`view_stage` (view pole, sphere geometry) ->
    :func:`sphere_stage` (guidance state on the phase transitions) -> :func:`target_stage`
    (p_e and the feed-forward of (2)/(3) or (48), the intercept) -> :func:`controller_stage`
    ((17)-(43) or the baseline) -> :func:`touchdown_stage` (thrust ramp) -> :func:`dob_stage` (the
    rate disturbance observer (G10)-(G12)) -> :func:`output_stage`
    (the guidance ODEs advance, the next state, the diagnostics).
    """
    m = measurement_stage(state, inputs)
    obs, t_plat = observer_stage(cfg, state, m, inputs.v_ned_m_s)
    sup, guard, transitions = supervisor_stage(cfg, state, inputs, m, obs)
    phase = sup.phase
    plat = turn_stage(cfg, state, m, obs)
    pole, pole_h, gcfg = view_stage(cfg, state, obs, plat, phase, m.dt_s)
    before = _view_geometry_stage(cfg.guidance, state.view_error_m, plat.a_r_ned_m_s2, state.phase)
    guid = sphere_stage(
        gcfg,
        state.guid,
        transitions,
        obs,
        pole,
        pole_h,
        plat.psi_t_rad,
        start_radius_m=before.sphere_radius_m,
    )
    blind = obs is None or (m.t_s - t_plat > cfg.supervisor.blind_hold_s and phase not in _VISION_PHASES)
    if obs is None or blind:
        target = hold_target(state, inputs.p_ned_m, phase)
    else:
        target = target_stage(cfg, gcfg, state, inputs, m, obs, phase, guid, pole, pole_h, plat)
    ctrl, cmd = controller_stage(cfg, state, inputs, m, phase, plat.psi_t_rad, target)
    touchdown_thrust = touchdown_start_stage(cfg, state, transitions)
    thrust, rate_sp = touchdown_stage(
        cfg.supervisor, inputs, obs, plat.a_r_ned_m_s2, m.t_s - sup.t_phase_s, phase, cmd, touchdown_thrust
    )
    dob, rate_sp = dob_stage(cfg, state.dob, inputs, m.t_s, phase, rate_sp, cmd.saturated)
    guid, p_e_norm, view_err, rel_speed = advance_stage(
        cfg, gcfg, state, inputs, m, phase, guid, blind, target
    )
    new_state = _make_state(
        t_s=m.t_s,
        phase=phase,
        sup=sup,
        obs=obs,
        guid=guid,
        ctrl=ctrl,
        yaw_hold_rad=state.yaw_hold_rad,
        psi_t_rad=plat.psi_t_rad,
        t_last_platform_s=t_plat,
        hold_p_ned_m=target.hold_p_ned_m,
        last_p_e_norm_m=p_e_norm,
        last_rel_speed_m_s=rel_speed,
        last_thrust_n=thrust,
        touchdown_thrust_n=touchdown_thrust,
        rejected_inputs=m.rejected_inputs,
        t_entry_s=state.t_entry_s,
        guard=guard,
        pole_ned=pole,
        view_error_m=view_err,
        turn=plat.turn,
        intercept_v_h_m_s=target.intercept_v_h_m_s,
        dob=dob,
    )
    out = _make_output(
        thrust_n=thrust,
        rate_frd_rad_s=rate_sp,
        phase=phase,
        transitions=transitions,
        request_disarm=phase is Phase.LANDED,
        diag=diag_stage(inputs, new_state, target, cmd, rate_sp, blind, m.vision is not None),
    )
    return new_state, out


@dataclass(frozen=True, slots=True)
class StepMeasurements:
    """The step's clock and its optional measurements, sanitised (:func:`measurement_stage`)."""

    t_s: float  # the sample's time, never before the previous step's
    dt_s: float  # since the previous step: 0 for a repeated or older sample, at most _MAX_DT_S
    vision: VisionFix | None
    p_rel_gps_ned_m: Vec3 | None
    v_platform_ned_m_s: Vec3 | None
    rejected_inputs: int  # the running count, this step's dropped measurements included


def measurement_stage(state: FlightState, inputs: FlightInputs) -> StepMeasurements:
    """The step's clock (never run backwards; a gap is integrated as at most ``_MAX_DT_S``) and its
    optional measurements, a non-finite one dropped and counted. A non-finite vehicle state raises
    :class:`FlightInputError` naming the field."""
    _check_vehicle(inputs)
    t = inputs.t_s
    dt = t - state.t_s
    if not dt > 0.0:
        dt = 0.0
        t = state.t_s
    elif dt > _MAX_DT_S:
        dt = _MAX_DT_S
    rejected = state.rejected_inputs
    vision = inputs.vision
    if vision is not None and not (_finite1(vision.t_s) and _finite3(vision.p_rel_ned_m)):
        vision, rejected = None, rejected + 1
    gps = inputs.p_rel_gps_ned_m
    if gps is not None and not _finite3(gps):
        gps, rejected = None, rejected + 1
    vplat = inputs.v_platform_ned_m_s
    if vplat is not None and not _finite3(vplat):
        vplat, rejected = None, rejected + 1
    return _make_measurements(
        t_s=t, dt_s=dt, vision=vision, p_rel_gps_ned_m=gps, v_platform_ned_m_s=vplat, rejected_inputs=rejected
    )


def observer_stage(
    cfg: FlightConfig, state: FlightState, m: StepMeasurements, v_ned_m_s: Vec3
) -> tuple[ObserverState | None, float]:
    """The observer (9) and the last time the platform was measured.

    Started on the first measurement (vision, else the GPS difference); then predicted with the
    vehicle's velocity and corrected by a vision fix (delay-compensated), else by the GPS difference
    when no fix has come for ``vision_lost_timeout_s``; a fresh platform velocity is fused into v_hat_R.
    """
    obs = state.obs
    t = m.t_s
    t_plat = state.t_last_platform_s
    vision, gps, vplat = m.vision, m.p_rel_gps_ned_m, m.v_platform_ned_m_s
    if obs is None:
        if vision is not None:
            return observer_start(t, vision.p_rel_ned_m, vplat), t
        if gps is not None:
            return observer_start(t, gps, vplat), t
        return None, t_plat
    vision_recent = t - state.sup.t_last_vision_s <= cfg.supervisor.vision_lost_timeout_s
    obs = observer_predict(cfg.observer, obs, t, v_ned_m_s)
    if vision is not None:
        obs = observer_correct_delayed(cfg.observer, obs, vision.t_s, vision.p_rel_ned_m)
        t_plat = t
    elif gps is not None and not vision_recent:
        obs = observer_correct_gps(cfg.observer, obs, gps, m.dt_s)
        t_plat = t
    if vplat is not None:
        obs = observer_fuse_platform_velocity(cfg.observer, obs, vplat, m.dt_s)
    return obs, t_plat


def supervisor_stage(
    cfg: FlightConfig,
    state: FlightState,
    inputs: FlightInputs,
    m: StepMeasurements,
    obs: ObserverState | None,
) -> tuple[SupervisorState, GuardState, tuple[Transition, ...]]:
    """The supervisor's phase logic (Fig. 2) on this step's view, then the divergence guards (ABORT).

    The errors it judges are the previous step's; the height above the deck is the observer's."""
    height = obs.p_hat_ned_m[2] if obs is not None else math.inf
    gps = m.p_rel_gps_ned_m
    view = _make_view(
        t_s=m.t_s,
        chi=bool(inputs.chi),
        landed=bool(inputs.landed),
        vision_new=m.vision is not None,
        gps_range_m=math.sqrt(gps[0] ** 2 + gps[1] ** 2 + gps[2] ** 2) if gps is not None else None,
        p_e_norm_m=state.last_p_e_norm_m,
        rel_speed_m_s=state.last_rel_speed_m_s,
        height_above_deck_m=height,
        sink_rel_m_s=(inputs.v_ned_m_s[2] - obs.v_hat_r_ned_m_s[2]) if obs is not None else 0.0,
    )
    sup, transitions = supervisor_step(cfg.supervisor, state.sup, view)
    guard, sup, transitions = _guard_stage(cfg.guards, state, inputs, m.t_s, height, sup, transitions)
    return sup, guard, transitions


@dataclass(frozen=True, slots=True)
class PlatformMotion:
    """The platform's motion the guidance uses this step (:func:`turn_stage`)."""

    turn: TurnState  # the turn-rate model (companion/turnrate.py)
    a_r_ned_m_s2: Vec3  # the platform's acceleration: the observer's, blended with the coordinated turn
    psi_t_rad: float  # the platform heading psi_t
    dpsi_t_rad_s: float  # its rate


def turn_stage(
    cfg: FlightConfig, state: FlightState, m: StepMeasurements, obs: ObserverState | None
) -> PlatformMotion:
    """The turn model (coordinated turn at speed) and the platform heading psi_t: from the broadcast
    velocity when fresh, else from the observer's v_hat_R. Without an observer: no acceleration, the
    heading held."""
    turn = turn_update(cfg.turn, state.turn, m.t_s, m.v_platform_ned_m_s)
    if obs is None:
        return _make_platform(turn=turn, a_r_ned_m_s2=_ZERO3, psi_t_rad=state.psi_t_rad, dpsi_t_rad_s=0.0)
    a_plat = blend_acceleration(cfg.turn, turn, obs.v_hat_r_ned_m_s, obs.a_hat_r_ned_m_s2)
    vplat = m.v_platform_ned_m_s
    v_src = vplat if vplat is not None else obs.v_hat_r_ned_m_s
    psi_t, dpsi_t = platform_heading(v_src, a_plat, state.psi_t_rad, cfg.guidance.heading_min_speed_m_s)
    return _make_platform(turn=turn, a_r_ned_m_s2=a_plat, psi_t_rad=psi_t, dpsi_t_rad_s=dpsi_t)


def view_stage(
    cfg: FlightConfig,
    state: FlightState,
    obs: ObserverState | None,
    plat: PlatformMotion,
    phase: Phase,
    dt_s: float,
) -> tuple[Vec3, Vec3, GuidanceConfig]:
    """The view pole (NED, and in the heading frame) and the guidance config with the sphere's
    radius and the orbit's inclination for this phase (issue 10.1, companion/guidance.py)."""
    pole = _view_pole_stage(cfg, state.pole_ned, obs, plat.a_r_ned_m_s2, dt_s)
    gcfg = _view_geometry_stage(cfg.guidance, state.view_error_m, plat.a_r_ned_m_s2, phase)
    return pole, to_heading_frame(pole, plat.psi_t_rad), gcfg


def sphere_stage(
    gcfg: GuidanceConfig,
    guid: GuidanceState | None,
    transitions: tuple[Transition, ...],
    obs: ObserverState | None,
    pole: Vec3,
    pole_h: Vec3,
    psi_t_rad: float,
    *,
    start_radius_m: float | None = None,
) -> GuidanceState | None:
    """The spherical guidance state across this step's transitions: started at the near-side point
    (2)/(3) on entering a phase on the sphere (if not on it already), dropped on SEARCH / HOMING.
    ``start_radius_m``: the radius of the sphere the phase before aimed on (default: this phase's)."""
    for tr in transitions:
        if tr.to_phase in _ON_SPHERE:
            if guid is None and obs is not None:
                # the sphere starts where the phase before aimed, on its own sphere (the near side of
                # HOMING is farther out than the orbit's sphere when the view error is large): the
                # orbit's (52) then brings ell in. Started on the orbit's sphere, the target jumped
                # 2 m at the hand-over, and the supervisor sent it back to HOMING for good.
                max_incl = math.radians(gcfg.max_homing_inclination_deg)
                radius = gcfg.sphere_radius_m if start_radius_m is None else start_radius_m
                guid = sphere_start_about(
                    near_side_target_about(obs.p_hat_ned_m, radius, max_incl, pole),
                    psi_t_rad,
                    pole_h,
                )
        elif tr.to_phase in _OFF_SPHERE:
            guid = None
    return guid


def touchdown_start_stage(
    cfg: FlightConfig, state: FlightState, transitions: tuple[Transition, ...]
) -> float:
    """The thrust the TOUCHDOWN ramp starts from: on entering TOUCHDOWN the last thrust, at most
    ``touchdown_start_thrust_g`` of the weight (leaning against a fast deck's drag the vehicle holds
    more than its weight in thrust, which lifts it off again once the contact has levelled it: SIH at
    5 m/s, 11 N on 9.8, a bounce, then a crash sliding off); otherwise the previous value."""
    for tr in transitions:
        if tr.to_phase is Phase.TOUCHDOWN:
            air = cfg.airframe
            weight_n = air.mass_kg * air.gravity_m_s2
            return min(state.last_thrust_n, cfg.supervisor.touchdown_start_thrust_g * weight_n)
    return state.touchdown_thrust_n


@dataclass(frozen=True, slots=True)
class Target:
    """What the controller tracks this step (:func:`target_stage` / :func:`hold_target`)."""

    motion: TargetMotion  # the target relative to the platform, p_rt, and its derivatives
    sphere_rates: tuple[float, float, float, float]  # the guidance ODEs' rates (sphere_advance)
    p_e_ned_m: Vec3  # the tracking error p_Q - p_t
    v_ff_ned_m_s: Vec3  # the target's velocity (feed-forward)
    a_ff_ned_m_s2: Vec3  # the target's acceleration (feed-forward, drag included)
    hold_p_ned_m: Vec3 | None  # where the vehicle hovers while blind
    intercept_v_h_m_s: tuple[float, float] | None  # the intercept's command (slew-limited), SEARCH


def hold_target(state: FlightState, p_ned_m: Vec3, phase: Phase) -> Target:
    """Blind (no measurement of the platform for ``blind_hold_s``): hover where the vehicle was
    when it went blind, no feed-forward."""
    hold_p = state.hold_p_ned_m if state.hold_p_ned_m is not None else p_ned_m
    return _make_target(
        motion=_HOLD_MOTION,
        sphere_rates=_NO_RATES,
        p_e_ned_m=(p_ned_m[0] - hold_p[0], p_ned_m[1] - hold_p[1], p_ned_m[2] - hold_p[2]),
        v_ff_ned_m_s=_ZERO3,
        a_ff_ned_m_s2=_ZERO3,
        hold_p_ned_m=hold_p,
        intercept_v_h_m_s=state.intercept_v_h_m_s if phase is Phase.SEARCH else None,
    )


def target_stage(
    cfg: FlightConfig,
    gcfg: GuidanceConfig,
    state: FlightState,
    inputs: FlightInputs,
    m: StepMeasurements,
    obs: ObserverState,
    phase: Phase,
    guid: GuidanceState | None,
    pole: Vec3,
    pole_h: Vec3,
    plat: PlatformMotion,
) -> Target:
    """The target for this phase: the near-side point (2)/(3) turning with the platform, or on the
    sphere (48), (52)-(54); p_e = p_Q - p_t and the feed-forward v_hat_R + v_rt, a_hat_R + a_rt
    (plus the drag the target's velocity meets); in SEARCH far out the intercept (issue 10.3)."""
    mode = _SPHERE_MODE.get(phase)
    rates = _NO_RATES
    if mode is None or guid is None:
        max_incl = math.radians(gcfg.max_homing_inclination_deg)
        motion = turning_motion(
            near_side_target_about(obs.p_hat_ned_m, gcfg.sphere_radius_m, max_incl, pole),
            turn_rate(cfg.turn, plat.turn, obs.v_hat_r_ned_m_s),
        )
    else:
        motion, rates = sphere_target_about(
            gcfg, guid, mode, state.last_p_e_norm_m, plat.psi_t_rad, plat.dpsi_t_rad_s, pole_h
        )
    ph_, prt = obs.p_hat_ned_m, motion.p_rt_ned_m
    p_e = (-ph_[0] - prt[0], -ph_[1] - prt[1], -ph_[2] - prt[2])
    vh, ah = obs.v_hat_r_ned_m_s, plat.a_r_ned_m_s2
    vrt, art = motion.v_rt_ned_m_s, motion.a_rt_ned_m_s2
    v_ff = (vh[0] + vrt[0], vh[1] + vrt[1], vh[2] + vrt[2])
    a_ff = (ah[0] + art[0], ah[1] + art[1], ah[2] + art[2])
    icfg = cfg.intercept
    icept_v = None
    if phase is Phase.SEARCH and icfg.enabled and math.hypot(p_e[0], p_e[1]) > icfg.min_range_m:
        p_e, v_ff, a_ff, icept_v = intercept_blend(
            icfg,
            cfg.airframe.mass_kg,
            last_v_h_m_s=state.intercept_v_h_m_s,
            v_r_ned_m_s=vh,
            a_r_ned_m_s2=ah,
            mu_ned_m_s=inputs.v_ned_m_s,
            dt_s=m.dt_s,
            p_e_ned_m=p_e,
            v_ff_ned_m_s=v_ff,
            a_ff_ned_m_s2=a_ff,
            z_floor_ned_m=-ph_[2] - min(prt[2], -icfg.cruise_height_m),
        )
    drag_t = drag_acceleration(icfg, cfg.airframe.mass_kg, v_ff)
    return _make_target(
        motion=motion,
        sphere_rates=rates,
        p_e_ned_m=p_e,
        v_ff_ned_m_s=v_ff,
        a_ff_ned_m_s2=(a_ff[0] + drag_t[0], a_ff[1] + drag_t[1], a_ff[2] + drag_t[2]),
        hold_p_ned_m=None,
        intercept_v_h_m_s=icept_v,
    )


def intercept_blend(
    icfg: InterceptConfig,
    mass_kg: float,
    *,
    last_v_h_m_s: tuple[float, float] | None,
    v_r_ned_m_s: Vec3,
    a_r_ned_m_s2: Vec3,
    mu_ned_m_s: Vec3,
    dt_s: float,
    p_e_ned_m: Vec3,
    v_ff_ned_m_s: Vec3,
    a_ff_ned_m_s2: Vec3,
    z_floor_ned_m: float,
) -> tuple[Vec3, Vec3, Vec3, tuple[float, float]]:
    """Issue 10.3, in SEARCH beyond ``min_range_m``: a collision course to the predicted meeting
    point (companion/intercept.py: lead- and slew-limited from ``last_v_h_m_s``, else from the
    vehicle's velocity mu); from 2 min_range in to min_range it hands over linearly to the ordinary
    homing (position feedback). The vertical error: ``z_floor_ned_m`` (at least ``cruise_height_m``
    above the deck while far: the near side of a small sphere seen from tens of metres is its rim,
    ~1 m up), handed over with the same blend. Returns p_e, v_ff, a_ff and the velocity command."""
    p_e, v_ff, a_ff = p_e_ned_m, v_ff_ned_m_s, a_ff_ned_m_s2
    vh, ah, mu = v_r_ned_m_s, a_r_ned_m_s2, mu_ned_m_s
    d_h = math.hypot(p_e[0], p_e[1])
    ic = intercept_velocity(icfg, mass_kg, (-p_e[0], -p_e[1]), (vh[0], vh[1]), (ah[0], ah[1]))
    mu_h = (mu[0], mu[1])
    v_cmd = lead_limited(icfg, ic.v_cmd_h_m_s, mu_h)
    v_cmd = slewed(icfg, v_cmd, last_v_h_m_s if last_v_h_m_s is not None else mu_h, dt_s)
    w = min(1.0, (d_h - icfg.min_range_m) / icfg.min_range_m)
    v_ff = (v_ff[0] + (v_cmd[0] - v_ff[0]) * w, v_ff[1] + (v_cmd[1] - v_ff[1]) * w, v_ff[2])
    a_ff = (a_ff[0] * (1.0 - w), a_ff[1] * (1.0 - w), a_ff[2])
    p_e = (p_e[0] * (1.0 - w), p_e[1] * (1.0 - w), p_e[2] + (z_floor_ned_m - p_e[2]) * w)
    return p_e, v_ff, a_ff, v_cmd


def controller_stage(
    cfg: FlightConfig,
    state: FlightState,
    inputs: FlightInputs,
    m: StepMeasurements,
    phase: Phase,
    psi_t_rad: float,
    target: Target,
) -> tuple[HomingState | BaselineState, ControlCommand]:
    """The controller on this step's target: the homing controller (17)-(43) or the PX4-style
    baseline, its tilt limit (SEARCH's own for homing) scaled by the entry envelope (E1); the yaw
    reference is psi_t (yaw_mode "platform") or the yaw held at entry. The adaptive laws run in
    HOMING, ORBIT and DESCENT; LANDED holds level."""
    yaw_ref = psi_t_rad if cfg.guidance.yaw_mode is YawMode.PLATFORM else state.yaw_hold_rad
    if cfg.controller is ControllerKind.BASELINE:
        tilt_max = cfg.baseline.tilt_max_deg
    else:
        tilt_max = cfg.homing.search_tilt_max_deg if phase is Phase.SEARCH else cfg.homing.tilt_max_deg
    ref = _make_ref(
        p_e_ned_m=target.p_e_ned_m,
        v_ff_ned_m_s=target.v_ff_ned_m_s,
        a_ff_ned_m_s2=target.a_ff_ned_m_s2,
        yaw_ref_rad=yaw_ref,
        adapt=phase in _ADAPTING,
        level=phase is Phase.LANDED,
        search=phase is Phase.SEARCH,
        envelope=envelope(cfg.entry, tilt_max, m.t_s - state.t_entry_s),
    )
    veh = _make_veh(
        mu_ned_m_s=inputs.v_ned_m_s,
        euler_rad=inputs.euler_rad,
        rate_frd_rad_s=inputs.rate_frd_rad_s,
        r_b_i=rotation_zyx(*inputs.euler_rad),
    )
    if cfg.controller is ControllerKind.BASELINE:
        assert isinstance(state.ctrl, BaselineState)
        return baseline_step(cfg.baseline, cfg.airframe, state.ctrl, m.t_s, m.dt_s, ref, veh)
    assert isinstance(state.ctrl, HomingState)
    return homing_step(cfg.homing, cfg.airframe, state.ctrl, m.t_s, m.dt_s, ref, veh)


def touchdown_stage(
    sup_cfg: SupervisorConfig,
    inputs: FlightInputs,
    obs: ObserverState | None,
    a_r_ned_m_s2: Vec3,
    t_in_phase_s: float,
    phase: Phase,
    cmd: ControlCommand,
    start_thrust_n: float,
) -> tuple[float, Vec3]:
    """The thrust and rates sent: the controller's, but in TOUCHDOWN the thrust ramped down
    (:func:`_touchdown_thrust`) and in LANDED zero thrust and rates."""
    if phase is Phase.TOUCHDOWN:
        thrust = _touchdown_thrust(
            sup_cfg, inputs, obs, a_r_ned_m_s2, t_in_phase_s, cmd.thrust_n, start_thrust_n
        )
        return thrust, cmd.rate_frd_rad_s
    if phase is Phase.LANDED:
        return 0.0, (0.0, 0.0, 0.0)
    return cmd.thrust_n, cmd.rate_frd_rad_s


def dob_stage(
    cfg: FlightConfig,
    st: DobState,
    inputs: FlightInputs,
    t_s: float,
    phase: Phase,
    rate_sp: Vec3,
    saturated: bool = False,
) -> tuple[DobState, Vec3]:
    """The rate disturbance observer (G10)-(G12) on the paper controller's setpoint, in the air (not in
    TOUCHDOWN or LANDED, nor while the autopilot reports the vehicle on the ground); its estimate
    held while the controller is at a limit (``saturated``: at the tilt limit the rate loop's
    allocation saturates and departs from the linear model, docs/GAINS.md), and fed forward while
    tracking the deck (HOMING, ORBIT, DESCENT: not in the chase of SEARCH, at the tilt limit)."""
    airborne = (
        cfg.controller is not ControllerKind.BASELINE
        and phase is not Phase.TOUCHDOWN
        and phase is not Phase.LANDED
        and not inputs.landed
    )
    return dob_step(
        cfg.disturbance,
        cfg.rate_model,
        st,
        t_s,
        airborne,
        rate_sp,
        inputs.rate_frd_rad_s,
        hold=saturated,
        feed=phase in _VISION_PHASES,
    )


def advance_stage(
    cfg: FlightConfig,
    gcfg: GuidanceConfig,
    state: FlightState,
    inputs: FlightInputs,
    m: StepMeasurements,
    phase: Phase,
    guid: GuidanceState | None,
    blind: bool,
    target: Target,
) -> tuple[GuidanceState | None, float, float, float]:
    """After the controller: the guidance ODEs advance over dt (not while blind), and the errors the
    next step's supervisor judges: |p_e|, the low-passed view error (on the sphere, converged) and
    the low-passed relative speed |mu - v_ff| (a noisy GPS velocity, plain GPS 0.3 m/s, would
    otherwise keep it above homing_rel_speed_m_s however well it tracks).
    Returns the guidance state, |p_e|, the view error and the relative speed."""
    dt = m.dt_s
    if guid is not None and not blind and dt > 0.0:
        guid = sphere_advance(gcfg, guid, target.sphere_rates, dt)
    p_e, v_ff, mu = target.p_e_ned_m, target.v_ff_ned_m_s, inputs.v_ned_m_s
    p_e_norm = math.sqrt(p_e[0] ** 2 + p_e[1] ** 2 + p_e[2] ** 2)
    view_err = state.view_error_m
    if phase in _FOLLOWING:
        view_err += (min(p_e_norm, 1.0) - view_err) * lowpass_gain(dt, gcfg.view_error_tau_s)
    rel_speed = math.sqrt((mu[0] - v_ff[0]) ** 2 + (mu[1] - v_ff[1]) ** 2 + (mu[2] - v_ff[2]) ** 2)
    rel_speed = _lowpassed(state.last_rel_speed_m_s, rel_speed, dt, cfg.supervisor.rel_speed_tau_s)
    return guid, p_e_norm, view_err, rel_speed


def diag_stage(
    inputs: FlightInputs,
    state: FlightState,
    target: Target,
    cmd: ControlCommand,
    rate_sp_frd_rad_s: Vec3,
    blind: bool,
    vision_used: bool,
) -> FlightDiag:
    """The step's diagnostics (the paper's figures 4-9) from the new ``state``, the target tracked
    and the controller's command; p_t = p_Q + p_hat + p_rt (or p_Q - p_e while blind)."""
    obs, g, ctrl = state.obs, state.guid, state.ctrl
    pq, p_e, prt = inputs.p_ned_m, target.p_e_ned_m, target.motion.p_rt_ned_m
    if obs is not None and not blind:
        ph = obs.p_hat_ned_m
        p_t = (pq[0] + ph[0] + prt[0], pq[1] + ph[1] + prt[1], pq[2] + ph[2] + prt[2])
    else:
        p_t = (pq[0] - p_e[0], pq[1] - p_e[1], pq[2] - p_e[2])
    if isinstance(ctrl, HomingState):
        rho_hat, theta_hat, sigma_hat = ctrl.rho_hat_m_s, ctrl.theta_hat, ctrl.sigma_hat_frd_m_s2
    else:
        nan = math.nan
        rho_hat, theta_hat, sigma_hat = nan, (nan,) * 9, (nan, nan, nan)
    return _make_diag(
        t_s=state.t_s,
        phase_index=_PHASE_INDEX[state.phase],
        p_t_ned_m=p_t,
        p_e_ned_m=p_e,
        th_p_m_s=cmd.th_p_m_s,
        rb3e=cmd.rb3e,
        mu_e_ned_m_s=cmd.mu_e_ned_m_s,
        mu_star_ned_m_s=cmd.mu_star_ned_m_s,
        psi_e_rad=cmd.psi_e_rad,
        rho_hat_m_s=rho_hat,
        theta_hat_m_s=theta_hat,
        sigma_hat_frd_m_s2=sigma_hat,
        p_hat_ned_m=obs.p_hat_ned_m if obs is not None else _ZERO3,
        v_hat_r_ned_m_s=obs.v_hat_r_ned_m_s if obs is not None else _ZERO3,
        a_hat_r_ned_m_s2=obs.a_hat_r_ned_m_s2 if obs is not None else _ZERO3,
        ell_m=g.ell_m if g is not None else math.sqrt(prt[0] ** 2 + prt[1] ** 2 + prt[2] ** 2),
        lambda_t_rad=g.lam_rad if g is not None else math.nan,
        rho_t_rad=g.rho_rad if g is not None else math.nan,
        psi_t_rad=state.psi_t_rad,
        chi=1.0 if inputs.chi else 0.0,
        alpha_cmd_rad_s=cmd.alpha_cmd_rad_s,
        rate_sp_frd_rad_s=rate_sp_frd_rad_s,
        thrust_n=state.last_thrust_n,
        saturated=1.0 if cmd.saturated else 0.0,
        rejected_inputs=float(state.rejected_inputs),
        vision_fix=1.0 if vision_used else 0.0,
    )


# keyword constructors of the objects rebuilt every step (mathutil.frozen_maker: the same frozen
# objects as their __init__, half the cost, every field named)
_make_view = frozen_maker(SupervisorView, keywords=True)
_make_ref = frozen_maker(TrackingReference, keywords=True)
_make_veh = frozen_maker(VehicleSample, keywords=True)
_make_measurements = frozen_maker(StepMeasurements, keywords=True)
_make_platform = frozen_maker(PlatformMotion, keywords=True)
_make_target = frozen_maker(Target, keywords=True)
_ZERO3: Vec3 = (0.0, 0.0, 0.0)
_NO_RATES = (0.0, 0.0, 0.0, 0.0)
_HOLD_MOTION = zero_motion(_ZERO3)
_ON_SPHERE = (Phase.ORBIT, Phase.DESCENT, Phase.REACQUIRE, Phase.HOLD, Phase.ABORT)  # sphere_stage starts it
_OFF_SPHERE = (Phase.SEARCH, Phase.HOMING)  # sphere_stage drops it


def _guard_stage(
    gcfg: GuardConfig,
    state: FlightState,
    inputs: FlightInputs,
    t: float,
    height: float,
    sup: SupervisorState,
    transitions: tuple[Transition, ...],
) -> tuple[GuardState, SupervisorState, tuple[Transition, ...]]:
    """Divergence guards (companion/guards.py): out of the envelope -> ABORT (climb; the daemon
    hands over to Hold). Returns the guard state and the supervisor's, with the ABORT added."""
    guard = state.guard
    if not gcfg.enabled or sup.phase in _GUARD_FREE:
        return guard, sup, transitions
    view = GuardView(
        t, inputs.euler_rad, inputs.v_ned_m_s[2], height, state.last_p_e_norm_m, sup.phase in _VISION_PHASES
    )
    guard = guards_step(gcfg, guard, view)
    if guard.tripped:
        tr = Transition(t, sup.phase, Phase.ABORT, f"guard: {guard.tripped}")
        sup = replace(sup, phase=Phase.ABORT, t_phase_s=t)
        transitions = (*transitions, tr)
    return guard, sup, transitions


def _touchdown_thrust(
    sup_cfg: SupervisorConfig,
    inputs: FlightInputs,
    obs: ObserverState | None,
    a_plat: Vec3,
    t_in_phase_s: float,
    thrust_n: float,
    start_thrust_n: float,
) -> float:
    """The thrust in TOUCHDOWN: the controller's, ramped down from ``start_thrust_n`` to zero.

    Not ramped while the vehicle sinks fast (contact was declared early, it is still in the air):
    then the controller's own thrust arrests the sink until the deck stops it; nor while the deck
    speeds up or brakes before the autopilot reports the vehicle on it (then held at the start
    value): the thrust's horizontal part is what keeps the vehicle with the deck until the feet
    touch (a 1 m/s^2 deck left a ramped-down vehicle 0.3 m/s behind at contact)."""
    sink = inputs.v_ned_m_s[2] - (obs.v_hat_r_ned_m_s[2] if obs is not None else 0.0)
    if sink >= sup_cfg.touchdown_max_sink_m_s:
        return thrust_n
    deck_steady = math.hypot(a_plat[0], a_plat[1]) < sup_cfg.touchdown_max_deck_accel_m_s2
    if not (deck_steady or inputs.landed):
        return min(thrust_n, start_thrust_n)
    frac = 1.0 - t_in_phase_s / sup_cfg.touchdown_ramp_s
    return min(thrust_n, start_thrust_n * (frac if frac > 0.0 else 0.0))


def _view_pole_stage(
    cfg: FlightConfig, pole: Vec3, obs: ObserverState | None, a_plat: Vec3, dt: float
) -> Vec3:
    """The low-passed view pole (guidance.view_pole): along the thrust the platform's motion needs."""
    gcfg = cfg.guidance
    if obs is None or not gcfg.align_with_thrust or not dt > 0.0:
        return pole
    air = cfg.airframe
    drag_r = drag_acceleration(cfg.intercept, air.mass_kg, obs.v_hat_r_ned_m_s)
    raw = view_pole(gcfg, a_plat, drag_r, air.gravity_m_s2)
    k = lowpass_gain(dt, gcfg.pole_tau_s)
    px, py, pz = (
        pole[0] + (raw[0] - pole[0]) * k,
        pole[1] + (raw[1] - pole[1]) * k,
        pole[2] + (raw[2] - pole[2]) * k,
    )
    pn = math.sqrt(px * px + py * py + pz * pz)
    return (px / pn, py / pn, pz / pn)


def _view_geometry_stage(gcfg: GuidanceConfig, view_err: float, a_plat: Vec3, phase: Phase) -> GuidanceConfig:
    """The guidance config with the sphere radius and orbit inclination chosen from the camera's
    view (guidance.view_geometry / view_range_m) for this phase and the expected error."""
    e_view = max(view_err, gcfg.view_error_per_accel_s2 * math.hypot(a_plat[0], a_plat[1]))
    max_incl = math.radians(gcfg.max_homing_inclination_deg)
    mode_now = _SPHERE_MODE.get(phase)
    if mode_now is SphereMode.ORBIT or mode_now is SphereMode.DESCEND:
        ell_view, rho_orbit = view_geometry(gcfg, e_view)
    else:  # the near side of SEARCH / HOMING and the climb: room for max_incl plus the error
        ell_view, rho_orbit = view_range_m(gcfg, e_view, max_incl), math.radians(gcfg.orbit_inclination_deg)
    if ell_view != gcfg.sphere_radius_m or rho_orbit != math.radians(gcfg.orbit_inclination_deg):
        gcfg = replace(gcfg, sphere_radius_m=ell_view, orbit_inclination_deg=math.degrees(rho_orbit))
    return gcfg


_make_state = frozen_maker(FlightState, keywords=True)
_make_diag = frozen_maker(FlightDiag, keywords=True)
_make_output = frozen_maker(FlightOutput, keywords=True)


#: the phases in which the adaptive laws (18), (19), (28) run: on vision, near the target. HOMING
#: too: without sigma_hat's integral action a steady model error (the deck's turn, a disturbance
#: force, a hover-thrust estimate that is off) leaves a steady tracking error of 0.3-0.6 m there,
#: above the supervisor's homing_error_m, and the hand-over to the orbit waits for luck
_ADAPTING = (Phase.HOMING, Phase.ORBIT, Phase.DESCENT)
_FOLLOWING = (Phase.ORBIT, Phase.DESCENT, Phase.REACQUIRE, Phase.HOLD)  # on the sphere, converged
_VISION_PHASES = tuple(VISION_PHASES)  # tuple membership compares identities (Enum hashing is slow)
_GUARD_FREE = (Phase.TOUCHDOWN, Phase.LANDED, Phase.ABORT)  # on the deck, or aborted already
_SPHERE_MODE = {
    Phase.ORBIT: SphereMode.ORBIT,
    Phase.DESCENT: SphereMode.DESCEND,
    Phase.REACQUIRE: SphereMode.CLIMB,
    Phase.HOLD: SphereMode.CLIMB,
    Phase.ABORT: SphereMode.CLIMB,
    Phase.TOUCHDOWN: SphereMode.DESCEND,  # keep pressing toward the deck while the thrust ramps down
    Phase.LANDED: SphereMode.FREEZE,
}


def _lowpassed(prev: float, new: float, dt_s: float, tau_s: float) -> float:
    """First-order low-pass step (exact discretisation); a non-finite prev starts at new."""
    if not math.isfinite(prev) or not dt_s > 0.0:
        return new if not math.isfinite(prev) else prev
    return prev + (new - prev) * lowpass_gain(dt_s, tau_s)


def _finite3(v: Vec3 | None) -> bool:
    # a sum of finite floats is finite (barring overflow beyond 1e308, refused too); nan/inf propagate
    try:
        return v is not None and len(v) == 3 and math.isfinite(v[0] + v[1] + v[2])
    except TypeError:
        return False


def _finite1(x: object) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def _first_measurement(inputs: FlightInputs) -> Vec3 | None:
    if inputs.vision is not None and _finite3(inputs.vision.p_rel_ned_m) and _finite1(inputs.vision.t_s):
        return inputs.vision.p_rel_ned_m
    if inputs.p_rel_gps_ned_m is not None and _finite3(inputs.p_rel_gps_ned_m):
        return inputs.p_rel_gps_ned_m
    return None


def _check_vehicle(inputs: FlightInputs) -> None:
    if not _finite1(inputs.t_s):
        raise FlightInputError(f"t_s must be finite (got {inputs.t_s!r})")
    p, v, e, w = inputs.p_ned_m, inputs.v_ned_m_s, inputs.euler_rad, inputs.rate_frd_rad_s
    try:
        ok = math.isfinite(p[0] + p[1] + p[2] + v[0] + v[1] + v[2] + e[0] + e[1] + e[2] + w[0] + w[1] + w[2])
        ok = ok and len(p) == len(v) == len(e) == len(w) == 3
    except (TypeError, IndexError):
        ok = False
    if not ok:
        for name in ("p_ned_m", "v_ned_m_s", "euler_rad", "rate_frd_rad_s"):
            x = getattr(inputs, name)
            if not _finite3(x):
                raise FlightInputError(f"{name} must be three finite numbers (got {x!r}): sample skipped")
