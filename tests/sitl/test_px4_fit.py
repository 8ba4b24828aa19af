"""The px4 inner loop against the real PX4 1.16 SIH recordings (tests/fixtures/px4-sih/).

The recorded body-rate doublets and thrust steps are replayed through the SITL's inner loop
(tests/sitl/px4_replay.py) and fitted exactly as docs/PX4-INNER-LOOP.md describes
(tests/sitl/fopdt.py).  On the ``px4-sih`` airframe every doublet's delay and time constant
must lie within 20 % of the recorded fit of its axis (roll/pitch ~45 / 48 ms, yaw ~128 / 308 ms),
and the thrust path within 20 % of the recorded ~63 ms.  The ``paper`` airframe has faster
motors (15 ms): its roll/pitch response is PX4-like in its rise (delay + tau within 20 % of the
recording's), not in its split.  The takeoff ends as PX4's does (recording 2).
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from tests.sitl.fopdt import fit_rate_step, fit_thrust_steps
from tests.sitl.px4_replay import (
    FIXTURES,
    physics_for,
    recorded_doublets,
    recorded_thrust_steps,
    replay_doublet,
    replay_thrust,
)
from tests.sitl.px4_takeoff import fly_takeoff

pytestmark = pytest.mark.timeout(120)

DOUBLETS = recorded_doublets()
IDS = [f"{d.axis}-{d.amp:.1f}" for d in DOUBLETS]


def _recorded_axis_fit(axis: str) -> tuple[float, float]:
    """Mean recorded (delay, tau) in ms of the axis' two doublets (0.3 and 1 rad/s)."""
    ds = [d for d in DOUBLETS if d.axis == axis]
    return float(np.mean([d.delay_ms for d in ds])), float(np.mean([d.tau_ms for d in ds]))


def _sitl_fit(airframe: str, d):
    t, y = replay_doublet(physics_for(airframe), d)
    before = (t >= d.t_edge_s - 0.05) & (t < d.t_edge_s)
    return fit_rate_step(t, y, d.edges, float(y[before].mean()), d.t_edge_s - 0.05, d.t_zero_s + 0.5)


@pytest.mark.parametrize("d", DOUBLETS, ids=IDS)
def test_the_fit_procedure_reproduces_the_recorded_fits(d) -> None:
    """Our FOPDT fit on the recorded rates gives the recording's own numbers (within 3 ms)."""
    rows = np.genfromtxt(FIXTURES / "rate-steps-doublets.csv", delimiter=",", names=True)
    fit = fit_rate_step(rows["t_s"], rows["pqr"[d.index]], d.edges, d.y0, d.t_edge_s - 0.05, d.t_zero_s + 0.5)
    assert fit.delay_s * 1e3 == pytest.approx(d.delay_ms, abs=3.0)
    assert fit.tau_s * 1e3 == pytest.approx(d.tau_ms, abs=3.0)


@pytest.mark.parametrize("d", DOUBLETS, ids=IDS)
def test_px4_sih_rate_response_matches_the_recording(d) -> None:
    rec_delay, rec_tau = _recorded_axis_fit(d.axis)
    fit = _sitl_fit("px4-sih", d)
    assert fit.delay_s * 1e3 == pytest.approx(rec_delay, rel=0.2)
    assert fit.tau_s * 1e3 == pytest.approx(rec_tau, rel=0.2)


@pytest.mark.parametrize("d", [d for d in DOUBLETS if d.amp == 1.0], ids=["roll", "pitch", "yaw"])
def test_paper_airframe_rate_response_is_px4_like(d) -> None:
    """PX4's gains scaled to the paper's inertia and rotors: the same rise (delay + tau)."""
    rec_delay, rec_tau = _recorded_axis_fit(d.axis)
    fit = _sitl_fit("paper", d)
    assert (fit.delay_s + fit.tau_s) * 1e3 == pytest.approx(rec_delay + rec_tau, rel=0.2)


def test_px4_sih_thrust_response_matches_the_recording() -> None:
    edges, m = recorded_thrust_steps()
    rec = m["imu_fit_drag"]
    t, _, a_up, vz = replay_thrust(physics_for("px4-sih"))
    fit = fit_thrust_steps(t, a_up, vz, edges, 30.2, 35.2)
    assert fit.delay_s < 0.010  # not resolvable in the recording either
    assert (fit.delay_s + fit.tau_s) * 1e3 == pytest.approx(rec["delay_ms"] + rec["tau_ms"], rel=0.2)
    assert fit.gain == pytest.approx(rec["K"], rel=0.1)  # 4 SIH_T_MAX / SIH_MASS = 20
    assert fit.drag_per_s == pytest.approx(rec["c_per_vz_ned"], rel=0.1)  # SIH_KDV / SIH_MASS


def _recorded_handover() -> tuple[float, float, float]:
    """(t since NAV_TAKEOFF, height, climb) while EXTENDED_SYS_STATE went TAKEOFF -> IN_AIR: the
    0.2 s (one 5 Hz report) before the first IN_AIR row, averaged; and the final height."""
    rows = list(csv.DictReader((FIXTURES / "takeoff.csv").open()))
    t = np.array([float(r["t_since_takeoff_cmd_s"]) for r in rows])
    h = np.array([float(r["height_above_home_m"]) for r in rows])
    climb = -np.array([float(r["vz_ned"]) for r in rows])
    ls = [r["landed_state"] for r in rows]
    first = next(i for i in range(1, len(ls)) if ls[i - 1] == "3" and ls[i] == "2")
    win = (t > t[first] - 0.2) & (t <= t[first])
    return float(t[first]), float(h[win].mean()), float(climb[win].mean())


@pytest.mark.parametrize("airframe", ["px4-sih", "paper"])
def test_takeoff_hands_over_as_px4_does(airframe: str) -> None:
    """AUTO.TAKEOFF ends within NAV_MC_ALT_RAD (0.8 m) below the target while still climbing,
    shows AUTO_LOITER and Hold completes the climb to MIS_TAKEOFF_ALT (2.5 m)."""
    _, rec_h, rec_climb = _recorded_handover()
    assert 2.5 - 0.8 <= rec_h <= 2.5 and rec_climb > 0.5  # what the recording says
    tr = fly_takeoff(physics_for(airframe))
    _, h, climb = tr.handover()
    assert 2.5 - 0.8 <= h <= 2.5 - 0.6
    assert h == pytest.approx(rec_h, abs=0.15)
    assert climb == pytest.approx(rec_climb, abs=0.2)
    late = tr.t_s > 15.0
    assert set(tr.mode[int(np.argmax(late)) :]) == {"AUTO_LOITER"}
    assert np.abs(tr.height_m[late] - 2.5).max() < 0.1
    assert np.abs(tr.climb_m_s[late]).max() < 0.1


def test_recording_metrics_are_the_fixture_sources() -> None:
    """The fixtures carry what the tests rely on (guards against a truncated copy)."""
    metrics = json.loads((FIXTURES / "rate-steps-metrics.json").read_text())["results"]
    assert len(metrics) == 6 and {m["axis"] for m in metrics} == {"roll", "pitch", "yaw"}
    params = json.loads((FIXTURES / "params.json").read_text())["params"]
    assert params["SIH_T_TAU"]["value"] == pytest.approx(0.05)
    assert params["NAV_MC_ALT_RAD"]["value"] == pytest.approx(0.8)
