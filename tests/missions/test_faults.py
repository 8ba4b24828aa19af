"""The fault matrix: its rows, and how a row's outcome is read from the SITL's truth."""

from __future__ import annotations

import pytest

from missions.faults import ROWS, FaultResult, classify, fault_specs, format_faults
from missions.runner import FaultHooks

ISSUE_ROWS = (
    "cpu-hog", "loss-0", "loss-5", "loss-10", "loss-30", "latency-20ms", "latency-50ms", "latency-100ms",
    "dup-reorder-5", "kill-1.5m", "kill-0.6m", "kill-0.3m", "kill-restart", "camera-drop-50", "camera-drop-95",
    "camera-latency-0.3s", "gps-sigma-0.5m", "gps-dropout-5s", "range-glitch", "rogue-disarm",
    "rogue-disarm-signed",
)  # fmt: skip


def test_the_matrix_has_every_row_of_the_issue_once():
    assert tuple(r.name for r in ROWS) == ISSUE_ROWS


def test_rows_that_need_the_wall_clock_fly_in_real_time():
    for r in ROWS:
        needs_wall_clock = r.hooks.active
        assert r.realtime == needs_wall_clock, r.name


def test_every_row_becomes_one_flight_of_the_mission_with_its_overlay(tmp_path):
    from missions.__main__ import _resolve_mission

    specs = fault_specs(_resolve_mission("paper"))
    assert [s.scenario for s in specs] == list(ISSUE_ROWS)
    assert len({s.key for s in specs}) == len(specs)
    loss = next(s for s in specs if s.scenario == "loss-10")
    assert loss.patch == {"link": {"loss_probability": 0.10}} and loss.seed == 1
    signed = next(s for s in specs if s.scenario == "rogue-disarm-signed")
    assert signed.patch["link"]["signing_key_hex"] == signed.patch["companion"]["link"]["signing_key_hex"]


@pytest.mark.parametrize(
    ("summary", "events", "outcome"),
    [
        ({"outcome": "LANDED", "pad_distance_m": 0.02}, [], "LANDED"),
        ({"outcome": "CRASHED", "crash_reason": "ground contact"}, [{"kind": "FAILSAFE"}], "CRASH"),
        ({"outcome": "TIMEOUT"}, [{"kind": "FAILSAFE", "reason": "offboard_loss", "action": "POSCTL", "t_s": 9.0}],
         "FAILSAFE"),
        ({"outcome": "ABORTED", "companion_outcome": "ABORTED"}, [], "SAFE-HOLD"),
        ({"outcome": "HUNG", "sim_time_s": 0.5, "ended_by": "sitl_exit"}, [], "HUNG"),
        ({"outcome": "ERROR", "refused": True, "refused_key": "[sensors] gps_jamming_s: unknown key"}, [],
         "REFUSED"),
        ({"outcome": "ERROR", "error": "Traceback...\nOSError: boom"}, [], "ERROR"),
    ],
)  # fmt: skip
def test_a_rows_outcome_comes_from_the_summary_and_the_events(summary, events, outcome):
    assert classify(summary, events)[0] == outcome


def test_a_refused_row_names_its_key():
    _, detail = classify({"outcome": "ERROR", "refused": True,
                          "refused_key": "[sensors] gps_jamming_s: unknown key"}, [])  # fmt: skip
    assert detail == "[sensors] gps_jamming_s: unknown key"


def test_the_table_prints_one_line_per_row():
    text = format_faults([FaultResult("loss-5", "LANDED", 0.0191, 31.04, ""),
                          FaultResult("kill-0.3m", "CRASH", None, 127.8, "ground contact")])  # fmt: skip
    lines = text.splitlines()
    assert lines[0].split() == ["scenario", "outcome", "pad", "dist", "m", "worst", "tilt", "deg", "detail"]
    assert lines[1].split() == ["loss-5", "LANDED", "0.019", "31.0"]
    assert lines[2].split()[:4] == ["kill-0.3m", "CRASH", "-", "127.8"]


def test_every_rows_overlay_is_a_mission_the_sitl_and_the_companion_accept(tmp_path):
    import tomli_w

    from missions.__main__ import _resolve_mission
    from missions.campaign import flown_mission
    from missions.runner import validate_mission

    for spec in fault_specs(_resolve_mission("paper")):
        path = tmp_path / f"{spec.scenario}.toml"
        path.write_text(tomli_w.dumps(flown_mission(spec)))
        validate_mission(path)  # raises MissionFileError naming the key of a refused overlay


def test_the_sensor_rows_set_the_sensor_fault_keys():
    from missionfile import Mission
    from missions.__main__ import _resolve_mission
    from missions.campaign import flown_mission
    from sitl.config import load_physics

    specs = {s.scenario: s for s in fault_specs(_resolve_mission("paper"))}
    dropout = load_physics(Mission("gps-dropout-5s", flown_mission(specs["gps-dropout-5s"]))).sensors
    assert dropout.gps_outages_s == dropout.platform_gps_outages_s == ((8.0, 13.0),)  # 5 s
    glitch = load_physics(Mission("range-glitch", flown_mission(specs["range-glitch"]))).sensors
    assert glitch.range_glitch_probability == 0.05


def test_a_restart_without_a_kill_is_refused():
    with pytest.raises(ValueError, match="restart_companion_after_s needs kill_companion_below_m"):
        FaultHooks(restart_companion_after_s=1.0)
