"""Campaigns: the same flights on a Dask cluster and in the local pool, resume, timeouts, Ctrl-C.

The flights are real (SITL + companion over loopback UDP, lockstep) but short: a 5 s mission,
so every run ends as a TIMEOUT in the air with the conditions drawn from its ``[campaign]``.
"""

from __future__ import annotations

import contextlib
import csv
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
