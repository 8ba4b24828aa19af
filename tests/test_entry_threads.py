"""Both processes' entry points make numpy's BLAS serial before numpy loads (docs/RESULTS.md, "Speed").

Each case starts a fresh interpreter (a real subprocess, bounded by a timeout) that imports the
entry point as ``python -m`` would and then numpy, and reports the variable and the number of
threads the process has: OpenBLAS starts one worker per extra core at load unless told to stay
serial, so on a machine with more than one core the count tells whether the setting took.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBE = (
    "import {entry}, os, numpy; "
    "print(os.environ.get('OPENBLAS_NUM_THREADS'), len(os.listdir('/proc/self/task')))"
)


#: what else caps BLAS threads: Dask's in-process nanny (the campaign tests' LocalCluster) sets
#: OMP_NUM_THREADS = MKL_NUM_THREADS = 1 in the test process ("distributed.nanny.pre-spawn-environ"),
#: and OpenBLAS honours OMP_NUM_THREADS, so the probes start from an environment without them
THREAD_CAPS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "GOTO_NUM_THREADS")


def _probe(entry: str, **env: str) -> tuple[str, int]:
    base = {k: v for k, v in os.environ.items() if k not in THREAD_CAPS}
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(entry=entry)],
        cwd=ROOT,
        env={**base, "PYTHONPATH": str(ROOT), **env},
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    ).stdout.split()
    return out[0], int(out[1])


@pytest.mark.parametrize("entry", ["sitl.__main__", "companion.__main__"])
def test_entry_point_makes_blas_serial_before_numpy_loads(entry: str) -> None:
    value, threads = _probe(entry)
    assert value == "1"
    assert threads == 1  # the main thread only: no OpenBLAS workers were started


@pytest.mark.parametrize("entry", ["sitl.__main__", "companion.__main__"])
def test_entry_point_keeps_a_value_the_caller_set(entry: str) -> None:
    value, _ = _probe(entry, OPENBLAS_NUM_THREADS="2")
    assert value == "2"


def test_without_the_entry_point_openblas_would_start_workers() -> None:
    """The probe can fail: numpy alone, on a machine with more than one core, starts workers."""
    if (os.cpu_count() or 1) < 2:
        pytest.skip("one core: OpenBLAS starts no workers either way")
    _, threads = _probe("sys")
    assert threads > 1
