"""Benchmark: wall time of the paper mission in lockstep (SITL + companion processes, camera on),
as a real-time factor, median of several runs; baseline in the same run: the same mission with the
camera off (the vision path's share of the cost; without images the companion never leaves its GPS
search, so that run times out: only its speed is used).

    python benchmarks/bench_mission.py [--runs 3] [--mission missions/paper.toml]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

from missions.runner import RunOptions, run
from missions.score import score_run

ROOT = Path(__file__).resolve().parents[1]


def fly(mission: Path, runs: int, folder: Path, tag: str, camera: bool) -> list[tuple[float, float, str]]:
    results = []
    for i in range(runs):
        out = folder / f"{tag}-{i}"
        r = run(RunOptions(mission=mission, out=out, progress=False, camera=camera))
        s = score_run(out, wall_s=r.wall_s)
        results.append((r.sim_s, r.wall_s, s["outcome"]))
        print(f"  {tag} #{i}: {r.sim_s:.1f} s sim in {r.wall_s:.2f} s wall "
              f"({r.sim_s / r.wall_s:.1f}x), {s['outcome']}", file=sys.stderr)  # fmt: skip
    return results


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--mission", type=Path, default=ROOT / "missions" / "paper.toml")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        cam = fly(args.mission, args.runs, folder, "camera", camera=True)
        base = fly(args.mission, args.runs, folder, "no-camera", camera=False)
    rtf = [s / w for s, w, _ in cam]
    rtf0 = [s / w for s, w, _ in base]
    walls = sorted(w for _, w, _ in cam)
    print(
        f"paper mission, lockstep, camera 640x480 @ 30 Hz: median {statistics.median(rtf):.1f}x real time "
        f"(min {min(rtf):.1f}x, max {max(rtf):.1f}x; wall median {statistics.median(walls):.2f} s, "
        f"p99 {walls[-1]:.2f} s over {len(walls)} runs); outcomes {[o for *_, o in cam]}"
    )
    print(f"baseline, camera off: median {statistics.median(rtf0):.1f}x real time; "
          f"ratio camera-on / camera-off speed = {statistics.median(rtf) / statistics.median(rtf0):.2f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
