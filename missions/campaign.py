"""Campaigns: the same mission flown by the paper controller and the cascade baseline on the same seeds."""

from __future__ import annotations

import json
import statistics
from pathlib import Path

from missions.runner import RunOptions, run
from missions.score import score_run

CONTROLLERS = ("paper", "baseline")
COLUMNS = (
    ("outcome", "outcome", "{}"),
    ("pad_distance_m", "pad dist m", "{:.3f}"),
    ("touchdown_v_z_m_s", "v_z m/s", "{:.2f}"),
    ("touchdown_v_h_m_s", "v_h m/s", "{:.2f}"),
    ("chi_to_touchdown_s", "chi->td s", "{:.1f}"),
    ("orbit_error_rms_m", "orbit rms m", "{:.3f}"),
    ("max_tilt_deg", "tilt deg", "{:.1f}"),
)


def fly_all(mission: Path, seeds: int, out: Path) -> dict[str, list[dict]]:
    results: dict[str, list[dict]] = {c: [] for c in CONTROLLERS}
    for controller in CONTROLLERS:
        for seed in range(1, seeds + 1):
            run_dir = out / f"{controller}-s{seed}"
            r = run(
                RunOptions(mission=mission, out=run_dir, seed=seed, controller=controller, progress=False)
            )
            summary = score_run(run_dir, wall_s=r.wall_s)
            (run_dir / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
            results[controller].append(summary)
    return results


def _cell(fmt: str, value) -> str:
    if value is None:
        return "-"
    return fmt.format(value)


def table(results: dict[str, list[dict]]) -> str:
    """Per seed and per controller, then the median of each numeric column."""
    head = ["controller", "seed", *(title for _, title, _ in COLUMNS)]
    rows = []
    for controller, summaries in results.items():
        for i, s in enumerate(summaries, start=1):
            rows.append([controller, str(i), *(_cell(fmt, s.get(key)) for key, _, fmt in COLUMNS)])
        med = [controller, "median"]
        for key, _, fmt in COLUMNS:
            vals = [
                s[key]
                for s in summaries
                if isinstance(s.get(key), (int, float)) and not isinstance(s.get(key), bool)
            ]
            if key == "outcome":
                landed = sum(1 for s in summaries if s.get("outcome") == "LANDED")
                med.append(f"{landed}/{len(summaries)} landed")
            else:
                med.append(_cell(fmt, statistics.median(vals)) if vals else "-")
        rows.append(med)
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in [head, *rows]]
    return "\n".join(lines)


def compare(mission: Path, seeds: int, out: Path) -> str:
    results = fly_all(mission, seeds, out)
    text = table(results)
    out.mkdir(parents=True, exist_ok=True)
    (out / "compare.txt").write_text(text + "\n")
    return text
