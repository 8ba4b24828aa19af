"""Scores come from the SITL's truth, written here with the SITL's own truth-log writer."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest

from missions.campaign import table
from missions.score import score_run
from sitl.truthlog import TruthLog, TruthRow

ROOT = Path(__file__).resolve().parents[2]


def row(t: float, z: float, chi: bool, contact: str = "none", roll: float = 0.0) -> TruthRow:
    return TruthRow(
        t_s=t, p_ned_m=(0.5 * t, 0.0, z), v_ned_m_s=(0.5, 0.0, 0.2), q_wxyz=(1.0, 0.0, 0.0, 0.0),
        euler_rad=(roll, 0.0, 0.0), rate_frd_rad_s=(0.0, 0.0, 0.0), rotor_thrust_n=(2.7, 2.7, 2.7, 2.7),
        thrust_cmd_n=10.8, plat_p_ned_m=(0.5 * t, 0.0, 0.0), plat_v_ned_m_s=(0.5, 0.0, 0.0), plat_yaw_rad=0.0,
        chi=chi, mode="OFFBOARD", armed=True, landed_state="IN_AIR", contact=contact,
    )  # fmt: skip


def run_folder(tmp: Path, events: list[tuple[float, str, dict]], mission: str = "paper.toml") -> Path:
    shutil.copyfile(ROOT / "missions" / mission, tmp / "mission.toml")
    log = TruthLog(tmp)
    for i in range(300):
        t = i * 0.1
        log.row(row(t, -2.0 + t / 20.0, chi=t >= 15.0, roll=math.radians(10.0) if i == 50 else 0.0))
    for t, kind, data in events:
        log.event(t, kind, **data)
    log.close()
    return tmp


def test_a_touchdown_on_the_deck_is_scored_from_the_sitl_event(tmp_path):
    d = run_folder(tmp_path, [(19.0, "TOUCHDOWN", {"surface": "deck", "p_surface_m": [0.03, -0.04],
                                                   "v_rel_ned_m_s": [0.1, 0.0, 0.2], "tilt_deg": 2.0})])  # fmt: skip
    s = score_run(d, wall_s=10.0)
    assert s["outcome"] == "LANDED" and s["passed"]
    assert s["pad_distance_m"] == pytest.approx(0.05)
    assert s["touchdown_v_z_m_s"] == pytest.approx(0.2) and s["touchdown_v_h_m_s"] == pytest.approx(0.1)
    assert s["chi_grant_t_s"] == pytest.approx(15.0) and s["chi_to_touchdown_s"] == pytest.approx(4.0)
    assert s["max_tilt_deg"] == pytest.approx(10.0, abs=1e-6)
    assert s["max_thrust_to_weight"] == pytest.approx(10.8 / (1.1 * 9.8))
    assert s["real_time_factor"] == pytest.approx(s["sim_time_s"] / 10.0)
    assert s["controller"] == "paper" and "homing" in s["gains"]


def test_a_crash_before_any_touchdown_is_a_crash(tmp_path):
    d = run_folder(tmp_path, [(12.0, "CRASH", {"reason": "hit the side of the platform"})])
    s = score_run(d)
    assert s["outcome"] == "CRASHED" and s["crash_reason"] == "hit the side of the platform"
    assert s["pad_distance_m"] is None


def test_a_crash_after_a_touchdown_is_a_crash_not_a_landing(tmp_path):
    """A touchdown that lifts off again and comes down badly (found on a 5 m/s deck with SIH's drag)."""
    d = run_folder(tmp_path, [(19.0, "TOUCHDOWN", {"surface": "deck", "p_surface_m": [0.02, 0.0],
                                                   "v_rel_ned_m_s": [0.1, 0.0, 0.2], "tilt_deg": 26.0}),
                              (19.001, "LIFTOFF", {"surface": "deck"}),
                              (19.5, "CRASH", {"reason": "deck contact: horizontal speed 1.27 m/s > 1.0 m/s"})])  # fmt: skip
    s = score_run(d)
    assert s["outcome"] == "CRASHED" and not s["passed"]
    assert s["crash_reason"] == "deck contact: horizontal speed 1.27 m/s > 1.0 m/s"


def test_no_touchdown_is_a_timeout_which_passes_only_where_it_is_expected(tmp_path):
    a = tmp_path / "a"
    a.mkdir()
    assert not score_run(run_folder(a, []))["passed"]
    b = tmp_path / "b"
    b.mkdir()
    s = score_run(run_folder(b, [], mission="no-auth.toml"))
    assert s["outcome"] == "TIMEOUT" and s["passed"]


def test_the_comparison_table_gives_every_seed_and_the_median():
    a = {"outcome": "LANDED", "pad_distance_m": 0.02, "touchdown_v_z_m_s": 0.2, "touchdown_v_h_m_s": 0.03,
         "chi_to_touchdown_s": 4.0, "orbit_error_rms_m": 0.03, "max_tilt_deg": 30.0}  # fmt: skip
    b = {**a, "outcome": "CRASHED", "pad_distance_m": None}
    text = table({"paper": [a, a], "baseline": [a, b]})
    lines = text.splitlines()
    assert lines[0].split()[:2] == ["controller", "seed"]
    assert sum(1 for line in lines if "median" in line) == 2
    assert "2/2 landed" in text and "1/2 landed" in text


def test_time_from_offboard_to_the_first_vision_fix_comes_from_the_controller_log(tmp_path):
    """truth.csv says when the autopilot was in OFFBOARD (from t = 0 here), controller.csv's
    vision_fix column when the flight core first used a fix."""
    from companion.flight import FlightDiag

    d = run_folder(tmp_path, [])
    names = FlightDiag.fields()
    with open(d / "controller.csv", "w") as f:
        f.write(",".join(("t_s", "phase", *names)) + "\n")
        for i in range(100):
            t = 1.0 + 0.1 * i
            vals = {n: 0.0 for n in names}
            vals["t_s"] = t
            vals["vision_fix"] = 1.0 if i >= 42 else 0.0
            f.write(",".join([f"{t:.3f}", "SEARCH", *(str(vals[n]) for n in names)]) + "\n")
    s = score_run(d)
    assert s["t_offboard_to_first_fix_s"] == pytest.approx(5.2)
    (d / "controller.csv").unlink()
    assert score_run(d)["t_offboard_to_first_fix_s"] is None
