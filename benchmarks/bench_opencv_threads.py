"""Benchmark: process CPU per camera frame with OpenCV's worker pool (its default) and serial
(``cv2.setNumThreads(1)``, what ``python -m sitl`` and ``python -m companion`` set).

    python benchmarks/bench_opencv_threads.py [--reps 5] [--frames 150]

Each measurement is a fresh interpreter (the pool is process-wide), the two settings interleaved
rep by rep so that both see the same load. Per frame, in process CPU time (all threads: the
pool's workers included, which is what the machine pays):

- SITL: render (sitl.camera) + JPEG encode with the DLK1 segment (sitl.imagestream);
- companion: JPEG decode to grey + the pad detector (companion.vision.PadDetector, whole frame).

Frames follow a descent from 10 m to 0.3 m over the pad with tilts up to 0.2 rad. Wall time per
frame is printed too: the pool buys no wall time on 640x480 frames either. The output of both
settings is compared (JPEG bytes, markers found): it must be the same.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from benchstats import p99

ROOT = Path(__file__).resolve().parents[1]


def child(threads: int | None, frames: int) -> dict:
    sys.path.insert(0, str(ROOT))
    import cv2
    import numpy as np

    from companion.vision import PadDetector
    from companion.vision_config import VisionConfig
    from sitl.camera import SceneGeometry, make_scene, render
    from sitl.camera_config import CameraConfig
    from sitl.dynamics import quat_from_euler
    from sitl.imagestream import encode_jpeg

    if threads is not None:
        cv2.setNumThreads(threads)
    cfg = CameraConfig(noise_sigma=2.0)
    geo = SceneGeometry()
    scene = make_scene(cfg, geo, seed=1)
    poses = []
    for i in range(frames):
        h = 10.0 - 9.7 * i / frames
        q = quat_from_euler(0.2 * math.sin(i / 10), 0.2 * math.cos(i / 13), 0.01 * i)
        poses.append(((0.3 * math.sin(i / 20), 0.2, -h - 1.5), q, i))
    deck = geo.deck_top_ned_m((0.0, 0.0, 0.0))
    c0, w0 = time.process_time(), time.perf_counter()
    jpegs = [encode_jpeg(render(scene, p, q, deck, 0.0, i), cfg.jpeg_quality, i, i) for p, q, i in poses]
    c1, w1 = time.process_time(), time.perf_counter()
    det = PadDetector(VisionConfig())
    found = []
    for j in jpegs:
        grey = cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_GRAYSCALE)
        found.append(sorted(d.marker_id for d in det.markers(grey)))
    c2, w2 = time.process_time(), time.perf_counter()
    return {
        "sitl_cpu_ms": (c1 - c0) / frames * 1e3,
        "sitl_wall_ms": (w1 - w0) / frames * 1e3,
        "comp_cpu_ms": (c2 - c1) / frames * 1e3,
        "comp_wall_ms": (w2 - w1) / frames * 1e3,
        "output": hashlib.sha256(b"".join(jpegs) + json.dumps(found).encode()).hexdigest(),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        print(json.dumps(child(None if args.child == "default" else int(args.child), args.frames)))
        return 0
    settings = ("default", "1")
    res: dict[str, list[dict]] = {s: [] for s in settings}
    for _ in range(args.reps):
        for s in settings:
            out = subprocess.run(
                [sys.executable, __file__, "--child", s, "--frames", str(args.frames)],
                check=True,
                capture_output=True,
                text=True,
            )
            res[s].append(json.loads(out.stdout))
    print(
        f"OpenCV threads, {args.reps} fresh processes per setting, {args.frames} frames 640x480 each; "
        f"1-min load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    )
    for key, label in (
        ("sitl_cpu_ms", "SITL render + encode, process CPU"),
        ("sitl_wall_ms", "SITL render + encode, wall"),
        ("comp_cpu_ms", "companion decode + detect, process CPU"),
        ("comp_wall_ms", "companion decode + detect, wall"),
    ):
        base = [r[key] for r in res["default"]]
        one = [r[key] for r in res["1"]]
        print(
            f"{label:40s} serial median {statistics.median(one):.2f} ms (p99 {p99(one):.2f}); "
            f"pool median {statistics.median(base):.2f} ms (p99 {p99(base):.2f}); "
            f"ratio serial / pool {statistics.median(one) / statistics.median(base):.2f}"
        )
    same = len({r["output"] for s in settings for r in res[s]}) == 1
    print(f"same JPEG bytes and markers with both settings: {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
