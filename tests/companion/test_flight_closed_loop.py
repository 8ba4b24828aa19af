"""The flight core in closed loop with the SITL's own physics (in-process, no sockets).

The companion's ``flight_step`` runs at 100 Hz with a zero-order hold on its thrust + body-rate
setpoint; the SITL's rigid body (RK4, motor lag, X mixer, contact with deck and ground) runs at
1 kHz under a PX4-like PI rate loop; the platform follows the paper's trajectory, the paper's
constant disturbance acts, there is no sensor noise. The vision fix is the true relative position
at the exposure time, delivered at 30 Hz, 40 ms late, only while the pad centre is inside the
camera's field of view. These are the paper's Theorem 3.1 / Figs. 4-8 claims, as tests.

The rate loop is the SITL's own (sitl/ratecontrol.py: the PX4-like PID by default, the paper's
(46) as an option), fed the mixer's torque deficit for its anti-windup, as the SITL does.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field, replace
from pathlib import Path

import pytest

from companion.disturbance import DisturbanceConfig
from companion.entry import EntryConfig
from companion.flight import (
    ControllerKind,
    FlightConfig,
    FlightInputError,
    FlightInputs,
    FlightState,
    flight_step,
    initial_flight_state,
    load_flight_config,
    paper_literal_config,
)
from companion.guards import GuardConfig
from companion.measurements import VisionFix
from companion.supervisor import Phase
from missionfile import MissionFileError, load, loads
from sitl.config import PhysicsConfig, load_physics
from sitl.dynamics import VehicleState, euler_from_quat, quat_from_euler, tilt_rad
from sitl.mixer import mix
from sitl.platform import platform_state
from sitl.ratecontrol import RateLaw, make_rate_controller
from sitl.world import ContactOutcome, Surface, advance, make_world

pytestmark = pytest.mark.timeout(120)

#: the phases of a landing that goes to plan, in order (Fig. 2)
WHOLE_LANDING = [Phase.SEARCH, Phase.HOMING, Phase.ORBIT, Phase.DESCENT, Phase.TOUCHDOWN, Phase.LANDED]

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
PHYSICS = PhysicsConfig()  # = missions/paper.toml's physical tables
CAMERA_RATE_HZ = 30.0
CAMERA_LATENCY_S = 0.04
HALF_FOV_TAN = (1.0, 0.75)  # 90 deg x 74 deg (640 x 480 at 90 deg horizontal), camera = body axes


@dataclass
class Flight:
    """What a closed-loop run produced (100 Hz samples)."""

    t: list[float] = field(default_factory=list)
    phase: list[Phase] = field(default_factory=list)
    p_e_norm: list[float] = field(default_factory=list)
    p_vehicle_from_deck_ned_m: list[tuple[float, float, float]] = field(default_factory=list)  # p_Q - p_R
    tilt_deg: list[float] = field(default_factory=list)
    ell: list[float] = field(default_factory=list)
    transitions: list = field(default_factory=list)
    contacts: list = field(default_factory=list)
    state: FlightState | None = None

    def phases_in_order(self) -> list[Phase]:
        seq = [Phase.SEARCH]
        for tr in self.transitions:
            seq.append(tr.to_phase)
        return seq

    def first(self, phase: Phase) -> float:
        return next(tr.t_s for tr in self.transitions if tr.to_phase is phase)

    def deck_touchdowns(self):
        return [
            ev
            for _, ev in self.contacts
            if ev.outcome is ContactOutcome.TOUCHDOWN and ev.surface is Surface.DECK
        ]

    def error_jumps_into(self, phase: Phase) -> list[float]:
        """|p_e| just after each entry into ``phase`` minus just before it (m)."""
        out = []
        for k in range(1, len(self.phase)):
            if self.phase[k] is phase and self.phase[k - 1] is not phase:
                out.append(self.p_e_norm[k] - self.p_e_norm[k - 1])
        return out

    def crashes(self):
        return [ev for _, ev in self.contacts if ev.outcome is ContactOutcome.CRASH]


def fly(
    cfg: FlightConfig,
    *,
    t0_s: float = 0.0,
    p0_ned_m: tuple[float, float, float] = (-1.0, 1.0, -2.5),
    duration_s: float = 30.0,
    chi_from_s: float | None = 15.0,
    chi_until_s: float = math.inf,
    vision_blackout_s: tuple[float, float] | None = None,
    stop_on_landed: bool = True,
    abort_tilt_deg: float = 150.0,
    noise_seed: int | None = None,
    rate_law: RateLaw = RateLaw.PID,
    phys: PhysicsConfig = PHYSICS,
) -> Flight:
    """Fly ``cfg`` from hover at p0 (level, at rest). With ``noise_seed`` the paper's sensor noise
    (docs/PAPER-MAP.md, section 2) is added: GPS 0.02 m / 0.02 m/s, attitude 5.2e-4 / 1.75e-3 rad, gyro
    0.003 rad/s, and a vision fix whose height comes from a rangefinder with sigma 0.09 m (the
    whole of (6) scales with h) plus sigma_uv = 0.002 on the image coordinates."""
    rng = random.Random(noise_seed)
    noisy = noise_seed is not None

    def n(sigma: float) -> float:
        return rng.gauss(0.0, sigma) if noisy else 0.0

    world = make_world(phys)
    params = world.params
    hover = params.weight_n / 4.0
    state = VehicleState(
        p0_ned_m, (0.0, 0.0, 0.0), quat_from_euler(0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (hover,) * 4
    )
    landed = None
    rate_ctl = make_rate_controller(rate_law, phys.vehicle.inertia_kg_m2)
    rate_st = rate_ctl.initial_state()
    deficit = (0.0, 0.0, 0.0)
    out = Flight()
    fst = None
    pending: list[tuple[float, VisionFix]] = []
    frame_period = 1.0 / CAMERA_RATE_HZ
    next_frame = t0_s
    t = t0_s
    n_ticks = round(duration_s * 100)
    for _ in range(n_ticks):
        plat = platform_state(phys.platform, t)
        euler = euler_from_quat(state.q)
        p = state.p_ned_m
        rel = (plat.p_ned_m[0] - p[0], plat.p_ned_m[1] - p[1], plat.p_ned_m[2] - p[2])
        if t >= next_frame - 1e-9:
            next_frame += frame_period
            blackout = vision_blackout_s is not None and vision_blackout_s[0] <= t < vision_blackout_s[1]
            r = _rows(state.q)
            xc = r[0][0] * rel[0] + r[1][0] * rel[1] + r[2][0] * rel[2]
            yc = r[0][1] * rel[0] + r[1][1] * rel[1] + r[2][1] * rel[2]
            zc = r[0][2] * rel[0] + r[1][2] * rel[1] + r[2][2] * rel[2]
            in_view = zc > 0.05 and abs(yc / zc) < HALF_FOV_TAN[0] and abs(xc / zc) < HALF_FOV_TAN[1]
            if in_view and not blackout:
                if noisy:
                    k_h = 1.0 + n(0.09) / rel[2]
                    meas = (rel[0] * k_h + rel[2] * n(0.002), rel[1] * k_h + rel[2] * n(0.002), rel[2] * k_h)
                else:
                    meas = rel
                pending.append((t + CAMERA_LATENCY_S, VisionFix(t, meas)))
        fix = None
        while pending and pending[0][0] <= t + 1e-9:
            fix = pending.pop(0)[1]
        chi = chi_from_s is not None and chi_from_s <= t < chi_until_s
        if noisy:
            gps_err = (n(0.02), n(0.02), n(0.02))
            p_meas = (p[0] + gps_err[0], p[1] + gps_err[1], p[2] + gps_err[2])
            v = state.v_ned_m_s
            v_meas = (v[0] + n(0.02), v[1] + n(0.02), v[2] + n(0.02))
            e_meas = (euler[0] + n(5.2e-4), euler[1] + n(5.2e-4), euler[2] + n(1.75e-3))
            w = state.rate_frd_rad_s
            w_meas = (w[0] + n(0.003), w[1] + n(0.003), w[2] + n(0.003))
            rel_gps = (
                rel[0] - gps_err[0] + n(0.02),
                rel[1] - gps_err[1] + n(0.02),
                rel[2] - gps_err[2] + n(0.02),
            )
            vp = plat.v_ned_m_s
            vp_meas = (vp[0] + n(0.02), vp[1] + n(0.02), vp[2] + n(0.02))
        else:
            p_meas, v_meas, e_meas, w_meas = p, state.v_ned_m_s, euler, state.rate_frd_rad_s
            rel_gps, vp_meas = rel, plat.v_ned_m_s
        inputs = FlightInputs(
            t_s=t,
            p_ned_m=p_meas,
            v_ned_m_s=v_meas,
            euler_rad=e_meas,
            rate_frd_rad_s=w_meas,
            p_rel_gps_ned_m=rel_gps,
            v_platform_ned_m_s=vp_meas,
            vision=fix,
            chi=chi,
            landed=landed is not None and landed.surface is Surface.DECK,
        )
        if fst is None:
            fst = initial_flight_state(cfg, inputs)
        fst, o = flight_step(cfg, fst, inputs)
        out.t.append(t)
        out.phase.append(o.phase)
        out.p_e_norm.append(math.sqrt(sum(x * x for x in o.diag.p_e_ned_m)))
        out.p_vehicle_from_deck_ned_m.append((-rel[0], -rel[1], -rel[2]))
        out.tilt_deg.append(math.degrees(tilt_rad(state.q)))
        out.ell.append(o.diag.ell_m)
        out.transitions.extend(o.transitions)
        if out.tilt_deg[-1] > abort_tilt_deg or (stop_on_landed and o.phase is Phase.LANDED):
            break
        for _k in range(10):
            rate_st, tau = rate_ctl.update(rate_st, o.rate_frd_rad_s, state.rate_frd_rad_s, 0.001, deficit)
            mixed = mix(o.thrust_n, tau, params)
            deficit = mixed.torque_deficit_frd_n_m
            adv = advance(world, state, landed, mixed.rotor_thrust_n, t, n=1)
            state, landed, t = adv.state, adv.landed, adv.t_s
            out.contacts.extend(adv.events)
        t = round(t, 9)
    out.state = fst
    return out


def _rows(q):
    w, x, y, z = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


@pytest.fixture(scope="module")
def paper_flight() -> Flight:
    return fly(FlightConfig(), duration_s=25.0)


def test_paper_mission_walks_every_phase_and_touches_down_on_the_deck(paper_flight):
    f = paper_flight
    assert f.phases_in_order() == WHOLE_LANDING, [
        f"{tr.t_s:.2f} {tr.to_phase.name}: {tr.reason}" for tr in f.transitions
    ]
    assert f.first(Phase.DESCENT) >= 15.0  # chi = 1 from t = 15 s
    assert not f.crashes()
    (td,) = f.deck_touchdowns()
    assert math.hypot(*td.p_surface_m) < 0.1  # on the pad centre
    assert 0.05 < td.v_rel_ned_m_s[2] < 0.5  # it sinks onto the deck: contact is reached
    assert math.hypot(td.v_rel_ned_m_s[0], td.v_rel_ned_m_s[1]) < 0.1
    assert f.first(Phase.TOUCHDOWN) - 15.0 < 8.0


def test_orbit_tracking_error_stays_below_10_cm_after_convergence(paper_flight):
    """Theorem 3.1: |p_Q - p_t| ultimately bounded (here < 0.1 m, without noise)."""
    f = paper_flight
    t_orbit = f.first(Phase.ORBIT)
    errs = [e for t, e in zip(f.t, f.p_e_norm) if t_orbit + 2.0 <= t < f.first(Phase.TOUCHDOWN)]
    assert len(errs) > 500
    assert max(errs) < 0.1
    assert max(f.tilt_deg[f.t.index(next(t for t in f.t if t >= t_orbit)) :]) < 35.0


def test_orbit_holds_its_inclination_above_the_deck(paper_flight):
    """Before chi = 1 the vehicle stays at the orbit inclination on the 1 m sphere (Fig. 4)."""
    f = paper_flight
    t_orbit = f.first(Phase.ORBIT)
    heights = [-r[2] for t, r in zip(f.t, f.p_vehicle_from_deck_ned_m) if t_orbit + 4.0 <= t < 15.0]
    expected = math.cos(math.radians(FlightConfig().guidance.orbit_inclination_deg))
    assert min(heights) > expected - 0.1
    assert max(heights) < expected + 0.1


def test_without_authorisation_it_never_descends():
    f = fly(FlightConfig(), duration_s=25.0, chi_from_s=None)
    assert Phase.DESCENT not in f.phase
    assert not f.contacts
    t_orbit = f.first(Phase.ORBIT)
    assert f.phase[-1] is Phase.ORBIT
    assert max(e for t, e in zip(f.t, f.p_e_norm) if t > t_orbit + 2.0) < 0.1
    assert min(-r[2] for t, r in zip(f.t, f.p_vehicle_from_deck_ned_m) if t > t_orbit + 4.0) > 0.75


def test_authorisation_withdrawn_during_descent_climbs_back_to_the_orbit():
    f = fly(FlightConfig(), duration_s=22.0, chi_from_s=12.0, chi_until_s=14.0)
    seq = f.phases_in_order()
    assert seq[:5] == [Phase.SEARCH, Phase.HOMING, Phase.ORBIT, Phase.DESCENT, Phase.ORBIT], seq
    back = next(tr for tr in f.transitions if tr.from_phase is Phase.DESCENT)
    assert "withdrawn" in back.reason
    assert not f.contacts
    ell_late = [e for t, e in zip(f.t, f.ell) if t > 20.0]
    assert min(ell_late) > 0.95  # back on the sphere


def test_target_lost_during_descent_climbs_back_and_lands_after_reacquiring():
    f = fly(FlightConfig(), duration_s=30.0, chi_from_s=12.0, vision_blackout_s=(14.0, 15.5))
    seq = f.phases_in_order()
    i = seq.index(Phase.DESCENT)
    assert seq[i : i + 3] == [Phase.DESCENT, Phase.REACQUIRE, Phase.HOMING], seq
    assert seq[-2:] == [Phase.TOUCHDOWN, Phase.LANDED], seq
    assert len(f.deck_touchdowns()) == 1 and not f.crashes()


def test_full_mission_start_after_takeoff_lands():
    """As in missions/paper.toml: OFFBOARD at t = 7 s, hovering 2.5 m above deck height at [-4, -2]."""
    f = fly(FlightConfig(), t0_s=7.0, p0_ned_m=(-4.0, -2.0, -2.5), duration_s=25.0)
    assert f.phases_in_order()[-2:] == [Phase.TOUCHDOWN, Phase.LANDED]
    assert not f.crashes()
    (td,) = f.deck_touchdowns()
    assert math.hypot(*td.p_surface_m) < 0.15


def test_it_lands_with_the_papers_torque_law_46_as_the_rate_loop():
    f = fly(FlightConfig(), duration_s=25.0, rate_law=RateLaw.PAPER46)
    assert f.phases_in_order()[-2:] == [Phase.TOUCHDOWN, Phase.LANDED]
    assert not f.crashes()
    (td,) = f.deck_touchdowns()
    assert math.hypot(*td.p_surface_m) < 0.15


def test_baseline_cascade_lands_too():
    f = fly(replace(FlightConfig(), controller=ControllerKind.BASELINE), duration_s=25.0)
    assert f.phases_in_order()[-2:] == [Phase.TOUCHDOWN, Phase.LANDED]
    assert not f.crashes()
    (td,) = f.deck_touchdowns()
    assert math.hypot(*td.p_surface_m) < 0.15


def test_paper_literal_gains_flip_the_vehicle_within_half_a_second():
    """Documents the printed gains (k = 2, 2, 10, 10; kappa = 5 s; K_mu = 10; Gamma = 100): from the
    1.9 m start they tilt the vehicle past 90 degrees within 0.5 s (docs/PAPER-MAP.md, section 4),
    where the working set, from the same start, never tilts past its 35 degree limit."""
    f = fly(paper_literal_config(), duration_s=8.0, abort_tilt_deg=90.0)
    t_flip = next((t for t, a in zip(f.t, f.tilt_deg, strict=True) if a >= 90.0), math.inf)
    assert t_flip < 0.5
    assert Phase.HOMING not in f.phase
    ws = fly(FlightConfig(), duration_s=8.0, abort_tilt_deg=90.0)
    assert max(ws.tilt_deg) < 35.0 and min(ws.p_e_norm[-100:]) < 0.1


# ---------------------------------------------------------------- the interface itself
def _hover_inputs(t: float, **kw) -> FlightInputs:
    base = dict(
        t_s=t,
        p_ned_m=(0.0, 0.0, -1.0),
        v_ned_m_s=(0.0, 0.0, 0.0),
        euler_rad=(0.0, 0.0, 0.0),
        rate_frd_rad_s=(0.0, 0.0, 0.0),
        p_rel_gps_ned_m=(0.0, 0.0, 1.0),
        v_platform_ned_m_s=(0.0, 0.0, 0.0),
    )
    base.update(kw)
    return FlightInputs(**base)


def test_repeated_timestamp_advances_nothing():
    cfg = FlightConfig()
    st = initial_flight_state(cfg, _hover_inputs(1.0))
    st, _ = flight_step(cfg, st, _hover_inputs(1.0))
    st1, o1 = flight_step(cfg, st, _hover_inputs(1.01))
    st2, o2 = flight_step(cfg, st1, _hover_inputs(1.01))
    assert o2.thrust_n == pytest.approx(o1.thrust_n, abs=1e-9)
    assert st2.ctrl == replace(st1.ctrl)  # filters and adaptation did not move
    assert st2.obs.p_hat_ned_m == st1.obs.p_hat_ned_m


def test_non_finite_vehicle_state_is_refused_with_the_field_named():
    cfg = FlightConfig()
    st = initial_flight_state(cfg, _hover_inputs(0.0))
    with pytest.raises(FlightInputError, match="euler_rad"):
        flight_step(cfg, st, _hover_inputs(0.01, euler_rad=(0.0, math.nan, 0.0)))


def test_non_finite_measurements_are_dropped_and_counted():
    cfg = FlightConfig()
    st = initial_flight_state(cfg, _hover_inputs(0.0))
    st, o = flight_step(
        cfg,
        st,
        _hover_inputs(
            0.01,
            p_rel_gps_ned_m=(math.inf, 0.0, 1.0),
            vision=VisionFix(0.0, (math.nan, 0.0, 1.0)),
            v_platform_ned_m_s=(0.0, math.nan, 0.0),
        ),
    )
    assert o.diag.rejected_inputs == 3.0
    assert all(math.isfinite(x) for x in o.diag.p_hat_ned_m + o.diag.p_e_ned_m)
    assert math.isfinite(o.thrust_n) and all(math.isfinite(r) for r in o.rate_frd_rad_s)


def test_hover_above_the_platform_needs_weight_and_no_rates():
    cfg = FlightConfig()
    st = initial_flight_state(cfg, _hover_inputs(0.0, p_rel_gps_ned_m=(0.0, 0.0, 1.0)))
    _, o = flight_step(cfg, st, _hover_inputs(0.01))
    assert o.thrust_n == pytest.approx(cfg.airframe.mass_kg * cfg.airframe.gravity_m_s2, rel=1e-6)
    assert o.rate_frd_rad_s == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert o.phase is Phase.SEARCH and not o.request_disarm


def test_diag_row_matches_its_field_names():
    cfg = FlightConfig()
    st = initial_flight_state(cfg, _hover_inputs(0.0))
    _, o = flight_step(cfg, st, _hover_inputs(0.01))
    assert len(o.diag.fields()) == len(o.diag.as_row())
    assert len(set(o.diag.fields())) == len(o.diag.fields())
    assert "theta_hat_m_s_8" in o.diag.fields()


def test_mission_file_overrides_and_presets():
    m = loads(
        '[companion]\ncontroller = "paper-literal"\nmass_kg = 1.3\nsearch_altitude_m = 2.5\n'
        "[companion.homing]\nk3_1_s = 7.0\n[companion.guidance]\norbit_inclination_deg = 20\n",
        "m.toml",
    )
    cfg = load_flight_config(m)
    assert cfg.controller is ControllerKind.PAPER_LITERAL
    assert cfg.homing.kappa1_s == 5.0 and cfg.homing.k3_1_s == 7.0  # preset, then the override
    assert cfg.guidance.orbit_inclination_deg == 20.0
    assert cfg.airframe.mass_kg == 1.3
    assert load_flight_config(None) == FlightConfig()


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ('[companion]\ncontroller = "pid"', "[companion] controller"),
        ("[companion.homing]\nk1 = 2", "[companion.homing] k1"),
        ("[companion.homing]\ntilt_max_deg = 95", "[companion.homing]"),
        ("[companion.observer]\nk_p_1_s = -1", "[companion.observer]"),
        (
            "[companion.supervisor]\nmax_reacquire_retries = 1.5",
            "[companion.supervisor] max_reacquire_retries",
        ),
        ('[companion.guidance]\nyaw_mode = "spin"', "[companion.guidance] yaw_mode"),
    ],
)
def test_bad_mission_values_name_the_key(text, key):
    with pytest.raises(MissionFileError) as exc:
        load_flight_config(loads(text, "bad.toml"))
    assert exc.value.source == "bad.toml"
    assert key in str(exc.value)


@pytest.mark.parametrize("seed", [1, 2])
def test_with_the_papers_sensor_noise_it_still_lands(seed):
    """Section IV noise (GPS, attitude, gyro, and a vision height from a 0.09 m rangefinder)."""
    f = fly(FlightConfig(), duration_s=25.0, noise_seed=seed)
    assert f.phases_in_order() == WHOLE_LANDING, [
        f"{tr.t_s:.2f} {tr.to_phase.name}: {tr.reason}" for tr in f.transitions
    ]
    assert not f.crashes()
    td = f.deck_touchdowns()[0]
    assert math.hypot(*td.p_surface_m) < 0.1
    t_orbit = f.first(Phase.ORBIT)
    errs = [e for t, e in zip(f.t, f.p_e_norm) if t_orbit + 2.0 <= t < 15.0]
    assert math.sqrt(sum(e * e for e in errs) / len(errs)) < 0.1


@pytest.mark.parametrize(
    ("mission", "chi_s", "pad_m"),
    [("paper-tv", 15.0, 0.1), ("line-5ms", 25.0, 0.1), ("turn-5ms", 25.0, 0.15), ("stop-and-go", 20.0, 0.15)],
)
def test_it_lands_on_the_other_missions_platforms(mission, chi_s, pad_m):
    """Fig. 9's time-varying disturbances, a 5 m/s straight line, a 0.3 rad/s turn at 5 m/s, and a
    stop-and-go platform (physics from missions/<name>.toml), from the full mission's start."""
    phys = load_physics(load(MISSIONS / f"{mission}.toml"))
    f = fly(
        FlightConfig(),
        t0_s=7.0,
        p0_ned_m=(-4.0, -2.0, -2.5),
        duration_s=chi_s
        + 15.0
        - 7.0,  # the OFFBOARD entry envelope (docs/GAINS.md) opens over 7 s: a slower chase
        chi_from_s=chi_s,
        phys=phys,
    )
    assert f.phases_in_order()[-2:] == [Phase.TOUCHDOWN, Phase.LANDED], [
        f"{tr.t_s:.2f} {tr.to_phase.name}: {tr.reason}" for tr in f.transitions
    ]
    assert not f.crashes()
    td = f.deck_touchdowns()[0]
    assert math.hypot(*td.p_surface_m) < pad_m
    assert math.hypot(td.v_rel_ned_m_s[0], td.v_rel_ned_m_s[1]) < 0.3
    # the orbit's sphere starts where HOMING aimed: the target does not jump at the hand-over
    assert max(f.error_jumps_into(Phase.ORBIT)) < 0.05, f.error_jumps_into(Phase.ORBIT)


def test_the_paper_mission_file_states_the_working_set():
    assert load_flight_config(load(MISSIONS / "paper.toml")) == FlightConfig()


def test_malformed_inputs_are_refused_cleanly():
    cfg = FlightConfig()
    st = initial_flight_state(cfg, _hover_inputs(0.0))
    for bad in (
        {"p_ned_m": (0.0, 0.0)},
        {"v_ned_m_s": None},
        {"rate_frd_rad_s": ("a", 0.0, 0.0)},
        {"t_s": math.inf},
    ):
        with pytest.raises(FlightInputError):
            flight_step(cfg, st, _hover_inputs(0.01, **bad))
    st2, o = flight_step(cfg, st, _hover_inputs(0.01, vision=VisionFix(None, (0.0, 0.0, 1.0))))  # type: ignore[arg-type]
    assert o.diag.rejected_inputs == 1.0
    # one wild fix does not move the estimate; the gate refuses it
    st3, _ = flight_step(cfg, st2, _hover_inputs(0.02, vision=VisionFix(0.0, (500.0, 0.0, 1.0))))
    assert st3.obs.p_hat_ned_m == pytest.approx(st2.obs.p_hat_ned_m, abs=1e-3)


def test_the_printed_cross_term_of_37_destabilises_behind_a_real_rate_loop():
    """Documents cross_term_gain = 0: the (T/m) mu_e term of (37) at its printed gain flips the
    vehicle when the autopilot's rate loop (not a perfect one) tracks the rates."""
    # without the OFFBOARD-entry envelope, the divergence guards and the rate disturbance observer
    # (companion/entry.py, guards.py, disturbance.py), which would otherwise hide the law's own
    # behaviour for the first seconds (with the observer it peaks at 53 deg)
    printed = replace(
        FlightConfig(),
        homing=replace(FlightConfig().homing, cross_term_gain=1.0, cross_term_max_rad_s=1e9),
        entry=EntryConfig(ramp_s=0.0),
        guards=GuardConfig(enabled=False),
        disturbance=DisturbanceConfig(enabled=False),
    )
    f = fly(printed, duration_s=4.0, abort_tilt_deg=90.0)
    # with the gain rule's k3 (companion/innerloop.py) it peaks at 60-90 deg rather than flipping
    # (64 deg since the search tilt limit is 33 deg and sigma_hat adapts in HOMING): far beyond the
    # 35 deg tilt bound that the working set keeps well below (11 deg here)
    assert max(f.tilt_deg) >= 60.0
    ours = fly(FlightConfig(), duration_s=4.0)
    assert max(ours.tilt_deg) < 35.0


def test_touchdown_ramp_yields_to_the_controller_while_the_vehicle_still_sinks_fast():
    """Contact declared early (the height estimate too low): the ramp must not drop the vehicle."""
    cfg = FlightConfig()
    st = initial_flight_state(cfg, _hover_inputs(0.0))
    # half-way through the 1 s ramp from 10 N
    td = replace(st.sup, phase=Phase.TOUCHDOWN, t_phase_s=-0.5)
    st = replace(st, phase=Phase.TOUCHDOWN, sup=td, touchdown_thrust_n=10.0)
    _, sinking = flight_step(cfg, st, _hover_inputs(0.01, v_ned_m_s=(0.0, 0.0, 0.5)))
    _, resting = flight_step(cfg, st, _hover_inputs(0.01, v_ned_m_s=(0.0, 0.0, 0.0)))
    assert resting.phase is sinking.phase is Phase.TOUCHDOWN
    assert resting.thrust_n == pytest.approx(10.0 * 0.49)
    assert sinking.thrust_n > 10.0 * 0.49  # the controller's thrust, not the ramp's


def test_a_vehicle_tilted_beyond_the_guard_for_long_enough_aborts_the_landing():
    cfg = FlightConfig()
    st = initial_flight_state(cfg, _hover_inputs(1.0))
    phases = []
    for k in range(1, 60):
        st, out = flight_step(
            cfg, st, _hover_inputs(1.0 + 0.01 * k, euler_rad=(math.radians(70.0), 0.0, 0.0))
        )
        phases.append(out.phase)
    assert phases[0] is Phase.SEARCH and phases[-1] is Phase.ABORT
    assert phases.index(Phase.ABORT) >= int(cfg.guards.tilt_hold_s / 0.01) - 1
    assert any(
        tr.to_phase is Phase.ABORT and tr.reason.startswith("guard: tilt") for tr in out.transitions
    ) or (st.guard.tripped.startswith("tilt"))
