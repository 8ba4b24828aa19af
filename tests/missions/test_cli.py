"""``python -m missions``: bad input is refused with the file, the key and the reason."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from missionfile import MissionFileError, load
from missions.__main__ import _resolve_mission
from missions.scenario import scenario_of

ROOT = Path(__file__).resolve().parents[2]
BUNDLED = sorted((ROOT / "missions").glob("*.toml"))


def missions(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "missions", *args], capture_output=True, text=True, timeout=120
    )


def test_a_missing_mission_is_named_with_the_bundled_ones(tmp_path):
    p = missions("run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "out"))
    assert p.returncode == 2
    assert "nope.toml: mission file not found" in p.stderr and "paper-tv" in p.stderr
    assert not (tmp_path / "out").exists()


def test_bundled_missions_are_found_by_name():
    assert _resolve_mission("line-5ms") == ROOT / "missions" / "line-5ms.toml"


def test_a_bad_mission_key_is_named(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[mission]\nname = "x"\nduraton_s = 3\n')
    p = missions("run", str(bad), "--out", str(tmp_path / "out"))
    assert p.returncode == 2
    assert "bad.toml: [mission] duraton_s: unknown key" in p.stderr


def test_a_bad_key_of_another_package_is_named_before_anything_starts(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\nmass_kg = -1.0\n")
    p = missions("run", str(bad), "--out", str(tmp_path / "out"))
    assert p.returncode == 2
    assert "bad.toml: [vehicle]: mass_kg must be > 0" in p.stderr
    assert not (tmp_path / "out").exists()


def test_report_refuses_a_folder_that_is_not_a_run(tmp_path):
    p = missions("report", str(tmp_path))
    assert p.returncode == 2 and "not a run folder" in p.stderr


@pytest.mark.parametrize("path", BUNDLED, ids=[p.stem for p in BUNDLED])
def test_every_bundled_mission_binds_in_every_package(path):
    """Each package reads its own tables of every bundled mission without complaint."""
    from companion.core import load_companion_config
    from sitl.autopilot_config import load_shell
    from sitl.camera_config import load_camera_config
    from sitl.config import load_physics

    mission = load(path)
    assert scenario_of(mission).name == path.stem
    load_physics(mission)
    load_shell(mission)
    load_camera_config(mission)
    load_companion_config(mission)


def test_an_impossible_expectation_is_refused():
    from missionfile import loads

    with pytest.raises(MissionFileError, match=r"\[mission\]: expect must be"):
        scenario_of(loads('[mission]\nexpect = "SOMETIMES"\n', "m.toml"))


def test_the_runner_sees_a_crash_event_as_the_sitl_appends_it(tmp_path):
    from missions.runner import CrashWatch

    events = tmp_path / "events.jsonl"
    watch = CrashWatch(events)
    assert not watch.crashed(), "no file yet"
    events.write_text('{"t_s":0.0,"kind":"BOOT"}\n{"t_s":3.0,"kind":"CRA')
    assert not watch.crashed(), "a half-written line waits"
    with open(events, "a") as f:
        f.write('SH","reason":"hit the side of the platform"}\n')
    assert watch.crashed()


def test_a_campaign_with_a_bad_campaign_table_is_refused_before_any_flight(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[mission]\nname = "bad"\n[campaign]\nwind_speed_m_s = { uniform = [4.0, 0.0] }\n')
    p = missions("campaign", str(bad), "--seeds", "2", "--out", str(tmp_path / "out"))
    assert p.returncode == 2
    assert "bad.toml: [campaign] wind_speed_m_s.uniform: low must be <= high" in p.stderr
    assert not (tmp_path / "out").exists()
    bad.write_text('[mission]\nname = "bad"\n[campaign]\nwind_gust_m_s = 3.0\n')
    p = missions("campaign", str(bad), "--out", str(tmp_path / "out"))
    assert p.returncode == 2 and "bad.toml: [campaign] wind_gust_m_s: unknown condition" in p.stderr


def test_a_campaign_refuses_an_unknown_controller(tmp_path):
    p = missions("campaign", "paper", "--controller", "paper,pid", "--out", str(tmp_path / "out"))
    assert p.returncode != 0 and "--controller 'pid'" in p.stderr
