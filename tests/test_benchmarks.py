"""Every benchmark runs to its end on a tiny workload and prints its figures.

Benchmarks are not timed here (their figures are read by people, docs/RESULTS.md); this only
keeps them runnable: a benchmark is a script no other test imports, so a broken name in one
(a shadowed ``p99``, session 8) would otherwise wait for the next person who measures.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: (script, arguments that make it small, a phrase its output must hold)
QUICK = [
    ("bench_physics.py", ["300"], "p99"),
    ("bench_netem.py", [], "p99 us"),
    ("bench_signing.py", ["--frames", "300", "--repeats", "1"], "p99"),
    ("bench_flight.py", ["--steps", "200", "--repeats", "1"], "p99"),
    ("bench_vision.py", ["--frames", "6"], "p99"),
    ("bench_opencv_threads.py", ["--reps", "1", "--frames", "6"], "p99"),
]
#: the ones that fly missions or run a SITL (processes on loopback). All of these tests start
#: processes, so tests/conftest.py puts the whole file in the slow lane.
FLYING = [
    ("bench_mission.py", ["--runs", "1", "--camera-only"], "CPU-s per sim-s"),
    ("bench_budget.py", ["--reps", "1", "--flights", "1"], "library floor"),
    ("bench_sitl.py", ["--runs", "1", "--sim-s", "6"], "p99"),  # its client climbs from 1.5 s
]


def run_benchmark(script: str, args: list[str], phrase: str, timeout_s: float) -> None:
    """Run one benchmark in a session of its own; whatever it started is stopped with it (by its
    process group, whose id is its PID), also when it overruns ``timeout_s``."""
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "benchmarks" / script), *args],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        out, err = proc.communicate(timeout=timeout_s)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    said = out + err
    assert proc.returncode == 0, f"{script} {' '.join(args)} exited {proc.returncode}:\n{said[-3000:]}"
    assert phrase in out, f"{script} printed no {phrase!r}:\n{said[-3000:]}"


@pytest.mark.parametrize(("script", "args", "phrase"), QUICK, ids=[q[0] for q in QUICK])
def test_a_quick_benchmark_runs(script, args, phrase):
    run_benchmark(script, args, phrase, timeout_s=120)


@pytest.mark.parametrize(("script", "args", "phrase"), FLYING, ids=[f[0] for f in FLYING])
def test_a_flying_benchmark_runs(script, args, phrase):
    run_benchmark(script, args, phrase, timeout_s=280)  # inside pytest's 300 s


def test_every_benchmark_is_listed():
    listed = {s for s, _, _ in QUICK + FLYING}
    scripts = {p.name for p in (ROOT / "benchmarks").glob("bench_*.py")}
    assert scripts - listed == {"bench_campaign.py"}, (
        "a new benchmark: list it here (campaigns: tests/missions)"
    )
