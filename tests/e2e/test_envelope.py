"""Acceptance for the envelope missions (issue 10.5): whole missions in lockstep, three seeds each.

Each lands within 0.15 m of the pad centre, touching down with |v_z| <= 0.5 m/s, |v_h| <= 0.3 m/s
relative to the deck and a tilt <= 35 deg, with the fixed camera; and reports the time from
OFFBOARD to the first vision fix. The seeds change the sensor noise, not the trajectories. The
same holds with the camera on the 2-axis gimbal (``turn-10ms-gimbal``, and the other decks with
``[camera] mount = "gimbal"`` overlaid; docs/GIMBAL.md), the companion having learnt the mount
from the wire.

The flights are independent processes (SITL + companion each), so the whole matrix flies once in
the campaign's own process pool (missions/campaign.py ``run_campaign``: one worker per core, each
flight on its own UDP port block), and the tests below read the finished run folders.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from missions.campaign import FlightSpec, mission_ref, run_campaign

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"

pytestmark = [pytest.mark.slow, pytest.mark.timeout(3600)]

LANDING = ["accel-12ms", "chase-10ms", "figure8-6ms", "turn-10ms"]
GIMBAL_LANDING = ["turn-10ms-gimbal"]
#: the other decks flown with the gimbal written into the mission (turn-10ms has its own file)
GIMBAL_OVERLAID = [m for m in LANDING if m != "turn-10ms"]
SEEDS = (1, 2, 3)
GIMBAL = {"camera": {"mount": "gimbal"}}


@pytest.fixture(scope="module")
def flights(tmp_path_factory) -> dict[tuple[str, str, int], tuple[dict, Path]]:
    """(mission, "fixed" | "gimbal", seed) -> (summary, run folder), flown in parallel once."""
    out = tmp_path_factory.mktemp("envelope")
    cases = [(m, "fixed", {}) for m in LANDING]
    cases += [(m, "gimbal", {}) for m in GIMBAL_LANDING]
    cases += [(m, "gimbal", GIMBAL) for m in GIMBAL_OVERLAID]
    specs, index = [], {}
    for name, mount, patch in cases:
        ref = mission_ref(MISSIONS / f"{name}.toml")
        for seed in SEEDS:
            spec = FlightSpec(
                mission=ref.name, mission_source=ref.source, mission_text=ref.text,
                controller=ref.default_controller, seed=seed, patch=patch, scenario=mount,
            )  # fmt: skip
            specs.append(spec)
            index[spec.key] = (name, mount, seed)
    result = run_campaign(specs, out, progress=False, figures=False)
    by_key = {f"{s['mission']}-{s['scenario']}-{s['controller']}-s{s['seed']}": s for s in result.summaries}
    return {index[k]: (s, out / "flights" / k) for k, s in by_key.items()}


def assert_landed_on_the_pad(s: dict) -> None:
    assert s["outcome"] == "LANDED", (s["outcome"], s.get("crash_reason"))
    assert s["pad_distance_m"] <= 0.15
    assert abs(s["touchdown_v_z_m_s"]) <= 0.5
    assert s["touchdown_v_h_m_s"] <= 0.3
    assert s["touchdown_tilt_deg"] is None or s["touchdown_tilt_deg"] <= 35.0
    assert s["t_offboard_to_first_fix_s"] is not None and s["t_offboard_to_first_fix_s"] > 0.0


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("mission", LANDING)
def test_the_envelope_missions_land_on_the_pad(flights, mission, seed):
    s, _ = flights[(mission, "fixed", seed)]
    assert_landed_on_the_pad(s)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("mission", GIMBAL_LANDING + GIMBAL_OVERLAID)
def test_the_envelope_missions_land_with_the_camera_on_the_gimbal(flights, mission, seed):
    s, run = flights[(mission, "gimbal", seed)]
    assert_landed_on_the_pad(s)
    assert "camera on the gimbal 1/154" in (run / "companion.log").read_text()
