"""companion.flight: the state ``flight_step`` hands on says what its field names say.

``flight_step`` rebuilds its ``FlightState`` every 100 Hz step from its stages' results, by keyword
but without per-field checks (``frozen_maker``), so a stage result handed to the wrong field of the
same type would go unnoticed by the closed-loop tests as long as the vehicle still lands. Here every field of the new
state is checked against an independent source of the same quantity: the step's own outputs and
diagnostics, the inputs, or the previous state, over random inputs in the SEARCH phase (GPS only,
where the target motion is zero, so the relative speed is |mu - v_hat_R|).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.flight import ControllerKind, FlightConfig, FlightInputs, flight_step, initial_flight_state
from companion.homing import HomingState
from companion.intercept import InterceptConfig
from companion.supervisor import Phase
from companion.turnrate import turn_rate

pytestmark = pytest.mark.timeout(120)


def _f(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _vec3(lo: float, hi: float):
    return st.tuples(_f(lo, hi), _f(lo, hi), _f(lo, hi))


@st.composite
def search_samples(draw) -> list[FlightInputs]:
    """Five consecutive samples, 10 ms apart, with the platform 4-30 m away on GPS only."""
    n = 5
    t0 = draw(_f(0.0, 100.0))
    out = []
    for k in range(n):
        d = np.array(draw(_vec3(-1.0, 1.0)))
        if np.linalg.norm(d) < 0.1:
            d = np.array([1.0, 0.0, 0.2])
        rel = d / np.linalg.norm(d) * draw(_f(4.0, 30.0))
        out.append(
            FlightInputs(
                t_s=t0 + 0.01 * (k + 1),
                p_ned_m=draw(_vec3(-20.0, 20.0)),
                v_ned_m_s=draw(_vec3(-3.0, 3.0)),
                euler_rad=draw(st.tuples(_f(-0.4, 0.4), _f(-0.4, 0.4), _f(-math.pi, math.pi))),
                rate_frd_rad_s=draw(_vec3(-1.0, 1.0)),
                p_rel_gps_ned_m=tuple(rel),
                v_platform_ned_m_s=draw(st.one_of(st.none(), _vec3(-5.0, 5.0))),
            )
        )
    return out


def _norm(v) -> float:
    return math.sqrt(sum(x * x for x in v))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(search_samples(), st.sampled_from([ControllerKind.PAPER, ControllerKind.BASELINE]))
def test_every_field_of_the_new_state_matches_an_independent_source(samples, controller):
    # the intercept (issue 10.3) off: in SEARCH the feed-forward velocity is then the platform's own
    cfg = FlightConfig(controller=controller, intercept=InterceptConfig(enabled=False))
    state = initial_flight_state(cfg, samples[0])
    for inp in samples[1:]:
        prev = state
        state, out = flight_step(cfg, prev, inp)
        d = out.diag
        assert state.phase is out.phase is Phase.SEARCH
        assert state.t_s == inp.t_s == d.t_s
        assert state.sup.phase is state.phase
        assert state.obs is not None and state.guid is None
        assert state.obs.p_hat_ned_m == d.p_hat_ned_m
        assert state.obs.v_hat_r_ned_m_s == d.v_hat_r_ned_m_s
        if isinstance(state.ctrl, HomingState):
            assert state.ctrl.rho_hat_m_s == d.rho_hat_m_s
        assert state.yaw_hold_rad == prev.yaw_hold_rad
        assert state.psi_t_rad == d.psi_t_rad
        assert state.t_last_platform_s == inp.t_s  # the GPS difference measured the platform now
        assert state.hold_p_ned_m is None  # not blind
        assert state.last_p_e_norm_m == pytest.approx(_norm(d.p_e_ned_m), rel=1e-12, abs=1e-12)
        # the target's velocity: the platform's, plus the near-side point turning with it at the
        # turn model's rate (guidance.turning_motion): omega e3 x p_rt, p_rt = p_t - p_Q - p_hat
        w = turn_rate(cfg.turn, state.turn, d.v_hat_r_ned_m_s)
        p_rt = [a - b - c for a, b, c in zip(d.p_t_ned_m, inp.p_ned_m, d.p_hat_ned_m, strict=True)]
        v_target = (
            d.v_hat_r_ned_m_s[0] - w * p_rt[1],
            d.v_hat_r_ned_m_s[1] + w * p_rt[0],
            d.v_hat_r_ned_m_s[2],
        )
        rel_v = [a - b for a, b in zip(inp.v_ned_m_s, v_target, strict=True)]
        # the relative speed is low-passed (tau = supervisor.rel_speed_tau_s, exact discretisation)
        # for the convergence test; the first step starts the filter at the raw value
        raw = _norm(rel_v)
        if math.isfinite(prev.last_rel_speed_m_s):
            k = 1.0 - math.exp(-(inp.t_s - prev.t_s) / cfg.supervisor.rel_speed_tau_s)
            raw = prev.last_rel_speed_m_s + (raw - prev.last_rel_speed_m_s) * k
        assert state.last_rel_speed_m_s == pytest.approx(raw, rel=1e-9, abs=1e-12)
        assert state.last_thrust_n == out.thrust_n == d.thrust_n
        assert state.touchdown_thrust_n == prev.touchdown_thrust_n
        assert state.rejected_inputs == d.rejected_inputs == prev.rejected_inputs
