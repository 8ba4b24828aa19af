"""Whole missions over an impaired link (issues 8.2, 8.4, 9.2): SITL and companion as two
processes on loopback UDP, in lockstep, the impairment applied by the SITL in sim time."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from missions.runner import RunOptions, run
from missions.score import score_run

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "missions" / "paper.toml"

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


def overlay(tmp: Path, name: str, link: str = "", duration_s: float | None = None) -> Path:
    """The paper mission with ``link`` lines added to its [link] table."""
    text = PAPER.read_text()
    text, n = re.subn(r"(?m)^\[link\][^\n]*\n", f"[link]\n{link}\n", text, count=1)
    assert n == 1
    if duration_s is not None:
        text, n = re.subn(r"(?m)^duration_s = [0-9.]+", f"duration_s = {duration_s}", text, count=1)
        assert n == 1
    path = tmp / f"{name}.toml"
    path.write_text(text)
    return path


def fly(mission: Path, out: Path, **kw) -> tuple[dict, str]:
    result = run(RunOptions(mission=mission, out=out, progress=False, **kw))
    assert (out / "truth.csv").exists(), f"sitl rc {result.sitl_rc}: {(out / 'sitl.log').read_text()[-2000:]}"
    return score_run(out, result.wall_s), (out / "truth.csv").read_text()


def test_one_percent_loss_lands_and_the_same_seed_flies_the_same_flight(tmp_path: Path) -> None:
    mission = overlay(tmp_path, "loss1", "loss_probability = 0.01")
    s1, truth1 = fly(mission, tmp_path / "a")
    _s2, truth2 = fly(mission, tmp_path / "b")
    assert s1["outcome"] == "LANDED" and s1["pad_distance_m"] <= 0.15, s1
    assert truth1 == truth2, "lockstep with loss is byte-reproducible"
    stop = json.loads((tmp_path / "a" / "events.jsonl").read_text().splitlines()[-1])
    assert stop["netem"]["offboard_out"]["lost"] > 0 and stop["netem"]["offboard_in"]["lost"] > 0
    assert s1["late_ticks"] == 0 and s1["max_lateness_s"] == 0.0, "lockstep is never late"


def test_fifty_ms_of_latency_is_reproducible(tmp_path: Path) -> None:
    mission = overlay(tmp_path, "lat50", "latency_s = 0.05", duration_s=12.0)
    s1, truth1 = fly(mission, tmp_path / "a")
    s2, truth2 = fly(mission, tmp_path / "b")
    rows1, rows2 = truth1.splitlines(), truth2.splitlines()
    # a crash ends a run a little wall time after it: the shorter log is the longer one's beginning
    n = min(len(rows1), len(rows2))
    assert n > 500 and rows1[:n] == rows2[:n]
    assert s1["outcome"] == s2["outcome"]


def test_the_platform_on_its_own_connection_lands_like_the_shared_link(tmp_path: Path) -> None:
    s, _ = fly(PAPER, tmp_path / "own", platform_link=True)
    assert s["outcome"] == "LANDED" and s["pad_distance_m"] <= 0.15, s
    stop = json.loads((tmp_path / "own" / "events.jsonl").read_text().splitlines()[-1])
    assert stop["links"]["platform"]["frames_out"] > 0


@pytest.mark.timeout(2400)  # two 62 s flights, one beside a busy loop, on a shared machine
def test_a_long_lockstep_run_over_a_jittery_duplicating_reordering_lossy_link_is_exactly_reproducible(
    tmp_path: Path,
) -> None:
    """62 s of sim over jitter + duplication + reordering + loss, the platform on its own link,
    the second run beside a busy loop: truth, controller and events identical to the byte. (Before
    the tick barrier, docs/CONTRACTS.md "Lockstep", two such runs parted at about 10 s: the
    companion read the platform's datagrams of ticks the SITL had run on to meanwhile.)"""
    link = (
        "latency_s = 0.05\njitter_s = 0.01\nloss_probability = 0.05\n"
        "duplicate_probability = 0.02\nreorder_probability = 0.02"
    )
    mission = overlay(tmp_path, "jdrl", link, duration_s=62.0)
    text, n = re.subn(r"(?m)^auth_schedule = .*$", "auth_schedule = [[0.0, 0]]", mission.read_text(), count=1)
    assert n == 1  # never authorised: the vehicle orbits for the whole run
    mission.write_text(text)
    _s1, truth1 = fly(mission, tmp_path / "a", platform_link=True)
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        _s2, truth2 = fly(mission, tmp_path / "b", platform_link=True)
    finally:
        hog.kill()
        hog.wait(timeout=10)
    rows = truth1.splitlines()
    assert len(rows) > 6000 and float(rows[-1].split(",")[0]) >= 61.9, "every tick to duration_s"
    assert ",OFFBOARD," in truth1
    assert truth1 == truth2
    assert (tmp_path / "a" / "controller.csv").read_bytes() == (
        tmp_path / "b" / "controller.csv"
    ).read_bytes()
    events = [(tmp_path / d / "events.jsonl").read_text().splitlines() for d in "ab"]
    assert events[0][:-1] == events[1][:-1], "the events but STOP (its counters count wall-clock resends)"
    netem = json.loads(events[0][-1])["netem"]
    for path in ("offboard_out", "offboard_in", "platform_out"):
        assert netem[path]["lost"] > 0 and netem[path]["duplicated"] > 0, netem
