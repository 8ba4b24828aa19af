"""The mutation check in CI: the planted faults of scripts/mutation_check.py must each fail the suite.

A refactor that moves the code a fault is planted in makes the script say NOT PLANTED (it did when
``dt`` became ``dt_s`` in sitl/dynamics.py): then the script is updated with the code, not skipped.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = [pytest.mark.slow, pytest.mark.timeout(1500)]


def test_every_planted_fault_is_killed_by_the_tests():
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "mutation_check.py")],
        cwd=ROOT, capture_output=True, text=True, timeout=1400,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr[-2000:]
    assert proc.stdout.count("KILLED") == 5, proc.stdout  # faults a-e
