"""Acceptance: whole missions, SITL and companion as two processes on loopback UDP, in lockstep.

Each run is flown once per test session (module fixtures) through the same entry point a user
types (`python -m missions run`), and the assertions read its run folder.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

from companion.replay import replay
from missionfile import load
from missions.score import read_table

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"
FIGURES = ("fig4_path.png", "fig5_errors.png", "fig6_speeds.png", "fig7_adaptive.png", "fig8_thrust_rates.png",
           "fig9_errors_thrust.png")  # fmt: skip

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]


def fly(
    name: str | Path, out: Path, *extra: str, figures: bool = False, python: tuple[str, ...] = ()
) -> dict:
    """``python -m missions run MISSION --out DIR``: the README's first command, minus the install.

    ``name``: a bundled mission, or a mission file.  Figures only where a test looks at them
    (``figures=True``): drawing them costs more CPU than the flight.  ``python``: options of the
    runner's interpreter (its children's are their own); what the runner printed is kept beside
    the run folder (``<out>.stderr``)."""
    extra = extra if figures else (*extra, "--no-figures")
    mission = name if isinstance(name, Path) else MISSIONS / f"{name}.toml"
    proc = subprocess.run(
        [sys.executable, *python, "-m", "missions", "run", str(mission), "--out", str(out), *extra],
        cwd=ROOT, capture_output=True, text=True, timeout=360,
    )  # fmt: skip
    out.with_name(out.name + ".stderr").write_text(proc.stderr)
    summary_path = out / "summary.json"
    assert summary_path.exists(), f"no summary.json; missions said:\n{proc.stderr[-4000:]}"
    return json.loads(summary_path.read_text())


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "run"
    return out, fly("paper", out, figures=True)


@pytest.fixture(scope="module")
def paper_again(tmp_path_factory):
    """The paper mission again, its physics compiled (``[sitl] physics_kernel``) and its tick
    timed (``[sitl] perf_counters``): the first flight's is interpreted (lockstep's "auto") and
    untimed, so the two runs compare the kernels over a whole flight too, and show that the perf
    counters change nothing."""
    folder = tmp_path_factory.mktemp("paper2")
    text = (MISSIONS / "paper.toml").read_text()
    mission = folder / "paper.toml"
    mission.write_text(
        text.replace("\n[sitl]", '\n[sitl]\nphysics_kernel = "compiled"\nperf_counters = true', 1)
    )
    assert 'physics_kernel = "compiled"\nperf_counters = true' in mission.read_text()
    out = folder / "run"
    return out, fly(mission, out, python=("-X", "importtime"))  # the import log: see the figures test


def assert_landed_within_the_acceptance_bounds(s: dict) -> None:
    assert s["outcome"] == "LANDED", s
    assert s["pad_distance_m"] <= 0.15
    assert abs(s["touchdown_v_z_m_s"]) <= 0.5
    assert s["touchdown_v_h_m_s"] <= 0.3
    assert s["max_tilt_deg"] <= 35.0


def test_the_paper_mission_lands_on_the_moving_deck(paper):
    out, s = paper
    assert_landed_within_the_acceptance_bounds(s)
    assert s["chi_to_touchdown_s"] is not None and s["chi_grant_t_s"] == pytest.approx(15.0, abs=0.05)
    for f in FIGURES:
        assert (out / f).stat().st_size > 10_000, f


def test_the_paper_mission_with_time_varying_disturbances_lands(tmp_path):
    assert_landed_within_the_acceptance_bounds(fly("paper-tv", tmp_path / "run"))


def test_without_authorisation_it_orbits_and_never_descends(tmp_path):
    out = tmp_path / "run"
    s = fly("no-auth", out)
    assert s["outcome"] == "TIMEOUT" and s["passed"]
    ctrl = read_table(out / "controller.csv")
    phases = set(ctrl["phase"])
    assert "ORBIT" in phases and not phases & {"DESCENT", "TOUCHDOWN", "LANDED"}
    truth = read_table(out / "truth.csv")
    late = truth["t_s"] > 15.0
    height = truth["plat_p_d_m"][late] - truth["p_d_m"][late]
    assert height.min() > 0.6, "it must stay on the sphere above the deck"


def test_authorisation_withdrawn_during_descent_climbs_back_then_lands_when_granted_again(tmp_path):
    out = tmp_path / "run"
    s = fly("auth-withdrawn", out)
    ctrl = read_table(out / "controller.csv")
    t, phase, ell = ctrl["t_s"], ctrl["phase"], ctrl["ell_m"]
    descending = t[phase == "DESCENT"]
    assert len(descending) and descending[0] < 17.0, "the descent starts after the first grant"
    after_withdraw = (t > 17.5) & (t < 24.0)
    assert "ORBIT" in set(phase[after_withdraw]), "withdrawn authorisation sends it back to the orbit"
    assert ell[(t > 22.0) & (t < 24.0)].min() > ell[(t > 16.5) & (t < 17.5)].min(), "it climbs back"
    assert s["outcome"] == "LANDED" and s["touchdown_t_s"] > 24.0


def test_same_mission_and_seed_give_identical_runs(paper, paper_again):
    """... whether the physics steps are interpreted or compiled (sitl/kernel.py)."""
    (a, sa), (b, sb) = paper, paper_again
    volatile = {"wall_time_s", "real_time_factor", "lockstep_resends"}  # resends follow wall-clock timeouts
    assert {k: v for k, v in sa.items() if k not in volatile} == {
        k: v for k, v in sb.items() if k not in volatile
    }
    assert (a / "truth.csv").read_bytes() == (b / "truth.csv").read_bytes()
    assert setpoints(a / "flight.tlog") == setpoints(b / "flight.tlog")
    assert not list(b.glob("*.png")), (
        "--no-figures drew figures"
    )  # and the figures are not part of the flight


def test_the_sitl_times_the_phases_of_its_ticks_when_asked(paper, paper_again):
    def stop_event(run: Path) -> dict:
        return json.loads((run / "events.jsonl").read_text().splitlines()[-1])

    timed, untimed = stop_event(paper_again[0]), stop_event(paper[0])
    assert "perf_us_per_tick" not in untimed
    per = timed["perf_us_per_tick"]
    assert timed["perf_ticks"] >= 2000 and per["total"] > 0.0
    assert list(per) == ["estimate and autopilot", "telemetry and participants", "truth row", "receive",
                         "control and physics", "total"]  # fmt: skip


def test_no_figures_means_no_matplotlib(paper_again):
    """``missions run --no-figures`` never imports matplotlib (0.5-1 CPU-s), and a run that draws
    imports it only after the flight, not while its two processes start on the same cores."""
    out, _ = paper_again
    imports = out.with_name(out.name + ".stderr").read_text()
    assert "import time:" in imports and " missions.runner" in imports, "the runner's import log"
    assert "matplotlib" not in imports


def setpoints(tlog: Path) -> list[tuple]:
    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    out = []
    while (m := log.recv_match(type="SET_ATTITUDE_TARGET")) is not None:
        out.append((m.time_boot_ms, m.thrust, m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate))
    log.close()
    return out


def test_replay_of_a_lockstep_run_reproduces_every_setpoint(paper):
    out, _ = paper
    n = len(setpoints(out / "flight.tlog"))
    assert n > 2000
    result = replay(out / "flight.tlog", load(out / "mission.toml"))
    assert result.identical, result.describe()
    assert result.recorded == n


def test_the_tlog_parses_with_pymavlinks_own_log_dump(paper):
    out, _ = paper
    proc = subprocess.run(
        [sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "HEARTBEAT", str(out / "flight.tlog")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "HEARTBEAT" in proc.stdout


def test_replay_through_a_changed_controller_diverges_only_once_the_flight_core_flies(paper, tmp_path):
    out, _ = paper
    changed = tmp_path / "baseline.toml"
    text = (out / "mission.toml").read_text()
    changed.write_text(text.replace('controller = "paper"', 'controller = "baseline"', 1))
    result = replay(out / "flight.tlog", load(changed))
    assert result.recorded == result.replayed and not result.identical
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    offboard_t = next(e["t_s"] for e in events if e["kind"] == "MODE" and e["mode"] == "OFFBOARD")
    assert result.first_divergence_t_s >= offboard_t - 1.5, "the same sequence until the flight core starts"


@pytest.mark.parametrize("name", ["line-5ms", "turn-5ms", "stop-and-go"])
def test_it_lands_on_platforms_that_drive_other_paths(name, tmp_path):
    assert_landed_within_the_acceptance_bounds(fly(name, tmp_path / "run"))
