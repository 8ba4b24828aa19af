"""The envelope map: feasibility from the physics, the table and the picture from flight summaries."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from companion.intercept import InterceptConfig, top_speed_m_s
from missions.envelope import (
    HANDOVER_S,
    Cell,
    cell_duration_s,
    chase_s,
    draw,
    envelope_specs,
    feasible,
    flyable,
    required_force_ratio,
    tabulate,
    write_csv,
)

ROOT = Path(__file__).resolve().parents[2]
CFG = InterceptConfig()


def test_the_straight_line_limit_is_the_top_speed():
    v = top_speed_m_s(CFG, 1.1)
    assert required_force_ratio(CFG, 1.1, Cell(v, 0.0)) == pytest.approx(1.0)
    assert feasible(CFG, 1.1, Cell(v - 0.1, 0.0)) and not feasible(CFG, 1.1, Cell(v + 0.1, 0.0))


def test_a_turn_adds_its_centripetal_force_to_the_drag():
    # 14 m/s: drag 6.58 N / 1.1 kg = 5.98 m/s^2; at 0.3 rad/s, 4.2 m/s^2 more, at right angles
    ratio = required_force_ratio(CFG, 1.1, Cell(14.0, 0.3))
    assert ratio == pytest.approx(
        ((14 * 0.3) ** 2 + ((0.05 * 14 + 0.03 * 196) / 1.1) ** 2) ** 0.5 / (9.8 * 0.70021), rel=1e-4
    )
    assert not feasible(CFG, 1.1, Cell(14.0, 0.3)) and feasible(CFG, 1.1, Cell(10.0, 0.3))


def test_flights_become_one_row_per_cell_and_a_picture(tmp_path):
    cells = [Cell(0.0, 0.0), Cell(14.0, 0.4)]
    ok = {"outcome": "LANDED", "pad_distance_m": 0.02, "touchdown_v_z_m_s": 0.2, "touchdown_v_h_m_s": 0.05,
          "touchdown_tilt_deg": 3.0, "controller": "paper"}  # fmt: skip
    summaries = [
        {**ok, "scenario": "v0-r0-fixed", "seed": 1},
        {**ok, "scenario": "v0-r0-fixed", "seed": 2, "pad_distance_m": 0.2},  # landed, off the pad
        {"outcome": "TIMEOUT", "scenario": "v14-r0.4-fixed", "controller": "paper", "seed": 1},
    ]
    rows = tabulate(summaries, cells, 1.1)
    by = {(r["speed_m_s"], r["turn_rate_rad_s"]): r for r in rows}
    assert by[(0.0, 0.0)]["landed_share"] == 0.5 and by[(0.0, 0.0)]["median_pad_m"] == pytest.approx(0.11)
    assert by[(14.0, 0.4)]["landed_share"] == 0.0 and not by[(14.0, 0.4)]["feasible"]
    write_csv(tmp_path / "envelope.csv", rows)
    assert len((tmp_path / "envelope.csv").read_text().splitlines()) == 3
    assert draw(tmp_path / "envelope.png", rows, [0.0, 14.0], [0.0, 0.4]).stat().st_size > 10_000


def test_every_cell_is_a_flight_of_the_campaign_runner_with_its_platform_overlaid():
    specs = envelope_specs([Cell(4.0, 0.1)], ["paper", "baseline"], ["fixed"], [1, 2], 1.1)
    assert len({s.key for s in specs}) == 4
    assert specs[0].patch == {
        "mission": {"duration_s": cell_duration_s(70.0, CFG, 1.1, Cell(4.0, 0.1))},
        "platform": {"trajectory": "turn", "speed_m_s": 4.0, "yaw_rate_rad_s": 0.1},
    }


def test_a_fast_deck_gets_the_time_its_chase_takes_and_an_outrunning_one_is_marked():
    """The deck's lead at the hand-over, v * HANDOVER_S, closed at the cruise v_c - v."""
    v_c = CFG.cruise_fraction * top_speed_m_s(CFG, 1.1)
    assert chase_s(CFG, 1.1, Cell(12.0, 0.0)) == pytest.approx(12.0 * HANDOVER_S / (v_c - 12.0))
    assert cell_duration_s(70.0, CFG, 1.1, Cell(0.0, 0.0)) == 70.0
    assert cell_duration_s(70.0, CFG, 1.1, Cell(12.0, 0.2)) == pytest.approx(
        70.0 + 12.0 * HANDOVER_S / (v_c - 12.0)
    )
    assert chase_s(CFG, 1.1, Cell(v_c + 0.01, 0.0)) is None
    assert cell_duration_s(70.0, CFG, 1.1, Cell(v_c + 0.01, 0.0)) == 70.0
    row = tabulate(
        [{"outcome": "TIMEOUT", "scenario": "v14-r0-fixed", "controller": "paper"}], [Cell(14.0, 0.0)], 1.1
    )
    assert row[0]["feasible"] and not row[0]["caught"]  # within the top speed, beyond the cruise
    assert not flyable(CFG, 1.1, Cell(14.0, 0.0)) and flyable(CFG, 1.1, Cell(12.0, 0.0))


def test_a_cell_not_flown_gets_a_row_and_a_mark_but_no_share(tmp_path):
    cells = [Cell(0.0, 0.0), Cell(14.0, 0.4)]
    ok = {"outcome": "LANDED", "pad_distance_m": 0.02, "touchdown_v_z_m_s": 0.2, "touchdown_v_h_m_s": 0.05,
          "touchdown_tilt_deg": 3.0, "controller": "paper", "scenario": "v0-r0-fixed"}  # fmt: skip
    rows = tabulate([ok], cells, 1.1, unflown=[(Cell(14.0, 0.4), "paper", "fixed")])
    by = {(r["speed_m_s"], r["turn_rate_rad_s"]): r for r in rows}
    assert by[(14.0, 0.4)]["flights"] == 0 and by[(14.0, 0.4)]["landed_share"] is None
    assert by[(0.0, 0.0)]["landed_share"] == 1.0
    assert draw(tmp_path / "e.png", rows, [0.0, 14.0], [0.0, 0.4]).stat().st_size > 10_000


def test_the_gimbal_mount_overlays_the_camera_table_and_an_unknown_one_is_refused(tmp_path):
    specs = envelope_specs([Cell(10.0, 0.3)], ["paper"], ["fixed", "gimbal"], [1], 1.1)
    assert [s.scenario for s in specs] == ["v10-r0.3-fixed", "v10-r0.3-gimbal"]
    assert "camera" not in specs[0].patch
    assert specs[1].patch == {
        "mission": {"duration_s": cell_duration_s(70.0, CFG, 1.1, Cell(10.0, 0.3))},
        "platform": {"trajectory": "turn", "speed_m_s": 10.0, "yaw_rate_rad_s": 0.3},
        "camera": {"mount": "gimbal"},
    }
    proc = subprocess.run([sys.executable, "-m", "missions", "envelope", "--mount", "wobbly", "--out", str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)  # fmt: skip
    assert proc.returncode == 2 and "unknown camera mount" in proc.stderr and "fixed, gimbal" in proc.stderr
