"""The loop-delay governor in a whole mission (docs/GAINS.md "The loop delay in flight"): SITL and
companion as two processes on loopback UDP, in lockstep; the SITL's link steps from no latency to
100 ms one-way at 9 s, in SEARCH, after the start-up schedule was made for a direct link."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from missions.runner import RunOptions, run
from missions.score import score_run

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "missions" / "paper.toml"
STEP = "latency_steps = [[9.0, 0.1]]"

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


def overlay(tmp: Path, name: str, governor: bool) -> Path:
    text = PAPER.read_text()
    text, n = re.subn(r"(?m)^\[link\][^\n]*\n", f"[link]\n{STEP}\n", text, count=1)
    assert n == 1
    if not governor:
        text += "\n[companion.loop_delay]\nenabled = false\n"
    path = tmp / f"{name}.toml"
    path.write_text(text)
    return path


def fly(mission: Path, out: Path) -> dict:
    result = run(RunOptions(mission=mission, out=out, progress=False))
    assert (out / "truth.csv").exists(), f"sitl rc {result.sitl_rc}: {(out / 'sitl.log').read_text()[-2000:]}"
    return score_run(out, result.wall_s)


def test_a_latency_step_in_flight_lands_with_the_governor_and_crashes_without(tmp_path: Path) -> None:
    on = fly(overlay(tmp_path, "on", governor=True), tmp_path / "on")
    log = (tmp_path / "on" / "companion.log").read_text()
    assert "gains for link latency 0.000 s" in log, "the start-up schedule saw a direct link"
    ups = re.findall(r"gains rescheduled for ([0-9.]+) s", log)
    assert ups and 0.085 <= float(ups[-1]) <= 0.115, ups  # (G7)/(G8): within the band of 100 ms
    assert on["outcome"] == "LANDED" and on["pad_distance_m"] <= 0.15, on
    assert on["max_tilt_deg"] < 20.0, on

    off = fly(overlay(tmp_path, "off", governor=False), tmp_path / "off")
    assert "loop delay" not in (tmp_path / "off" / "companion.log").read_text()
    # scheduled for a direct link, the attitude loop has 5 deg of phase margin at 100 ms (G1)/(G2)
    assert off["outcome"] == "CRASHED" and off["max_tilt_deg"] > 45.0, off
