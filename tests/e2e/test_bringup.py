"""Acceptance of issue 8.5: the bring-up flight on a new vehicle, without a platform in reach.

``[companion] mode = "bringup"`` (``python -m companion --bringup``): arm, take off, hold in
OFFBOARD for ``bringup_hold_s``, land back with AUTO.LAND, on the px4-sih airframe with its rate
loop, in lockstep. The platform is parked 30 m away, so nothing of it can help.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from missionfile import load
from missions.conditions import overlay
from missions.runner import RunOptions, run
from missions.score import read_events, read_table
from sitl.config import SIH_AIRFRAME
from tests.e2e.test_px4_acceptance import ENTRY_TILT_MAX_DEG, HOVER_RMS_MAX_DEG, entry_tilt_deg, tilt_deg

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

ROOT = Path(__file__).resolve().parents[2]
HOLD_S = 8.0


@pytest.fixture(scope="module")
def bringup(tmp_path_factory):
    out = tmp_path_factory.mktemp("bringup") / "run"
    vehicle = {k: (list(v) if isinstance(v, tuple) else v) for k, v in SIH_AIRFRAME.items()}
    doc = overlay(load(ROOT / "missions" / "paper.toml").doc, {
        "mission": {"name": "bringup", "duration_s": 40.0},
        "vehicle": {"airframe": "px4-sih", **vehicle},
        "autopilot": {"rate_controller": "px4"},
        "disturbances": {"kind": "off"},
        "platform": {"trajectory": "line", "speed_m_s": 0.0, "start_ned_m": [30.0, 0.0, 0.0]},
        "companion": {"mode": "bringup", "sequencer": {"bringup_hold_s": HOLD_S}},
    })  # fmt: skip
    mission = out.parent / "bringup.toml"
    mission.write_text(tomli_w.dumps(doc))
    run(RunOptions(mission=mission, out=out, progress=False))
    return out


def test_it_takes_off_holds_in_offboard_for_the_set_time_and_lands_back_where_it_took_off(bringup):
    events = read_events(bringup / "events.jsonl")
    assert not [e for e in events if e["kind"] == "CRASH"]
    modes = [(e["t_s"], e["mode"]) for e in events if e["kind"] == "MODE"]
    names = [m for _, m in modes]
    assert "OFFBOARD" in names and names[names.index("OFFBOARD") + 1] == "AUTO.LAND"
    t_off = next(t for t, m in modes if m == "OFFBOARD")
    t_land = next(t for t, m in modes if m == "AUTO.LAND")
    assert HOLD_S <= t_land - t_off <= HOLD_S + 2.0  # the hold counts from the heartbeat showing OFFBOARD
    lift = next(e for e in events if e["kind"] == "LIFTOFF")
    down = [e for e in events if e["kind"] == "TOUCHDOWN" and e["t_s"] > t_land]
    assert down and down[0]["surface"] == "ground"
    assert math.dist(lift["p_surface_m"], down[0]["p_surface_m"]) < 1.0, "landed back where it took off"
    assert any(e["kind"] == "DISARMED" for e in events)
    log = (bringup / "companion.log").read_text()
    assert "sequence ended: LANDED" in log


def test_the_hold_is_gentle_at_entry_and_steady_after(bringup):
    assert entry_tilt_deg(bringup) <= ENTRY_TILT_MAX_DEG
    truth, events = read_table(bringup / "truth.csv"), read_events(bringup / "events.jsonl")
    modes = [(e["t_s"], e["mode"]) for e in events if e["kind"] == "MODE"]
    t_off = next(t for t, m in modes if m == "OFFBOARD")
    t_land = next(t for t, m in modes if m == "AUTO.LAND")
    t = truth["t_s"]
    hold = (t > t_off + 3.0) & (t < t_land)
    tilt = tilt_deg(truth)[hold]
    rms = float(np.sqrt(np.mean(np.radians(tilt) ** 2)))
    assert math.degrees(rms) <= HOVER_RMS_MAX_DEG
    z = truth["p_d_m"][hold]
    assert z.max() - z.min() < 0.5, "holds its height"
