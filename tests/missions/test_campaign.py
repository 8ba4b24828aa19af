"""Campaigns: the same flights on a Dask cluster and in the local pool, resume, timeouts, Ctrl-C.

The flights are real (SITL + companion over loopback UDP, lockstep) but short: a 5 s mission,
so every run ends as a TIMEOUT in the air with the conditions drawn from its ``[campaign]``.
The tables of a resume with a subset of a folder's missions are checked on folders built from
summaries (no flight flown).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from missions.campaign import (
    DETERMINISTIC_KEYS,
    CampaignExistsError,
    flight_specs,
    mission_ref,
    run_campaign,
)
from missions.ports import BLOCK_SIZE, FIRST_PORT, port_block

SHORT = """
[mission]
name = "short"
seed = 1
duration_s = 5.0

[campaign]
wind_speed_m_s = { uniform = [0.0, 4.0] }
wind_from_deg = { uniform = [0.0, 360.0] }
disturbance_torque_n_m = { normal = [0.1, 0.05], min = 0.0 }
"""


@pytest.fixture
def short_mission(tmp_path) -> Path:
    p = tmp_path / "short.toml"
    p.write_text(SHORT)
    return p


def _deterministic(s: dict) -> dict:
    return {k: s.get(k) for k in DETERMINISTIC_KEYS}


@pytest.mark.slow
def test_a_dask_cluster_and_the_local_pool_fly_identical_flights(short_mission, tmp_path):
    from distributed import LocalCluster

    specs = flight_specs([mission_ref(short_mission)], ["paper"], [1, 2])
    local = run_campaign(specs, tmp_path / "local", workers=2, progress=False, figures=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:  # fmt: skip
        dask = run_campaign(specs, tmp_path / "dask", scheduler=cluster, progress=False, figures=False)
    assert [s["seed"] for s in local.summaries] == [1, 2] == [s["seed"] for s in dask.summaries]
    for a, b in zip(local.summaries, dask.summaries):
        assert a["sim_time_s"] >= 4.9, "each flight flew its whole duration"
        assert a["ended_by"] == b["ended_by"] == "duration"
        assert a["cpu_time_s"] > 0.5 and b["cpu_time_s"] > 0.5, "the SITL's and companion's CPU, from wait4"
        assert _deterministic(a) == _deterministic(b)
    # the drawn conditions are in each summary and in the table, and differ between seeds
    assert local.summaries[0]["conditions"] != local.summaries[1]["conditions"]
    with open(tmp_path / "dask" / "campaign.csv") as f:
        rows = list(csv.DictReader(f))
    assert [float(r["wind_speed_m_s"]) for r in rows] == [
        s["conditions"]["wind_speed_m_s"] for s in dask.summaries
    ]
    # the flown mission has the drawn wind in it: the run folder came back whole from the worker
    flown = (tmp_path / "dask" / "flights" / "short-paper-s1" / "mission.toml").read_text()
    assert "wind_ned_m_s" in flown and "[campaign]" not in flown
    for name in ("truth.csv", "events.jsonl", "flight.tlog", "companion.log", "summary.json"):
        assert (tmp_path / "dask" / "flights" / "short-paper-s1" / name).exists()
    agg = json.loads((tmp_path / "local" / "campaign.json").read_text())
    assert agg["groups"]["short:paper"]["flights"] == 2
    assert agg["groups"]["short:paper"]["outcomes"] == {"TIMEOUT": 2}


@pytest.mark.slow
def test_resume_skips_finished_flights_and_an_existing_campaign_is_not_overwritten(short_mission, tmp_path):
    out = tmp_path / "c"
    ref = mission_ref(short_mission)
    first = run_campaign(flight_specs([ref], ["paper"], [1]), out, workers=1, progress=False, figures=False)
    assert first.flown == 1
    more = flight_specs([ref], ["paper"], [1, 2])
    with pytest.raises(CampaignExistsError, match="--resume"):
        run_campaign(more, out, workers=1, progress=False, figures=False)
    second = run_campaign(more, out, workers=1, resume=True, progress=False, figures=False)
    assert second.flown == 1, "only seed 2 was flown again"
    assert second.summaries[0] == first.summaries[0]
    with open(out / "campaign.csv") as f:
        assert [r["seed"] for r in csv.DictReader(f)] == ["1", "2"]


@pytest.mark.slow
def test_a_flight_that_overruns_its_wall_clock_is_recorded_as_hung_with_its_logs(tmp_path):
    slow = tmp_path / "long.toml"
    # never authorised, so it cannot end by landing: 120 s of flight is >= 24 s of wall time in lockstep
    slow.write_text(
        '[mission]\nname = "long"\nduration_s = 120.0\n\n[platform]\nauth_schedule = [[0.0, 0]]\n'
    )
    specs = flight_specs([mission_ref(slow)], ["paper"], [1], wall_timeout_s=15.0)
    r = run_campaign(specs, tmp_path / "c", workers=1, progress=False, figures=False)
    s = r.summaries[0]
    assert s["outcome"] == "HUNG" and s["ended_by"] == "wall_timeout" and not s["passed"]
    assert s["sim_time_s"] < 120.0
    folder = tmp_path / "c" / "flights" / "long-paper-s1"
    assert (folder / "companion.log").read_text() and (folder / "truth.csv").exists()
    with open(tmp_path / "c" / "campaign.csv") as f:
        assert next(csv.DictReader(f))["outcome"] == "HUNG"


def _pids_of_running_flights(work: Path) -> dict[str, int]:
    pids = {}
    for p in work.glob("*/pids.json"):
        with contextlib.suppress(OSError, ValueError):
            pids.update({f"{p.parent.name}/{k}": v for k, v in json.loads(p.read_text()).items()})
    return pids


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not yet reaped by its parent) is not running
        return Path(f"/proc/{pid}/stat").read_text().split(") ", 1)[1][0] != "Z"
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["ctrl-c", "sigkill"])
def test_a_stopped_campaign_leaves_no_process_behind(sig, tmp_path):
    """Ctrl-C stops every worker and flight child by PID and leaves a valid partial table; if the
    campaign itself is SIGKILLed, each orphaned worker stops its flight's children and exits."""
    long = tmp_path / "long.toml"
    long.write_text('[mission]\nname = "long"\nduration_s = 60.0\n')
    out = tmp_path / "c"
    cmd = [sys.executable, "-m", "missions", "campaign", str(long), "--seeds", "3", "--workers", "2",
           "--out", str(out), "--no-progress"]  # fmt: skip
    # the campaign gets SIGINT's default disposition whatever ours is: a test run started as a
    # background job inherits SIGINT ignored (POSIX), and Python then installs no Ctrl-C handler
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        seen: dict[str, int] = {}
        while time.monotonic() < deadline:
            seen.update(_pids_of_running_flights(out / ".work"))
            if sum(1 for k in seen if k.endswith("/sitl")) >= 2:
                break
            time.sleep(0.2)
        assert sum(1 for k in seen if k.endswith("/sitl")) >= 2, "two flights were running"
        time.sleep(1.0)
        workers = [int(p.stem) for p in (out / ".work" / "workers").glob("*.pid")]
        assert len(workers) == 2
        proc.send_signal(sig)  # to the campaign alone, not its process group
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    if sig == signal.SIGKILL:
        assert proc.returncode == -signal.SIGKILL
    else:
        assert proc.returncode == 130, err
        assert "interrupted" in err
    deadline = time.monotonic() + 20
    while any(_alive(p) for p in [*seen.values(), *workers]) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [k for k, p in seen.items() if _alive(p)], "a flight process outlived the campaign"
    assert not [p for p in workers if _alive(p)], "a worker outlived the campaign"
    if sig == signal.SIGKILL:
        return
    with open(out / "campaign.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0][:4] == ["mission", "scenario", "controller", "seed"], (
        "the header, even with no flight done"
    )
    assert all(len(r) == len(rows[0]) for r in rows)


def test_port_blocks_never_overlap_and_are_held_across_processes():
    with port_block() as a, port_block() as b:
        assert a.index != b.index
        assert set(a.ports).isdisjoint(b.ports)
        assert a.first == FIRST_PORT + BLOCK_SIZE * a.index and len(a.ports) == BLOCK_SIZE
        assert max(a.ports) < 32768, "below the kernel's ephemeral range"
        # another process asked for a block starting at a's is given a different one
        code = (
            f"from missions.ports import port_block\nwith port_block(start={a.index}) as c: print(c.index)\n"
        )
        other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
        assert other.returncode == 0, other.stderr
        assert int(other.stdout) not in (a.index, b.index)
    # released when the holder leaves: the same start now gets the block back
    with port_block(start=a.index) as again:
        assert again.index == a.index


def test_a_bytecode_cache_lifts_the_no_bytecode_setting_for_the_children_only():
    from missions.runner import child_env

    environ = {"PATH": "/bin", "PYTHONDONTWRITEBYTECODE": "1", "PYTHONPATH": "/src"}
    assert child_env(environ, None) is None, "no cache: the children inherit the runner's environment"
    env = child_env(environ, Path("/tmp/cache"))
    assert env == {"PATH": "/bin", "PYTHONPATH": "/src", "PYTHONPYCACHEPREFIX": "/tmp/cache"}
    assert environ["PYTHONDONTWRITEBYTECODE"] == "1", "the runner's own environment is left alone"


@pytest.mark.slow
def test_the_flights_of_a_pool_workdir_share_one_bytecode_cache(short_mission, tmp_path):
    from missions.campaign import fly_one

    (spec,) = flight_specs([mission_ref(short_mission)], ["paper"], [1])
    work = tmp_path / "work"
    rec = fly_one(spec, str(work))
    assert rec.summary["outcome"] == "TIMEOUT" and rec.summary["sim_time_s"] >= 4.9
    cache = work / "pycache"
    for module in ("companion/core", "companion/homing", "sitl/app", "sitl/dynamics"):
        assert list(cache.glob(f"**/{module}.cpython-*.pyc")), f"{module} was compiled into the cache"
    assert not (work / spec.key).exists(), "the run folder went back in the record, and was removed"


# ------------------------------------------------- resume with a subset of the folder's missions
# These build the campaign folder from summaries (the files fly_one leaves in flights/KEY/), so
# no flight is flown: a resume whose requested flights are all finished flies nothing.
def _mission_file(folder: Path, name: str, campaign: str) -> Path:
    p = folder / f"{name}.toml"
    p.write_text(f'[mission]\nname = "{name}"\nduration_s = 5.0\n\n[campaign]\n{campaign}\n')
    return p


@pytest.fixture
def three_missions(tmp_path) -> list[Path]:
    """Three missions whose ``[campaign]`` tables draw different conditions (different CSV columns)."""
    return [
        _mission_file(tmp_path, "alpha", "wind_speed_m_s = { uniform = [0.0, 4.0] }"),
        _mission_file(tmp_path, "bravo", "disturbance_force_n = { uniform = [0.5, 2.0] }"),
        _mission_file(tmp_path, "charlie", "camera_latency_s = { uniform = [0.0, 0.1] }"),
    ]


def _finish(out: Path, spec, *, passed: bool, pad_m: float) -> dict:
    """The summary.json of a finished flight of ``spec`` in ``out/flights/KEY/``."""
    s = {"mission": spec.mission, "controller": spec.controller, "seed": spec.seed, "scenario": spec.scenario,
         "conditions": dict(spec.conditions), "outcome": "LANDED" if passed else "CRASHED", "passed": passed,
         "ended_by": "landed", "pad_distance_m": pad_m, "touchdown_v_z_m_s": -0.2}  # fmt: skip
    folder = out / "flights" / spec.key
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps(s, indent=2, sort_keys=True) + "\n")
    return s


def _finished_folder(out: Path, missions: list[Path]) -> list:
    """A campaign folder of 2 seeds of each mission, every flight finished; 5 of the 6 passed."""
    specs = flight_specs([mission_ref(m) for m in missions], ["paper"], [1, 2])
    for i, spec in enumerate(specs):
        _finish(out, spec, passed=i != 3, pad_m=0.01 * (i + 1))
    return specs


def _rows(out: Path) -> tuple[list[str], list[dict]]:
    with open(out / "campaign.csv") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


def test_a_resume_of_a_subset_keeps_the_rows_of_the_other_finished_flights(three_missions, tmp_path):
    out = tmp_path / "c"
    specs = _finished_folder(out, three_missions)
    full = run_campaign(specs, out, workers=1, resume=True, progress=False, figures=False)
    assert full.flown == 0
    cols_full, rows_full = _rows(out)

    alpha = [s for s in specs if s.mission == "alpha"]
    sub = run_campaign(alpha, out, workers=1, resume=True, progress=False, figures=False)
    assert sub.flown == 0
    cols, rows = _rows(out)
    # the table is the folder's: the same header (every mission's condition columns) and rows as
    # a resume of the full set writes
    assert cols == cols_full
    assert {"wind_speed_m_s", "disturbance_force_n", "camera_latency_s"} <= set(cols)
    assert rows == rows_full
    assert [r["run_dir"] for r in rows] == [str(Path("flights") / s.key) for s in specs]
    bravo = next(r for r in rows if r["mission"] == "bravo")
    assert bravo["wind_speed_m_s"] == "" and 0.5 <= float(bravo["disturbance_force_n"]) <= 2.0
    # the result's summaries are the requested flights; the kept ones are beside them
    assert [s["mission"] for s in sub.summaries] == ["alpha", "alpha"]
    assert [s["mission"] for s in sub.kept] == ["bravo", "bravo", "charlie", "charlie"]


def test_the_aggregates_of_a_subset_resume_cover_the_folder_and_name_the_kept_flights(
    three_missions, tmp_path
):
    out = tmp_path / "c"
    specs = _finished_folder(out, three_missions)
    alpha = [s for s in specs if s.mission == "alpha"]
    run_campaign(alpha, out, workers=1, resume=True, progress=False, figures=False)
    agg = json.loads((out / "campaign.json").read_text())
    assert agg["flights"] == 6
    assert agg["overall"]["passed"] == 5 and agg["overall"]["success_rate"] == pytest.approx(5 / 6)
    assert set(agg["groups"]) == {"alpha:paper", "bravo:paper", "charlie:paper"}
    assert agg["groups"]["bravo:paper"]["passed"] == 1, "the 4th flight (bravo seed 2) crashed"
    assert agg["provenance"] == {
        "requested": [s.key for s in alpha],
        "flown_now": [],
        "finished_before": [s.key for s in alpha],
        "kept": [s.key for s in specs if s.mission != "alpha"],
        "kept_groups": {"bravo:paper": 2, "charlie:paper": 2},
    }


@pytest.mark.slow  # a pool worker process (the flight is refused before any SITL starts)
def test_a_flight_flown_in_a_subset_resume_joins_the_kept_rows(three_missions, tmp_path):
    """The table rewritten after each flight (what Ctrl-C leaves) holds the kept rows too."""
    out = tmp_path / "c"
    specs = _finished_folder(out, three_missions)
    # a third alpha flight, refused by the runner (a mass it cannot fly): ERROR at once, no SITL
    extra = dataclasses.replace(
        flight_specs([mission_ref(three_missions[0])], ["paper"], [3])[0],
        patch={"vehicle": {"mass_kg": -1.0}},
    )
    r = run_campaign([extra], out, workers=1, resume=True, progress=False, figures=False)
    assert r.flown == 1 and r.summaries[0]["outcome"] == "ERROR"
    _, rows = _rows(out)
    assert [row["run_dir"] for row in rows] == [
        str(Path("flights") / k) for k in [extra.key, *(s.key for s in specs)]
    ]
    agg = json.loads((out / "campaign.json").read_text())
    assert agg["flights"] == 7 and agg["provenance"]["flown_now"] == [extra.key]
    assert len(agg["provenance"]["kept"]) == 6


def test_the_printed_aggregates_say_which_flights_were_kept(three_missions, tmp_path):
    out = tmp_path / "c"
    _finished_folder(out, three_missions)
    p = subprocess.run(
        [sys.executable, "-m", "missions", "campaign", str(three_missions[0]), "--seeds", "2",
         "--controller", "paper", "--out", str(out), "--resume", "--no-progress"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert "bravo:paper" in p.stdout and "charlie:paper" in p.stdout
    assert "0 flown now, 2 finished before, 4 kept from outside the requested set" in p.stdout
