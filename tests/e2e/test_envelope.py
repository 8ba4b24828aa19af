"""Acceptance for the envelope missions (issue 10.5): whole missions in lockstep, three seeds each.

Each lands within 0.15 m of the pad centre, touching down with |v_z| <= 0.5 m/s, |v_h| <= 0.3 m/s
relative to the deck and a tilt <= 35 deg, with the fixed camera; and reports the time from
OFFBOARD to the first vision fix. The seeds change the sensor noise, not the trajectories. The
same holds with the camera on the 2-axis gimbal (``turn-10ms-gimbal``, docs/GIMBAL.md), the
companion having learnt the mount from the wire.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]

LANDING = ["accel-12ms", "chase-10ms", "figure8-6ms", "turn-10ms"]


def fly(name: str | Path, seed: int, out: Path) -> dict:
    mission_path = name if isinstance(name, Path) else MISSIONS / f"{name}.toml"
    proc = subprocess.run(
        [sys.executable, "-m", "missions", "run", str(mission_path), "--seed", str(seed), "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=560,
    )  # fmt: skip
    path = out / "summary.json"
    assert path.exists(), f"no summary.json; missions said:\n{proc.stderr[-4000:]}"
    return json.loads(path.read_text())


def assert_landed_on_the_pad(s: dict) -> None:
    assert s["outcome"] == "LANDED", (s["outcome"], s["crash_reason"])
    assert s["pad_distance_m"] <= 0.15
    assert abs(s["touchdown_v_z_m_s"]) <= 0.5
    assert s["touchdown_v_h_m_s"] <= 0.3
    assert s["touchdown_tilt_deg"] is None or s["touchdown_tilt_deg"] <= 35.0
    assert s["t_offboard_to_first_fix_s"] is not None and s["t_offboard_to_first_fix_s"] > 0.0


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("mission", LANDING)
def test_the_envelope_missions_land_on_the_pad(mission, seed, tmp_path):
    assert_landed_on_the_pad(fly(mission, seed, tmp_path / "run"))


GIMBAL_LANDING = ["turn-10ms-gimbal"]


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("mission", GIMBAL_LANDING)
def test_the_gimbal_missions_land_on_the_pad(mission, seed, tmp_path):
    out = tmp_path / "run"
    assert_landed_on_the_pad(fly(mission, seed, out))
    assert "camera on the gimbal 1/154" in (out / "companion.log").read_text()


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("mission", [m for m in LANDING if m != "turn-10ms"])  # that one is bundled
def test_the_envelope_missions_land_with_the_camera_on_the_gimbal(mission, seed, tmp_path):
    """The other decks with ``[camera] mount = "gimbal"`` written into the mission."""
    path = tmp_path / f"{mission}-gimbal.toml"
    path.write_text((MISSIONS / f"{mission}.toml").read_text() + '\n[camera]\nmount = "gimbal"\n')
    out = tmp_path / "run"
    assert_landed_on_the_pad(fly(path, seed, out))
    assert "camera on the gimbal 1/154" in (out / "companion.log").read_text()
