"""Benchmark: the paper mission in lockstep (SITL + companion processes), with the camera
(640x480 @ 30 Hz) and without it, as CPU seconds per simulated second of each process and as a
wall-clock real-time factor; median, p99 and max over several runs.

    python benchmarks/bench_mission.py [--runs 3] [--mission missions/paper.toml]
                                       [--baseline-repo DIR] [--baseline-mission FILE]
                                       [--camera-only] [--seed N] [--bytecode-cache]

The headline figure is **CPU-s per simulated second** (user + system time of each child process,
from the ``os.wait4`` rusage the runner reaps it with, start-up included, divided by the
simulated seconds flown): it is what a campaign of many flights, or a companion board with less
CPU, pays, and it barely moves when other work shares the machine.  The wall real-time factor
(simulated s / wall s, start-up included) is printed too but is only meaningful on an idle
machine: say under what load it was taken.

Without images the companion never leaves its GPS search, so the camera-off flight runs to the
mission's duration: only its cost per simulated second is compared, and the ratio camera-on /
camera-off is the vision path's share.

``--baseline-repo DIR``: a second checkout (e.g. ``git archive main | tar -x -C /tmp/base``) whose
``sitl``, ``companion`` and ``mavsign`` packages fly the same mission in the same invocation,
interleaved run by run with this checkout's, so that both see the same load; the ratio
this / baseline is printed per figure.  The children are started with the checkout as their
working directory, so ``python -m sitl`` imports that checkout's packages first.

``--baseline-mission FILE``: the baseline flies this mission instead (with this checkout unless
``--baseline-repo``): e.g. the same mission with another ``[camera] jpeg_quality``, to weigh a
configuration change against what the vision makes of it (frames and fixes are printed per
flight, and the touchdown distance from the pad centre). ``--camera-only`` skips the camera-off
flights. ``--bytecode-cache``: every flight's children share one bytecode cache, filled by a first
flight of each variant that is not counted (missions/runner.py ``child_env``, as a campaign's
flights do): the start-up of an installed deployment, where this machine's
PYTHONDONTWRITEBYTECODE would otherwise make each child compile the project's modules again.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchstats import p99  # noqa: E402

from missions.runner import RunOptions, run  # noqa: E402
from missions.score import score_run  # noqa: E402

PROCESSES = ("sitl", "companion")
#: issue 12's aims for the paper mission with the camera
CPU_AIM = 0.15  # CPU-s per simulated second, both processes
RTF_AIM = 10.0  # wall real-time factor
#: what each process imports before its first tick (its fixed start-up cost)
PROCESS_IMPORTS = {
    "sitl": "import sitl.__main__, sitl.app, sitl.imagestream",
    "companion": "import companion.__main__, companion.daemon",
}


@dataclass(frozen=True, slots=True)
class Flight:
    sim_s: float
    wall_s: float
    cpu_s: dict[str, float]  # by process name
    outcome: str
    truth_sha256: str  # of truth.csv and controller.csv (the setpoints): a speed-up must not change a byte
    frames: int  # camera frames the companion reassembled
    fixes: int  # vision fixes it made of them (eq. (6))
    pad_distance_m: float  # touchdown distance from the pad centre (nan: no touchdown)

    def cpu_per_sim_s(self, name: str) -> float:
        return self.cpu_s.get(name, float("nan")) / self.sim_s

    @property
    def total_cpu_per_sim_s(self) -> float:
        return sum(self.cpu_per_sim_s(p) for p in PROCESSES)

    @property
    def rtf(self) -> float:
        return self.sim_s / self.wall_s


@contextlib.contextmanager
def working_directory(path: Path) -> Iterator[None]:
    old = Path.cwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


def fly_once(
    mission: Path, out: Path, repo: Path, camera: bool, seed: int | None = None, pycache: Path | None = None
) -> Flight:
    with working_directory(repo):
        opts = RunOptions(
            mission=mission, out=out, progress=False, camera=camera, seed=seed, bytecode_cache=pycache
        )
        r = run(opts)
    s = score_run(out, wall_s=r.wall_s)
    by = dict(r.cpu_s_by_process)
    missing = [p for p in PROCESSES if p not in by]
    if missing or r.sim_s <= 0:
        raise SystemExit(f"bench_mission: {out}: no CPU time for {missing} or no simulated time ({r})")
    truth = hashlib.sha256(
        (out / "truth.csv").read_bytes() + (out / "controller.csv").read_bytes()
    ).hexdigest()
    frames, fixes = vision_counts(out / "companion.log")
    pad = s.get("pad_distance_m")
    return Flight(
        r.sim_s, r.wall_s, by, str(s["outcome"]), truth, frames, fixes, float("nan") if pad is None else pad
    )


_VISION = re.compile(r"vision: (\d+) frames, \d+ dropped, (\d+) fixes")


def vision_counts(log: Path) -> tuple[int, int]:
    """(frames, fixes) from the companion's closing log line (0, 0 if it has none)."""
    m = _VISION.search(log.read_text(errors="replace")) if log.exists() else None
    return (int(m.group(1)), int(m.group(2))) if m else (0, 0)


def child_cpu_s(statement: str, cwd: Path, env: dict[str, str] | None = None) -> float:
    """CPU-s (user + system) of a fresh interpreter running ``statement`` in ``cwd``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, "-c", statement], cwd=cwd, env=env, check=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime


def import_cpu_s(repo: Path, name: str, runs: int = 3) -> float:
    """Median CPU-s of a fresh interpreter importing what process ``name`` imports."""
    return statistics.median(child_cpu_s(PROCESS_IMPORTS[name], repo) for _ in range(runs))


def row(label: str, flights: list[Flight], base: list[Flight] | None) -> str:
    def stats(f) -> tuple[float, float, float]:
        xs = [f(x) for x in flights]
        return statistics.median(xs), p99(xs), max(xs)

    cols = []
    for name, f in (
        ("SITL", lambda x: x.cpu_per_sim_s("sitl")),
        ("companion", lambda x: x.cpu_per_sim_s("companion")),
        ("both", lambda x: x.total_cpu_per_sim_s),
    ):
        med, hi, mx = stats(f)
        ratio = ""
        if base:
            ratio = f" ({med / statistics.median(f(x) for x in base):.2f}x base)"
        cols.append(f"{name} {med:.3f} (p99 {hi:.3f}, max {mx:.3f}){ratio}")
    rtfs = [x.rtf for x in flights]
    rtf_ratio = (
        f" ({statistics.median(rtfs) / statistics.median(x.rtf for x in base):.2f}x base)" if base else ""
    )
    return (
        f"{label}: CPU-s per sim-s: " + "; ".join(cols) + "\n"
        f"{' ' * len(label)}  wall real-time factor median {statistics.median(rtfs):.2f}x "
        f"(p99-slowest {min(rtfs):.2f}x){rtf_ratio}; wall median {statistics.median(x.wall_s for x in flights):.1f} s "
        f"for {statistics.median(x.sim_s for x in flights):.1f} sim-s; outcomes {[x.outcome for x in flights]}\n"
        f"{' ' * len(label)}  vision: frames {[x.frames for x in flights]}, fixes {[x.fixes for x in flights]} "
        f"(median {statistics.median(x.fixes / x.sim_s for x in flights):.1f} per sim-s); touchdown distance "
        f"from the pad centre {[round(x.pad_distance_m, 4) for x in flights]} m"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--mission", type=Path, default=ROOT / "missions" / "paper.toml")
    ap.add_argument(
        "--baseline-repo", type=Path, default=None, help="a checkout to compare against, same run"
    )
    ap.add_argument(
        "--baseline-mission",
        type=Path,
        default=None,
        help="the mission the baseline flies (default: --mission)",
    )
    ap.add_argument("--camera-only", action="store_true", help="skip the camera-off flights")
    ap.add_argument("--seed", type=int, default=None, help="fly this seed (default: the mission's)")
    ap.add_argument(
        "--bytecode-cache",
        action="store_true",
        help="the children of every flight share a bytecode cache (as a campaign's do): start-up as deployed",
    )
    args = ap.parse_args()
    mission = args.mission.resolve()
    missions = {"this": mission}
    variants = [("this", ROOT)]
    if args.baseline_repo is not None or args.baseline_mission is not None:
        variants.append(("base", (args.baseline_repo or ROOT).resolve()))
        missions["base"] = (args.baseline_mission or mission).resolve()
    cameras = (True,) if args.camera_only else (True, False)
    results: dict[tuple[str, bool], list[Flight]] = {(v, c): [] for v, _ in variants for c in cameras}
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as d:
        pycache = Path(d) / "pycache" if args.bytecode_cache else None
        if pycache is not None:  # one flight of each variant first, to fill the cache
            for tag, repo in variants:
                fly_once(missions[tag], Path(d) / f"{tag}-warm", repo, cameras[0], args.seed, pycache)
        for i in range(args.runs):
            for camera in cameras:
                for tag, repo in variants:
                    fl = fly_once(
                        missions[tag], Path(d) / f"{tag}-{camera}-{i}", repo, camera, args.seed, pycache
                    )
                    results[(tag, camera)].append(fl)
                    print(
                        f"  #{i} {tag:4s} camera {'on ' if camera else 'off'}: {fl.sim_s:.1f} sim-s, wall {fl.wall_s:.1f} s "
                        f"({fl.rtf:.2f}x), CPU sitl {fl.cpu_s['sitl']:.2f} s companion {fl.cpu_s['companion']:.2f} s, "
                        f"{fl.outcome}",
                        file=sys.stderr,
                    )
    load1 = os.getloadavg()[0]
    print(
        f"{' vs '.join(sorted({m.name for m in missions.values()}))}, lockstep, {args.runs} runs each; 1-min load average {load0:.1f} -> {load1:.1f} "
        f"on {os.cpu_count()} CPUs (wall figures are only as good as the machine was idle)"
        + ("; children with a shared bytecode cache" if args.bytecode_cache else "")
    )
    for camera in cameras:
        label = "camera 640x480@30Hz" if camera else "camera off         "
        for tag, _ in variants:
            base = results[("base", camera)] if tag == "this" and len(variants) > 1 else None
            print(row(f"{tag} {label}", results[(tag, camera)], base))
    on = results[("this", True)]
    both = statistics.median(x.total_cpu_per_sim_s for x in on)
    rtf = statistics.median(x.rtf for x in on)
    print(
        f"aim (issue 12), this checkout with the camera: <= {CPU_AIM} CPU-s per sim-s for both processes: "
        f"{'met' if both <= CPU_AIM else f'missed ({both:.3f}, {both / CPU_AIM:.1f}x the aim)'}; "
        f">= {RTF_AIM:.0f}x real time: {'met' if rtf >= RTF_AIM else f'missed ({rtf:.2f}x)'} "
        f"(on one free core per process the CPU alone would allow {1 / max(statistics.median(x.cpu_per_sim_s(p) for x in on) for p in PROCESSES):.1f}x)"
    )
    if len(variants) > 1:
        same = all(
            a.truth_sha256 == b.truth_sha256
            for c in cameras
            for a, b in zip(results[("this", c)], results[("base", c)])
        )
        print(
            f"truth.csv and controller.csv byte-identical to the baseline's, run by run (same mission and seed): {same}"
        )
    for tag, repo in variants:
        imp = {n: import_cpu_s(repo, n) for n in PROCESSES}
        print(
            f"{tag}: start-up imports (in the figures above, fixed per flight): "
            + ", ".join(f"{n} {c:.2f} CPU-s" for n, c in imp.items())
        )
    for tag, _ in variants if not args.camera_only else ():
        on = statistics.median(x.total_cpu_per_sim_s for x in results[(tag, True)])
        off = statistics.median(x.total_cpu_per_sim_s for x in results[(tag, False)])
        print(f"{tag}: ratio camera-on / camera-off CPU per sim-s (both processes) = {on / off:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
