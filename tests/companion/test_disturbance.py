"""The rate disturbance observer (G10)-(G12) (companion/disturbance.py, docs/GAINS.md).

The plant in these tests is the observer's own model made real: a body rate that follows the
setpoint sent ``delay`` earlier through a first-order lag, plus a disturbance on the rate. Against
it the observer's claims have closed forms: no disturbance -> nothing added; a constant one ->
cancelled; a sinusoid of frequency w -> left as |1 - G(jw) Q(jw)| of itself.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import replace

import pytest

from companion.disturbance import DOB_IDLE, DisturbanceConfig, DobState, RateModel, delayed_setpoint, dob_step
from companion.innerloop import InnerLoopConfig, rate_model
from missionfile import MissionFileError, loads

DT = 0.01


def fly(cfg, model, setpoint, disturbance, n, plant=None):
    """Close the observer around a plant (default: its own model) for n samples; (t, w, sent) per step.

    The sample at t shows the rate at t: the lag driven by the setpoint sent ``delay_s`` before t."""
    plant = plant or model
    st, w, m = DOB_IDLE, 0.0, 0.0
    sent: list[tuple[float, float]] = []
    out = []
    for k in range(n):
        t = k * DT
        w = m + disturbance(t)
        st, u = dob_step(cfg, model, st, t, True, (setpoint(t), 0.0, 0.3), (w, 0.0, 0.0))
        out.append((t, w, u))
        sent.append((t, u[0]))
        # the plant: the setpoint sent at or before t + DT - delay, through the lag
        t_in = t + DT - plant.delay_s
        u_in = next((x for tk, x in reversed(sent) if tk <= t_in + 1e-9), 0.0)
        m += (u_in - m) * (1.0 - math.exp(-DT / plant.lag_s))
    return out


MODEL = RateModel(delay_s=0.145, lag_s=0.048)  # PX4's figures (docs/GAINS.md) at 50 ms one-way


def test_without_a_disturbance_the_observer_adds_nothing_to_any_setpoint():
    steps = fly(DisturbanceConfig(), MODEL, lambda t: 0.8 if 0.5 <= t < 1.5 else -0.3, lambda t: 0.0, 300)
    for t, _w, u in steps:
        expect = 0.8 if 0.5 <= t < 1.5 else -0.3
        assert u[0] == pytest.approx(expect, abs=1e-9)
        assert u[2] == 0.3  # yaw passes through


def test_a_constant_rate_disturbance_is_cancelled():
    steps = fly(DisturbanceConfig(), MODEL, lambda t: 0.2, lambda t: 0.5, 400)
    _t, w, u = steps[-1]
    assert u[0] == pytest.approx(0.2 - 0.5, abs=1e-6)  # the setpoint less the disturbance
    assert w == pytest.approx(0.2, abs=1e-6)  # the rate is the one asked for


@pytest.mark.parametrize(("omega", "left_at_most"), [(1.0, 0.25), (math.pi, 0.7), (6.0, 1.2)])
def test_a_sinusoid_is_left_as_one_minus_g_q_of_itself(omega, left_at_most):
    """(G10)-(G12) with the model exact: omega_meas = (1 - G Q) d, G = e^{-s D} / (1 + s lag),
    Q = 1 / (1 + s q_tau): most of a slow disturbance cancelled, 0.5 Hz (paper-tv's) left at 0.66
    through 50 ms of latency, and above about 5 rad/s (the round trip's half period) amplified."""
    cfg = DisturbanceConfig(q_tau_s=0.02)
    steps = fly(cfg, MODEL, lambda t: 0.0, lambda t: 0.3 * math.sin(omega * t), 2000)
    tail = [(t, w) for t, w, _ in steps if t >= 10.0]
    amp = 2.0 * abs(sum(w * cmath.exp(-1j * omega * t) for t, w in tail) / len(tail)) / 0.3
    s = 1j * omega
    g = cmath.exp(-s * MODEL.delay_s) / (1.0 + s * MODEL.lag_s)
    q = 1.0 / (1.0 + s * cfg.q_tau_s)
    assert amp == pytest.approx(abs(1.0 - g * q), rel=0.08)
    assert amp < left_at_most


def test_what_is_fed_forward_is_capped():
    cfg = DisturbanceConfig(max_rad_s=0.25)
    steps = fly(cfg, MODEL, lambda t: 0.0, lambda t: 2.0, 300)
    assert min(u[0] for _, _, u in steps) == pytest.approx(-0.25)


def test_on_the_ground_or_disabled_it_passes_the_setpoint_and_forgets():
    busy = DobState(((0.0, 0.1, 0.1),), (0.4, 0.4), (0.5, -0.5), 0.0)
    for cfg, airborne in ((DisturbanceConfig(), False), (DisturbanceConfig(enabled=False), True)):
        st, u = dob_step(cfg, MODEL, busy, 0.01, airborne, (0.1, 0.2, 0.3), (0.0, 0.0, 0.0))
        assert u == (0.1, 0.2, 0.3) and st == DOB_IDLE


def test_it_starts_from_the_measured_rate_with_nothing_to_add():
    st, u = dob_step(DisturbanceConfig(), MODEL, DOB_IDLE, 5.0, True, (0.1, 0.2, 0.3), (0.7, -0.4, 0.0))
    assert u == (0.1, 0.2, 0.3) and st.model == (0.7, -0.4) and st.d_hat == (0.0, 0.0)


def test_a_repeated_sample_advances_nothing():
    st, _ = dob_step(DisturbanceConfig(), MODEL, DOB_IDLE, 1.0, True, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    st, _ = dob_step(DisturbanceConfig(), MODEL, st, 1.01, True, (0.0, 0.0, 0.0), (0.5, 0.0, 0.0))
    again, _ = dob_step(DisturbanceConfig(), MODEL, st, 1.01, True, (0.0, 0.0, 0.0), (0.9, 0.0, 0.0))
    assert again.model == st.model and again.d_hat == st.d_hat and again.history == st.history


def test_the_history_keeps_one_dead_time_and_holds_the_setpoint_in_force():
    hist = ((0.0, 1.0, 1.0), (0.1, 2.0, 2.0), (0.2, 3.0, 3.0))
    assert delayed_setpoint(hist, 0.15) == (2.0, 2.0)
    assert delayed_setpoint(hist, -1.0) == (1.0, 1.0)  # before the first: the oldest
    assert delayed_setpoint(hist, 0.2) == (3.0, 3.0)
    steps = DOB_IDLE
    for k in range(100):
        steps, _ = dob_step(DisturbanceConfig(), MODEL, steps, k * DT, True, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert len(steps.history) <= round(MODEL.delay_s / DT) + 2
    assert steps.history[0][0] <= 99 * DT - MODEL.delay_s


def test_the_model_is_the_rate_loop_plus_the_round_trip():
    loop = InnerLoopConfig()
    m = rate_model(loop, 0.05)
    assert m.delay_s == pytest.approx(0.145) and m.lag_s == loop.rate_lag_s
    assert rate_model(loop, -1.0).delay_s == pytest.approx(loop.rate_delay_s)  # not measured: no link


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"q_tau_s": 0.0}, r"q_tau_s must be in \(0, 5\] s \(got 0.0\)"),
        ({"q_tau_s": math.nan}, "q_tau_s"),
        ({"max_rad_s": -0.1}, r"max_rad_s must be >= 0 \(got -0.1\)"),
    ],
)
def test_a_bad_value_is_refused_naming_its_key(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DisturbanceConfig(**kwargs)


def test_a_bad_mission_value_names_the_file_and_the_table():
    from companion.flight import load_flight_config

    mission = loads("[companion.disturbance]\nq_tau_s = -1.0\n", "m.toml")
    with pytest.raises(MissionFileError, match=r"m\.toml.*companion\.disturbance.*q_tau_s"):
        load_flight_config(mission)
    cfg = load_flight_config(loads("[companion.disturbance]\nenabled = false\n", "m.toml"))
    assert cfg.disturbance.enabled is False


def test_the_flight_core_runs_it_in_the_air_with_the_paper_controller_only():
    from companion.flight import ControllerKind, FlightConfig, FlightInputs, dob_stage, schedule_gains
    from companion.supervisor import Phase

    cfg = schedule_gains(FlightConfig(), 0.05)
    assert cfg.rate_model.delay_s == pytest.approx(0.145)  # the round trip is in the model
    inputs = FlightInputs(0.0, (0.0, 0.0, -2.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.2, 0.1, 0.0))
    st, u = dob_stage(cfg, DOB_IDLE, inputs, 0.0, Phase.ORBIT, (0.0, 0.0, 0.0))
    assert st.history  # started: the model at the measured rate
    for phase, c, landed in (
        (Phase.TOUCHDOWN, cfg, False),
        (Phase.LANDED, cfg, False),
        (Phase.DESCENT, cfg, True),  # the autopilot reports the vehicle on the ground
        (Phase.ORBIT, replace(cfg, controller=ControllerKind.BASELINE), False),
    ):
        idle, u = dob_stage(c, st, replace(inputs, landed=landed), 0.01, phase, (0.1, 0.2, 0.3))
        assert idle == DOB_IDLE and u == (0.1, 0.2, 0.3), phase


def test_at_a_limit_the_estimate_is_held_and_the_model_goes_on():
    cfg = DisturbanceConfig()
    st, _ = dob_step(cfg, MODEL, DOB_IDLE, 0.0, True, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    st, _ = dob_step(cfg, MODEL, st, 0.01, True, (0.0, 0.0, 0.0), (0.4, 0.0, 0.0))
    held, u = dob_step(cfg, MODEL, st, 0.02, True, (0.5, 0.0, 0.0), (0.9, 0.0, 0.0), hold=True)
    assert held.d_hat == st.d_hat and u[0] == pytest.approx(0.5 - st.d_hat[0])
    assert held.history[-1] == (0.02, u[0], u[1])  # what was sent is what the model will see


def test_estimated_but_not_fed_forward_the_setpoint_goes_out_as_it_is():
    """SEARCH (companion/flight.py): the estimate converges all the same, for the HOMING that follows."""
    st = DOB_IDLE
    for k in range(300):
        w = 0.0 if k == 0 else 0.2 + 0.5  # the rate settled on the setpoint, plus the disturbance
        st, u = dob_step(
            DisturbanceConfig(), MODEL, st, k * DT, True, (0.2, 0.0, 0.0), (w, 0.0, 0.0), feed=False
        )
        assert u == (0.2, 0.0, 0.0)
    assert st.d_hat[0] == pytest.approx(0.5, abs=1e-3)
