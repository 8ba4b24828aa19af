"""Contact with the world: the ground plane and the platform box; touchdown, crash, riding along.

Geometry (docs/CONTRACTS.md): the ground is the plane z = ``world.ground_z_m``.  The platform
is a box ``deck_length_m`` (along its heading) x ``deck_width_m`` whose top is
``deck_height_m`` above the ground: the deck top is at z = ground_z - deck_height + p_R,z
(= 0 for the paper), its sides go down to the ground.

Contact model: **one contact point**, the feet, at the CoG offset by ``feet_below_cog_m``
along body z (a four-legged gear would add roll/pitch moments at contact; we level the
vehicle on a safe touchdown instead).  The CoG itself is also tested against the box, so a
heavily tilted vehicle cannot fly its body into the side.  Rotor arms have no collision.

:func:`resolve_contact` is called after *every* physics step (``advance`` does so):

- flying, feet reach the deck top inside the footprint (coming from above: the penetration
  is at most one step of relative sink plus 2 cm) -> TOUCHDOWN if the relative vertical speed,
  relative horizontal speed (against the deck point under the feet, including the deck's yaw
  rate) and the tilt are within ``[world]`` limits, else CRASH;
- flying, feet or CoG inside the box any deeper -> CRASH "hit the side of the platform";
- flying, feet reach the ground -> TOUCHDOWN on the GROUND (a normal landing, e.g. AUTO.LAND)
  within the same limits, else CRASH;
- landed (on deck or ground): the vehicle rides along, level, at its recorded position in the
  surface frame with the surface's velocity, until the rotor thrust exceeds the weight and
  the free step (integrated from the pinned state) moves it up, away from the surface ->
  LIFTOFF (so a downward disturbance force keeps it down a little longer).

After a CRASH the vehicle is also held on the surface it hit (the run is over; the SITL
decides what to do with it).  The vehicle boots resting on the ground (:func:`initial_landed`).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from sitl.config import DisturbanceKind, PhysicsConfig, Trajectory
from sitl.disturbances import disturbance_at
from sitl.dynamics import (
    PHYSICS_DT_S,
    DynamicsParams,
    Rotor4,
    Vec3,
    VehicleState,
    Wrench,
    dynamics_params,
    euler_from_quat,
    step,
)

if TYPE_CHECKING:
    import numpy as np
from sitl.config import Airframe
from sitl.dynamics import rotor_wrench
from sitl.mixer import MixerResult, Px4Allocation, _new_result, allocate_px4, mix, px4_allocation
from sitl.platform import PlatformState, platform_state
from sitl.ratecontrol import (
    Px4LoopState,
    Px4RateConfig,
    RateController,
    RateControlState,
    RateLaw,
    px4_coeffs,
    px4_rate_config_scaled,
    px4_rate_step,
)

_PENETRATION_TOL_M = 0.02


class Surface(enum.Enum):
    GROUND = "ground"
    DECK = "deck"


class ContactOutcome(enum.Enum):
    NONE = "none"
    TOUCHDOWN = "touchdown"  # safe contact: on the DECK (the mission's goal) or on the GROUND
    CRASH = "crash"
    LIFTOFF = "liftoff"


@dataclass(frozen=True, slots=True)
class ContactEvent:
    """What happened at a contact; positions of the feet in the surface frame.

    For the deck: x along the platform heading, y to its right, from the deck top centre;
    for the ground: NED north/east.  ``v_rel_ned_m_s`` is the vehicle's velocity relative to
    the surface point under the feet.
    """

    outcome: ContactOutcome
    surface: Surface
    p_surface_m: tuple[float, float]
    v_rel_ned_m_s: Vec3
    tilt_rad: float
    reason: str = ""


@dataclass(frozen=True, slots=True)
class Landed:
    """The vehicle rests on ``surface`` at (x, y) in the surface frame with relative yaw."""

    surface: Surface
    x_m: float
    y_m: float
    yaw_rel_rad: float


@dataclass(frozen=True, slots=True)
class World:
    """Everything the contact and the physics loop need (build with :func:`make_world`).

    ``compiled``: the free-flight steps of :func:`advance_rate_controlled` run as one compiled
    call (sitl/kernel.py; the same floats as the interpreted loop, bit for bit).
    """

    cfg: PhysicsConfig
    params: DynamicsParams
    compiled: bool = False


@dataclass(frozen=True, slots=True)
class Advance:
    """Result of :func:`advance`: the new state, landed status, sim time and contact events."""

    state: VehicleState
    landed: Landed | None
    t_s: float
    events: tuple[tuple[float, ContactEvent], ...]  # (t_s, event)


def make_world(cfg: PhysicsConfig, *, compiled: bool = False) -> World:
    return World(cfg=cfg, params=dynamics_params(cfg.vehicle, cfg.world), compiled=compiled)


def deck_top_z_m(world: World, plat: PlatformState) -> float:
    """NED z of the deck top: ground_z - deck_height + p_R,z."""
    return world.cfg.world.ground_z_m - world.cfg.platform.deck_height_m + plat.p_ned_m[2]


def to_deck_frame(plat: PlatformState, p_ned_m: Vec3) -> Vec3:
    """A NED point in the deck frame: x along the heading, y right, z down, from p_R."""
    dx, dy, dz = p_ned_m[0] - plat.p_ned_m[0], p_ned_m[1] - plat.p_ned_m[1], p_ned_m[2] - plat.p_ned_m[2]
    c, s = math.cos(plat.yaw_rad), math.sin(plat.yaw_rad)
    return (c * dx + s * dy, -s * dx + c * dy, dz)


def initial_landed(world: World, state: VehicleState) -> Landed:
    """The boot condition: resting on the ground where the vehicle stands."""
    return Landed(Surface.GROUND, state.p_ned_m[0], state.p_ned_m[1], euler_from_quat(state.q)[2])


def _level(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


def pinned_state(world: World, state: VehicleState, plat: PlatformState, landed: Landed) -> VehicleState:
    """The vehicle riding on its surface: level, fixed in the surface frame, surface velocity."""
    feet = world.cfg.vehicle.feet_below_cog_m
    if landed.surface is Surface.GROUND:
        return VehicleState(
            p_ned_m=(landed.x_m, landed.y_m, world.cfg.world.ground_z_m - feet),
            v_ned_m_s=(0.0, 0.0, 0.0),
            q=_level(landed.yaw_rel_rad),
            rate_frd_rad_s=(0.0, 0.0, 0.0),
            rotor_thrust_n=state.rotor_thrust_n,
        )
    c, s = math.cos(plat.yaw_rad), math.sin(plat.yaw_rad)
    rx, ry = c * landed.x_m - s * landed.y_m, s * landed.x_m + c * landed.y_m
    r = plat.yaw_rate_rad_s
    v = plat.v_ned_m_s
    return VehicleState(
        p_ned_m=(plat.p_ned_m[0] + rx, plat.p_ned_m[1] + ry, deck_top_z_m(world, plat) - feet),
        v_ned_m_s=(v[0] - r * ry, v[1] + r * rx, v[2]),
        q=_level(plat.yaw_rad + landed.yaw_rel_rad),
        rate_frd_rad_s=(0.0, 0.0, r),
        rotor_thrust_n=state.rotor_thrust_n,
    )


def _judge(world: World, v_rel: Vec3, tilt: float) -> str:
    """Empty when the contact is within the touchdown limits, else the reason it is not."""
    w = world.cfg.world
    vh = math.hypot(v_rel[0], v_rel[1])
    reasons = []
    if v_rel[2] > w.touchdown_max_vz_m_s:
        reasons.append(f"vertical speed {v_rel[2]:.2f} m/s > {w.touchdown_max_vz_m_s} m/s")
    if vh > w.touchdown_max_vh_m_s:
        reasons.append(f"horizontal speed {vh:.2f} m/s > {w.touchdown_max_vh_m_s} m/s")
    if tilt > math.radians(w.touchdown_max_tilt_deg):
        reasons.append(f"tilt {math.degrees(tilt):.1f} deg > {w.touchdown_max_tilt_deg} deg")
    return "; ".join(reasons)


def resolve_contact(
    world: World,
    state: VehicleState,
    plat: PlatformState,
    landed: Landed | None,
    dt_s: float = PHYSICS_DT_S,
) -> tuple[VehicleState, ContactEvent | None, Landed | None]:
    """Apply ground/deck contact after a physics step: (state, event or None, landed or None).

    ``plat`` is the platform at the state's time; ``dt_s`` the step just taken (bounds how far the
    feet may have sunk through the deck top in one step).
    """
    if landed is not None:
        here = pinned_state(world, state, plat, landed)
        if sum(state.rotor_thrust_n) > world.params.weight_n and state.v_ned_m_s[2] < here.v_ned_m_s[2]:
            # thrust above the weight and the free step (taken from the pinned state) moved up
            free = VehicleState(
                here.p_ned_m, state.v_ned_m_s, state.q, state.rate_frd_rad_s, state.rotor_thrust_n
            )
            ev = ContactEvent(
                ContactOutcome.LIFTOFF, landed.surface, (landed.x_m, landed.y_m), (0.0, 0.0, 0.0), 0.0
            )
            return free, ev, None
        return here, None, landed

    cfg = world.cfg
    feet_m = cfg.vehicle.feet_below_cog_m
    qw, qx, qy, qz = state.q
    bz = (2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))
    p = state.p_ned_m
    feet = (p[0] + feet_m * bz[0], p[1] + feet_m * bz[1], p[2] + feet_m * bz[2])
    ground_z = cfg.world.ground_z_m
    top_z = deck_top_z_m(world, plat)
    if feet[2] < top_z and p[2] < top_z:
        return state, None, None  # above everything (the common case, cheap)
    half_l, half_w = 0.5 * cfg.platform.deck_length_m, 0.5 * cfg.platform.deck_width_m
    tilt = math.acos(max(-1.0, min(1.0, bz[2])))
    yaw = euler_from_quat(state.q)[2]
    fx, fy, _ = to_deck_frame(plat, feet)
    on_deck = abs(fx) <= half_l and abs(fy) <= half_w and ground_z > top_z
    if on_deck and feet[2] >= top_z:
        c, s = math.cos(plat.yaw_rad), math.sin(plat.yaw_rad)
        rx, ry = c * fx - s * fy, s * fx + c * fy
        r = plat.yaw_rate_rad_s
        pv = plat.v_ned_m_s
        v = state.v_ned_m_s
        v_rel = (v[0] - (pv[0] - r * ry), v[1] - (pv[1] + r * rx), v[2] - pv[2])
        depth = feet[2] - top_z
        landed_here = Landed(Surface.DECK, fx, fy, yaw - plat.yaw_rad)
        if depth > max(v_rel[2], 0.0) * dt_s + _PENETRATION_TOL_M:
            ev = ContactEvent(
                ContactOutcome.CRASH, Surface.DECK, (fx, fy), v_rel, tilt, "hit the side of the platform"
            )
            return pinned_state(world, state, plat, landed_here), ev, landed_here
        why = _judge(world, v_rel, tilt)
        outcome = ContactOutcome.CRASH if why else ContactOutcome.TOUCHDOWN
        ev = ContactEvent(outcome, Surface.DECK, (fx, fy), v_rel, tilt, f"deck contact: {why}" if why else "")
        return pinned_state(world, state, plat, landed_here), ev, landed_here
    cx, cy, _ = to_deck_frame(plat, p)
    if abs(cx) <= half_l and abs(cy) <= half_w and top_z <= p[2] <= ground_z:
        landed_here = Landed(Surface.DECK, cx, cy, yaw - plat.yaw_rad)
        v, pv = state.v_ned_m_s, plat.v_ned_m_s
        v_rel = (v[0] - pv[0], v[1] - pv[1], v[2] - pv[2])
        ev = ContactEvent(
            ContactOutcome.CRASH, Surface.DECK, (cx, cy), v_rel, tilt, "hit the side of the platform"
        )
        return pinned_state(world, state, plat, landed_here), ev, landed_here
    if feet[2] >= ground_z:
        v_rel = state.v_ned_m_s
        landed_here = Landed(Surface.GROUND, p[0], p[1], yaw)
        why = _judge(world, v_rel, tilt)
        outcome = ContactOutcome.CRASH if why else ContactOutcome.TOUCHDOWN
        ev = ContactEvent(
            outcome, Surface.GROUND, (feet[0], feet[1]), v_rel, tilt, f"ground contact: {why}" if why else ""
        )
        return pinned_state(world, state, plat, landed_here), ev, landed_here
    return state, None, None


def lowest_deck_top_z_m(world: World) -> float:
    """The deck top's z for every t (the trajectories keep p_R,z constant: 0 for "paper",
    ``start_ned_m`` z otherwise)."""
    plat = world.cfg.platform
    z0 = 0.0 if plat.trajectory is Trajectory.PAPER else plat.start_ned_m[2]
    return world.cfg.world.ground_z_m - plat.deck_height_m + z0


def _clear_above(p: Vec3, q: tuple[float, float, float, float], feet_m: float, top_z: float) -> bool:
    """True when neither the CoG (at ``p``, NED) nor the feet can touch anything (both above the
    deck top).  Interpreted here, compiled unchanged by sitl/kernel.py."""
    pz = p[2]
    return pz < top_z and pz + feet_m * (1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])) < top_z


def _contact(
    world: World,
    state: VehicleState,
    t1: float,
    landed: Landed | None,
    dt_s: float,
    events: list[tuple[float, ContactEvent]],
) -> tuple[VehicleState, Landed | None]:
    """:func:`resolve_contact` after a step that ends at ``t1``, its event (if any) appended."""
    state, ev, landed = resolve_contact(world, state, platform_state(world.cfg.platform, t1), landed, dt_s)
    if ev is not None:
        events.append((t1, ev))
    return state, landed


def _disturbance_source(world: World) -> Callable[[float], Wrench]:
    """The disturbance as a function of t, evaluated once when it does not depend on t."""
    cfg = world.cfg.disturbances
    if cfg.kind is DisturbanceKind.SINUSOIDAL:
        return lambda t: disturbance_at(cfg, t)
    fixed = disturbance_at(cfg, 0.0)
    return lambda t: fixed


def advance(
    world: World,
    state: VehicleState,
    landed: Landed | None,
    rotor_cmd_n: Rotor4,
    t_s: float,
    n: int = 10,
    dt_s: float = PHYSICS_DT_S,
) -> Advance:
    """``n`` physics steps from sim time ``t_s`` with a held rotor command, contact every step.

    The disturbance is evaluated at each step's midpoint, the platform at each step's end.
    """
    events: list[tuple[float, ContactEvent]] = []
    params = world.params
    wrench_at = _disturbance_source(world)
    feet_m, top_z = world.cfg.vehicle.feet_below_cog_m, lowest_deck_top_z_m(world)
    for k in range(n):
        t0 = t_s + k * dt_s
        t1 = t_s + (k + 1) * dt_s
        state = step(state, rotor_cmd_n, wrench_at(t0 + 0.5 * dt_s), params, dt_s)
        if landed is None and _clear_above(state.p_ned_m, state.q, feet_m, top_z):
            continue
        state, landed = _contact(world, state, t1, landed, dt_s, events)
    return Advance(state=state, landed=landed, t_s=t_s + n * dt_s, events=tuple(events))


@dataclass(frozen=True, slots=True)
class RateLoopResult:
    """Result of :func:`advance_rate_controlled`."""

    state: VehicleState
    landed: Landed | None
    t_s: float
    events: tuple[tuple[float, ContactEvent], ...]
    ctl_state: RateControlState
    mixer: MixerResult  # the last step's allocation (its deficit feeds the next call)


def advance_rate_controlled(
    world: World,
    state: VehicleState,
    landed: Landed | None,
    ctl: RateController,
    ctl_state: RateControlState,
    rate_sp_frd_rad_s: Vec3,
    thrust_n: float,
    t_s: float,
    rng: np.random.Generator,
    n: int = 10,
    dt_s: float = PHYSICS_DT_S,
    deficit_frd_n_m: Vec3 = (0.0, 0.0, 0.0),
) -> RateLoopResult:
    """The autopilot's inner loop for ``n`` physics steps: every step a noisy gyro sample
    (``[sensors] gyro_sigma_rad_s``, drawn from ``rng`` in one batch), the rate controller,
    the mixer (collective ``thrust_n`` held), one RK4 step and the contact check.
    ``deficit_frd_n_m`` is the previous call's ``mixer.torque_deficit_frd_n_m`` (anti-windup)."""
    if ctl.law is RateLaw.PX4:
        thrust_norm = thrust_n / world.params.thrust_max_n
        return advance_px4(
            world, state, landed, ctl, ctl_state, rate_sp_frd_rad_s, thrust_norm, t_s, rng, n, dt_s
        )
    sigma = world.cfg.sensors.gyro_sigma_rad_s
    noise_rows = rng.normal(0.0, sigma, (n, 3)) if sigma > 0.0 else None
    params = world.params
    events: list[tuple[float, ContactEvent]] = []
    deficit = deficit_frd_n_m
    m: MixerResult | None = None
    wrench_at = _disturbance_source(world)
    feet_m, top_z = world.cfg.vehicle.feet_below_cog_m, lowest_deck_top_z_m(world)
    start = 0
    if world.compiled and landed is None and ctl.law is RateLaw.PID:
        from sitl import kernel  # numba is imported only for a compiled world

        start, contact, state, ctl_state, deficit, m = kernel.pid_free_flight(
            world, state, ctl, ctl_state, rate_sp_frd_rad_s, thrust_n, noise_rows, t_s, n, dt_s, deficit
        )
        if contact:
            t1 = t_s + (start - 1) * dt_s + dt_s
            state, landed = _contact(world, state, t1, landed, dt_s, events)
    noise = noise_rows.tolist() if noise_rows is not None else [(0.0, 0.0, 0.0)] * n
    for k in range(start, n):
        t0 = t_s + k * dt_s
        t1 = t0 + dt_s
        w = state.rate_frd_rad_s
        nz = noise[k]
        ctl_state, torque = ctl.update(
            ctl_state, rate_sp_frd_rad_s, (w[0] + nz[0], w[1] + nz[1], w[2] + nz[2]), dt_s, deficit
        )
        m = mix(thrust_n, torque, params)
        deficit = m.torque_deficit_frd_n_m
        state = step(state, m.rotor_thrust_n, wrench_at(t0 + 0.5 * dt_s), params, dt_s)
        if landed is None and _clear_above(state.p_ned_m, state.q, feet_m, top_z):
            continue
        state, landed = _contact(world, state, t1, landed, dt_s, events)
    if m is None:
        m = mix(thrust_n, (0.0, 0.0, 0.0), params)
    return RateLoopResult(state, landed, t_s + n * dt_s, tuple(events), ctl_state, m)


# ------------------------------------------------------------------------- the px4 loop
_PX4_ALLOC = px4_allocation()


def px4_accel_per_unit_torque(params: DynamicsParams, alloc: Px4Allocation = _PX4_ALLOC) -> Vec3:
    """Body angular acceleration (rad/s^2) per unit normalised torque on each axis: the mix
    column times T_max per rotor through the airframe's geometry, over the inertia."""
    out = []
    for ax in range(3):
        u = tuple(row[ax] * params.rotor_max_n for row in alloc.mix)
        _, tq = rotor_wrench((u[0], u[1], u[2], u[3]), params)
        out.append(abs(tq[ax]) / params.inertia_kg_m2[ax])
    return (out[0], out[1], out[2])


def px4_rate_config_for(physics: PhysicsConfig) -> Px4RateConfig:
    """The px4 law's default parameters for an airframe: PX4 1.16's own on ``px4-sih``; on
    any other airframe PX4's gains scaled to the same loop gain (``px4_rate_config_scaled``)."""
    if physics.vehicle.airframe is Airframe.PX4_SIH:
        return Px4RateConfig()
    return px4_rate_config_scaled(px4_accel_per_unit_torque(dynamics_params(physics.vehicle, physics.world)))


_INSTANT_MOTOR_S = 1e-4


@functools.lru_cache(maxsize=16)
def _instant_motors(params: DynamicsParams) -> DynamicsParams:
    """``params`` whose rotors follow their command at once: the px4 loop lags the outputs itself,
    discretely at its rate, as SIH does."""
    return dataclasses.replace(params, motor_time_constant_s=_INSTANT_MOTOR_S)


def advance_px4(
    world: World,
    state: VehicleState,
    landed: Landed | None,
    ctl: RateController,
    ctl_state: RateControlState,
    rate_sp_frd_rad_s: Vec3,
    thrust_norm: float,
    t_s: float,
    rng: np.random.Generator,
    n: int = 10,
    dt_s: float = PHYSICS_DT_S,
) -> RateLoopResult:
    """PX4's inner loop for ``n`` physics steps (docs/PX4-INNER-LOOP.md).

    Every ``round(1 / (loop_rate dt_s))`` physics steps (4 at 1 kHz: SIH's 250 Hz gyro) a noisy
    gyro sample (``[sensors] gyro_sigma_rad_s``) goes through :func:`sitl.ratecontrol.px4_rate_step`
    and :func:`sitl.mixer.allocate_px4`; the outputs u_i are held (zero-order) until the next
    sample; the motors follow them as SIH's do, discretely at each new output,
    m_i += dt_s / T_TAU (u_i - m_i) (``motor_time_constant_s`` = SIH_T_TAU), and the rotor thrusts
    m_i T_max,i act on the RK4 steps until the next sample.  Contact is checked every step, as in ``advance``.
    ``thrust_norm`` is the collective thrust setpoint in [0, 1] (SET_ATTITUDE_TARGET.thrust).
    """
    cfg = ctl.px4
    k = px4_coeffs(cfg)
    every = max(1, round(k.dt_s / dt_s))
    pst = ctl_state.px4 if ctl_state.px4 is not None else Px4LoopState()
    params = world.params
    hi = params.rotor_max_n
    sigma = world.cfg.sensors.gyro_sigma_rad_s
    countdown = pst.steps_to_sample
    n_samples = 0 if countdown >= n else 1 + (n - 1 - countdown) // every
    noise_rows = rng.normal(0.0, sigma, (n_samples, 3)) if sigma > 0.0 and n_samples else None
    events: list[tuple[float, ContactEvent]] = []
    wrench_at = _disturbance_source(world)
    feet_m, top_z = world.cfg.vehicle.feet_below_cog_m, lowest_deck_top_z_m(world)
    is_landed = landed is not None
    motor_params = _instant_motors(params)
    alpha_m = min(1.0, k.dt_s / params.motor_time_constant_s)  # SIH: u += dt_s / T_TAU (out - u)
    mo = pst.motor if pst.started else tuple(x / hi for x in state.rotor_thrust_n)
    cmd = (mo[0] * hi, mo[1] * hi, mo[2] * hi, mo[3] * hi)
    j = 0
    start = 0
    if world.compiled and landed is None:
        from sitl import kernel  # numba is imported only for a compiled world

        table = kernel.wrench_table(world, t_s, n, dt_s)
        start, contact, state, pst, countdown, j, mo, cmd = kernel.px4_free_flight(
            world, motor_params, k, _PX4_ALLOC, pst, state, rate_sp_frd_rad_s, thrust_norm, noise_rows, table,
            countdown, every, mo, cmd, is_landed, dt_s,
        )  # fmt: skip
        if contact:
            t1 = t_s + (start - 1) * dt_s + dt_s
            state, landed = _contact(world, state, t1, landed, dt_s, events)
    noise = noise_rows.tolist() if noise_rows is not None else None
    for step_i in range(start, n):
        t0 = t_s + step_i * dt_s
        if countdown == 0:
            w = state.rate_frd_rad_s
            if noise is not None:
                nz = noise[j]
                w = (w[0] + nz[0], w[1] + nz[1], w[2] + nz[2])
            j += 1
            pst, torque = px4_rate_step(k, pst, rate_sp_frd_rad_s, w, is_landed)
            u, unalloc = allocate_px4(_PX4_ALLOC, thrust_norm, torque)
            sat_pos = (unalloc[0] > 1e-6, unalloc[1] > 1e-6, unalloc[2] > 1e-6)
            sat_neg = (unalloc[0] < -1e-6, unalloc[1] < -1e-6, unalloc[2] < -1e-6)
            m0, m1, m2, m3 = mo
            mo = (m0 + alpha_m * (u[0] - m0), m1 + alpha_m * (u[1] - m1),
                  m2 + alpha_m * (u[2] - m2), m3 + alpha_m * (u[3] - m3))  # fmt: skip
            pst = Px4LoopState(
                pst.lpf_delay, pst.rate_filt_rad_s, pst.accel_filt_rad_s2, pst.integral, pst.yaw_torque,
                sat_pos, sat_neg, u, 0, True, mo,
            )  # fmt: skip
            cmd = (mo[0] * hi, mo[1] * hi, mo[2] * hi, mo[3] * hi)
            countdown = every
        countdown -= 1
        state = step(state, cmd, wrench_at(t0 + 0.5 * dt_s), motor_params, dt_s)
        if landed is None and _clear_above(state.p_ned_m, state.q, feet_m, top_z):
            continue
        state, landed = _contact(world, state, t0 + dt_s, landed, dt_s, events)
    pst = Px4LoopState(
        pst.lpf_delay, pst.rate_filt_rad_s, pst.accel_filt_rad_s2, pst.integral, pst.yaw_torque,
        pst.sat_positive, pst.sat_negative, pst.actuator, countdown, pst.started, pst.motor,
    )  # fmt: skip
    new_ctl = RateControlState(px4=pst)
    thrust, torque = rotor_wrench(cmd, params)
    m = _new_result(cmd, thrust, torque, (0.0, 0.0, 0.0), any(pst.sat_positive) or any(pst.sat_negative))
    return RateLoopResult(state, landed, t_s + n * dt_s, tuple(events), new_ctl, m)
