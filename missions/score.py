"""Scores of a run folder: the SITL's truth (never the companion's belief) decides the outcome.

``score_run(run_dir)`` reads ``truth.csv``, ``events.jsonl``, ``controller.csv`` and the
run's ``mission.toml`` and returns the dictionary written to ``summary.json``.
"""

from __future__ import annotations

import csv
import dataclasses
import enum
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from missionfile import load
from missions.scenario import scenario_of


class Outcome(enum.Enum):
    LANDED = "LANDED"
    CRASHED = "CRASHED"
    TIMEOUT = "TIMEOUT"
    ABORTED = "ABORTED"


def read_table(path: Path) -> dict[str, np.ndarray]:
    """A CSV with a header row as columns: numeric columns as float arrays, others as str arrays.

    A missing file (a run stopped before it wrote one) is an empty table.
    """
    if not Path(path).exists():
        return {}
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return {}
    header, body = rows[0], [r for r in rows[1:] if len(r) == len(rows[0])]
    cols: dict[str, np.ndarray] = {}
    for i, name in enumerate(header):
        raw = [r[i] for r in body]
        try:
            cols[name] = np.array([float(x) for x in raw])
        except ValueError:
            cols[name] = np.array(raw)
    return cols


def read_events(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    events = []
    for line in path.read_text().splitlines():
        try:
            events.append(json.loads(line))
        except ValueError:
            continue
    return events


def _jsonable(x: Any) -> Any:
    if dataclasses.is_dataclass(x):
        return {f.name: _jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, enum.Enum):
        return x.value
    if isinstance(x, (tuple, list)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _f(x: Any) -> float | None:
    """A finite float for JSON, else None."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _companion_outcome(run_dir: Path) -> str | None:
    log = run_dir / "companion.log"
    if not log.exists():
        return None
    for line in reversed(log.read_text(errors="replace").splitlines()):
        if "sequence ended:" in line:
            return line.split("sequence ended:", 1)[1].split()[0]
    return None


def _chi_grant_before(truth: dict[str, np.ndarray], t_end: float) -> float | None:
    """Time of the last rising edge of chi at or before ``t_end``."""
    t, chi = truth["t_s"], truth["chi"]
    grant = None
    for i in range(1, len(t)):
        if t[i] > t_end:
            break
        if chi[i] >= 0.5 > chi[i - 1]:
            grant = float(t[i])
    return grant


def score_run(run_dir: Path, wall_s: float | None = None) -> dict[str, Any]:
    """Score one run folder; see the module docstring."""
    from companion.core import load_companion_config
    from sitl.config import load_physics

    run_dir = Path(run_dir)
    mission = load(run_dir / "mission.toml")
    scenario = scenario_of(mission)
    physics = load_physics(mission)
    comp_cfg = load_companion_config(mission)
    truth = read_table(run_dir / "truth.csv")
    events = read_events(run_dir / "events.jsonl")
    ctrl = read_table(run_dir / "controller.csv") if (run_dir / "controller.csv").exists() else {}
    weight_n = physics.vehicle.mass_kg * physics.world.gravity_m_s2

    crash = next((e for e in events if e.get("kind") == "CRASH"), None)
    touch = next(
        (e for e in events if e.get("kind") == "TOUCHDOWN" and e.get("surface", "deck") == "deck"), None
    )
    comp_outcome = _companion_outcome(run_dir)
    if crash is not None:  # before a touchdown, or after one (lifted off again, or slid off the deck)
        outcome = Outcome.CRASHED
    elif touch is not None:
        outcome = Outcome.LANDED
    elif comp_outcome in ("ABORTED", "FAILED"):
        outcome = Outcome.ABORTED
    else:
        outcome = Outcome.TIMEOUT

    s: dict[str, Any] = {
        "mission": scenario.name,
        "expected_outcome": scenario.expect,
        "passed": outcome.value == scenario.expect,
        "seed": _seed_of(run_dir, scenario.seed),
        "outcome": outcome.value,
        "companion_outcome": comp_outcome,
        "crash_reason": crash.get("reason") if crash else None,
        "sim_time_s": _f(truth["t_s"][-1]) if len(truth.get("t_s", ())) else 0.0,
        "wall_time_s": _f(wall_s),
        "controller": comp_cfg.flight.controller.value,
    }
    s["real_time_factor"] = _f(s["sim_time_s"] / wall_s) if wall_s else None

    s.update(_touchdown_scores(touch, truth))
    chi_t = _chi_grant_before(truth, touch["t_s"] if touch else math.inf) if truth else None
    s["chi_grant_t_s"] = chi_t
    s["chi_to_touchdown_s"] = _f(touch["t_s"] - chi_t) if (touch and chi_t is not None) else None

    airborne = truth["contact"] == "none" if "contact" in truth else np.ones(len(truth.get("t_s", ())), bool)
    if truth and airborne.any():
        tilt = np.degrees(np.arccos(np.clip(np.cos(truth["roll_rad"]) * np.cos(truth["pitch_rad"]), -1, 1)))
        s["max_tilt_deg"] = _f(tilt[airborne].max())
        s["max_thrust_to_weight"] = _f(truth["thrust_n"][airborne].max() / weight_n)
    else:
        s["max_tilt_deg"] = s["max_thrust_to_weight"] = None
    s.update(_controller_scores(ctrl))
    s["t_offboard_to_first_fix_s"] = _first_fix_after_offboard(truth, ctrl)  # envelope (issue 10.3)
    s["gains"] = _jsonable(comp_cfg.flight)
    stop: dict[str, Any] = next((e for e in reversed(events) if e.get("kind") == "STOP"), {})
    for key in ("late_ticks", "max_lateness_s", "lockstep_resends", "realtime_resyncs"):  # the SITL's loop
        s[key] = stop.get(key)
    conditions = run_dir / "conditions.json"  # drawn by a campaign (missions/conditions.py)
    if conditions.exists():
        s["conditions"] = json.loads(conditions.read_text())
    return s


def _seed_of(run_dir: Path, default: int) -> int:
    for e in read_events(run_dir / "events.jsonl"):
        if e.get("kind") == "BOOT" and "seed" in e:
            return int(e["seed"])
    return default


def _touchdown_scores(touch: dict | None, truth: dict[str, np.ndarray]) -> dict[str, Any]:
    keys = ("touchdown_t_s", "touchdown_deck_xy_m", "pad_distance_m", "touchdown_v_z_m_s", "touchdown_v_h_m_s",
            "touchdown_tilt_deg")  # fmt: skip
    if touch is None:
        return dict.fromkeys(keys)
    xy = touch.get("p_surface_m") or touch.get("deck_xy_m")
    v = touch.get("v_rel_ned_m_s")
    tilt_deg = touch.get("tilt_deg")
    return {
        "touchdown_t_s": _f(touch["t_s"]),
        "touchdown_deck_xy_m": [_f(xy[0]), _f(xy[1])] if xy else None,
        "pad_distance_m": _f(math.hypot(xy[0], xy[1])) if xy else None,
        "touchdown_v_z_m_s": _f(v[2]) if v else None,
        "touchdown_v_h_m_s": _f(math.hypot(v[0], v[1])) if v else None,
        "touchdown_tilt_deg": _f(tilt_deg),
    }


def _first_fix_after_offboard(truth: dict[str, np.ndarray], ctrl: dict[str, np.ndarray]) -> float | None:
    """Time from the autopilot's first OFFBOARD sample (truth) to the first vision fix the flight
    core used (controller.csv vision_fix; added by the envelope issue, 10.3)."""
    if "mode" not in truth or "vision_fix" not in ctrl or "t_s" not in ctrl:
        return None
    offboard = np.flatnonzero(truth["mode"] == "OFFBOARD")
    fixes = np.flatnonzero(ctrl["vision_fix"] > 0.5)
    if not len(offboard) or not len(fixes):
        return None
    return _f(ctrl["t_s"][fixes[0]] - truth["t_s"][offboard[0]])


def _controller_scores(ctrl: dict[str, np.ndarray]) -> dict[str, Any]:
    if not ctrl or "t_s" not in ctrl or len(ctrl["t_s"]) < 2:
        return {"orbit_error_rms_m": None, "setpoint_rate_hz": None}
    t = ctrl["t_s"]
    rate = (len(t) - 1) / (t[-1] - t[0]) if t[-1] > t[0] else None
    orbit = ctrl["phase"] == "ORBIT"
    err = None
    cols = [f"p_e_ned_m_{i}" for i in range(3)]
    if orbit.sum() > 10 and all(c in ctrl for c in cols):
        e2 = sum(ctrl[c][orbit] ** 2 for c in cols)
        err = float(np.sqrt(e2.mean()))
    return {"orbit_error_rms_m": _f(err), "setpoint_rate_hz": _f(rate)}
