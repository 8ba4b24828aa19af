"""The fault matrix: its rows, and how a row's outcome is read from the SITL's truth."""

from __future__ import annotations

import pytest

from missions.faults import ROWS, FaultResult, classify, fault_specs, format_faults
from missions.runner import FaultHooks

ISSUE_ROWS = (
    "cpu-hog", "loss-0", "loss-5", "loss-10", "loss-30", "latency-20ms", "latency-50ms", "latency-100ms",
    "dup-reorder-5", "kill-1.5m", "kill-0.6m", "kill-0.3m", "kill-restart", "camera-drop-50", "camera-drop-95",
    "camera-latency-0.3s", "gps-sigma-0.5m", "gps-dropout-5s", "range-glitch", "rogue-disarm",
    "rogue-disarm-signed", "rogue-disarm-no-signing",
)  # fmt: skip
#: issue 9's acceptance: these rows must land; every other row must end safe (no CRASH)
MUST_LAND = ("loss-0", "loss-5", "loss-10", "latency-20ms", "latency-50ms", "camera-drop-50", "gps-sigma-0.5m",
             "kill-restart")  # fmt: skip


def test_the_matrix_has_every_row_of_the_issue_once():
    assert tuple(r.name for r in ROWS) == ISSUE_ROWS


def test_each_row_expects_what_the_acceptance_asks_and_only_the_unsigned_rogue_may_crash():
    for r in ROWS:
        if r.name in MUST_LAND:
            assert r.expect == ("LANDED",), r.name
        elif r.name == "rogue-disarm-no-signing":
            assert r.expect == ("CRASH",) and not r.signed and "link" not in r.patch
        else:
            assert set(r.expect) == {"LANDED", "SAFE-HOLD", "FAILSAFE"}, r.name


def test_the_rogue_rows_fly_signed_unless_the_row_shows_the_unsigned_link():
    rows = {r.name: r for r in ROWS}
    assert rows["rogue-disarm"].signed  # the runner's default: a fresh key per run
    assert "signing_key_hex" in rows["rogue-disarm-signed"].patch["link"]
    assert all(r.hooks.rogue_disarm_at_s == 10.0 for n, r in rows.items() if n.startswith("rogue"))


def test_rows_that_need_the_wall_clock_fly_in_real_time():
    for r in ROWS:
        # a CPU hog, a killed companion, a disarm obeyed (the companion stops, the vehicle falls on)
        obeyed_disarm = r.hooks.rogue_disarm_at_s is not None and not (r.signed or "link" in r.patch)
        needs_wall_clock = (
            bool(r.hooks.cpu_hogs) or r.hooks.kill_companion_below_m is not None or obeyed_disarm
        )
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


def test_the_table_prints_one_line_per_row_with_its_verdict():
    text = format_faults([FaultResult("loss-5", "LANDED", 0.0191, 31.04, "", ("LANDED",)),
                          FaultResult("kill-0.3m", "CRASH", None, 127.8, "ground contact",
                                      ("LANDED", "SAFE-HOLD", "FAILSAFE"))])  # fmt: skip
    lines = text.splitlines()
    assert lines[0].split() == ["scenario", "outcome", "expected", "verdict", "pad", "dist", "m", "worst", "tilt",
                                "deg", "detail"]  # fmt: skip
    assert lines[1].split() == ["loss-5", "LANDED", "LANDED", "ok", "0.019", "31.0"]
    assert lines[2].split()[:6] == ["kill-0.3m", "CRASH", "LANDED/SAFE-HOLD/FAILSAFE", "MISS", "-", "127.8"]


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
