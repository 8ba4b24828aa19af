"""Replaying the PX4 SIH recordings' command traces through the SITL's inner loop.

The vehicle hovers level at 10 m; at every 100 Hz control tick the setpoint is the recorded
command at that time (zero-order hold: a command sent between ticks acts from the next one, as
in the SITL's real-time mode; the first edge of each experiment is put on a tick, as a lockstep
client's setpoint, which acts from the tick it answers) and :func:`sitl.world.advance_rate_controlled` integrates the tick
(gyro -> px4 rate loop at 250 Hz -> allocation -> motors -> RK4), exactly as
``sitl.flightcontrol.FlightControl`` does.  The reported rate is what the SITL puts into ATTITUDE: the px4
loop's filtered gyro (PX4's vehicle_angular_velocity).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sitl.config import DisturbanceConfig, DisturbanceKind, PhysicsConfig, vehicle_for_airframe
from sitl.dynamics import VehicleState, acceleration_ned, rotation_ned_from_frd
from sitl.ratecontrol import make_rate_controller
from sitl.world import Wrench, advance_rate_controlled, make_world, px4_rate_config_for

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "px4-sih"
TICK_S = 0.01
SUB_S = 0.002  # report every 2 ms (5 x per tick): finer than the recording's 4 ms ATTITUDE


def physics_for(airframe: str) -> PhysicsConfig:
    """The airframe in still air (the recordings have no disturbance), default sensors."""
    return PhysicsConfig(
        vehicle=vehicle_for_airframe(airframe), disturbances=DisturbanceConfig(kind=DisturbanceKind.OFF)
    )


@dataclass(frozen=True)
class Doublet:
    axis: str
    amp: float
    t_edge_s: float
    t_reverse_s: float
    t_zero_s: float
    y0: float
    delay_ms: float
    tau_ms: float
    thrust: float

    @property
    def index(self) -> int:
        return ("roll", "pitch", "yaw").index(self.axis)

    @property
    def edges(self) -> list[tuple[float, float]]:
        return [(self.t_edge_s, self.amp), (self.t_reverse_s, -2.0 * self.amp), (self.t_zero_s, self.amp)]

    def command(self, t: float) -> float:
        if t < self.t_edge_s or t >= self.t_zero_s:
            return 0.0
        return self.amp if t < self.t_reverse_s else -self.amp


def recorded_doublets() -> list[Doublet]:
    metrics = json.loads((FIXTURES / "rate-steps-metrics.json").read_text())["results"]
    rows = np.genfromtxt(FIXTURES / "rate-steps-doublets.csv", delimiter=",", names=True)
    out = []
    for m in metrics:
        at = np.searchsorted(rows["t_s"], m["t_edge_s"])
        out.append(
            Doublet(
                m["axis"], float(m["amp"]), m["t_edge_s"], m["t_reverse_s"], m["t_zero_s"], m["y0"],
                m["fopdt_delay_ms"], m["fopdt_tau_ms"], float(rows["thrust_cmd"][at]),
            )
        )  # fmt: skip
    return out


def _hover_state(physics: PhysicsConfig) -> VehicleState:
    w = make_world(physics)
    return VehicleState((0.0, 0.0, -10.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                        (w.params.weight_n / 4.0,) * 4)  # fmt: skip


def replay(
    physics: PhysicsConfig,
    t0_s: float,
    t1_s: float,
    t_align_s: float,
    setpoint,
    seed: int = 0,
    px4_overrides=None,
):
    """Fly ``setpoint(t_rec) -> (rates, thrust)`` from recorded time t0 to t1 after 1 s of hover.

    Returns arrays (t_rec, reported rate (n, 3), specific force up, vz NED)."""
    world = make_world(physics)
    px4 = px4_rate_config_for(physics)
    if px4_overrides:
        px4 = replace(px4, **px4_overrides)
    ctl = make_rate_controller("px4", physics.vehicle.inertia_kg_m2, px4=px4)
    cs = ctl.initial_state()
    rng = np.random.default_rng(seed)
    state = _hover_state(physics)
    shift = t_align_s - 1.0  # sim time = recorded time - shift: t_align falls on a tick
    t_sim = 0.0
    sub = round(SUB_S / 0.001)
    per_tick = round(TICK_S / SUB_S)
    ts, rates, a_up, vz = [], [], [], []
    g = physics.world.gravity_m_s2
    while t_sim + shift < t1_s:
        t_rec = t_sim + shift
        rate_sp, thrust = setpoint(t_rec) if t_rec >= t0_s else setpoint(t0_s)
        thrust_n = thrust * world.params.thrust_max_n
        for _ in range(per_tick):
            r = advance_rate_controlled(world, state, None, ctl, cs, rate_sp, thrust_n, t_sim, rng, sub)
            state, cs, t_sim = r.state, r.ctl_state, r.t_s
            ts.append(t_sim + shift)
            rates.append(cs.px4.rate_filt_rad_s)
            a = acceleration_ned(state, Wrench(), world.params)
            f_ned = (a[0], a[1], a[2] - g)  # specific force
            rz = rotation_ned_from_frd(state.q)
            a_up.append(-(rz[0][2] * f_ned[0] + rz[1][2] * f_ned[1] + rz[2][2] * f_ned[2]))
            vz.append(state.v_ned_m_s[2])
    return np.array(ts), np.array(rates), np.array(a_up), np.array(vz)


def replay_doublet(physics: PhysicsConfig, d: Doublet, seed: int = 0, px4_overrides=None):
    def sp(t):
        r = [0.0, 0.0, 0.0]
        r[d.index] = d.command(t)
        return (r[0], r[1], r[2]), d.thrust

    t, w, _, _ = replay(physics, d.t_edge_s - 0.5, d.t_zero_s + 0.6, d.t_edge_s, sp, seed, px4_overrides)
    return t, w[:, d.index]


THRUST_HOVER = 0.4868
THRUST_STEPS = (30.517, 31.512, 33.498, 34.194)  # recorded boot s (README table; metrics give more digits)


def recorded_thrust_steps() -> tuple[list[tuple[float, float]], dict]:
    m = json.loads((FIXTURES / "thrust-steps-metrics.json").read_text())
    edges = [(m["t_up"], 0.1), (m["t_back1"], -0.1), (m["t_dn"], -0.1), (m["t_back2"], 0.1)]
    return edges, m


def replay_thrust(physics: PhysicsConfig, seed: int = 0):
    edges, _ = recorded_thrust_steps()

    def sp(t):
        u = THRUST_HOVER + sum(du for t_j, du in edges if t >= t_j)
        return (0.0, 0.0, 0.0), u

    return replay(physics, 29.5, 36.0, edges[0][0], sp, seed)
