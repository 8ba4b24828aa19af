"""Profile: where each process (SITL, companion) of one lockstep mission spends its CPU.

    python benchmarks/profile_mission.py [--mission missions/paper.toml] [--no-camera] [--top 25]
                                         [--out DIR]

Flies the mission once through the runner (the same processes, ports and lockstep as
``missions run``), with every child started under ``cProfile`` on its main thread's CPU clock
(``time.thread_time``: the time a process spends blocked on its socket, waiting for the other
one, is not counted, nor the CPU of its other threads: the SITL's camera render thread is
measured by bench_vision.py), start-up imports included. Writes ``DIR/<pid>.prof`` per child (``DIR`` a temporary directory
unless ``--out``) and prints, per process, its total CPU and the top functions by own time and
by cumulative time. cProfile roughly doubles the cost of many small Python calls, so the
shares are what to read; the absolute CPU figures are bench_mission.py's.

How: a ``sitecustomize`` in a temporary directory put on the children's ``PYTHONPATH``; it is
inert unless ``DECKLAND_PROFILE_DIR`` is set, and the children inherit both from this process.
"""

from __future__ import annotations

import argparse
import os
import pstats
import sys
import tempfile
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from missions.runner import RunOptions, run  # noqa: E402

SITECUSTOMIZE = textwrap.dedent(
    """
    import os
    if os.environ.get("DECKLAND_PROFILE_DIR"):
        import atexit, cProfile, sys, time
        _prof = cProfile.Profile(time.thread_time)

        def _dump():
            _prof.disable()
            name = "companion" if "companion" in " ".join(sys.argv) else "sitl"
            _prof.dump_stats(os.path.join(os.environ["DECKLAND_PROFILE_DIR"], f"{name}-{os.getpid()}.prof"))

        atexit.register(_dump)
        _prof.enable()
    """
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", type=Path, default=ROOT / "missions" / "paper.toml")
    ap.add_argument("--no-camera", action="store_true")
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--out", type=Path, default=None, help="keep the .prof files and the run here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = (args.out or Path(tmp)).resolve()
        prof_dir = out / "profiles"
        prof_dir.mkdir(parents=True, exist_ok=True)
        site = Path(tmp) / "site"
        site.mkdir()
        (site / "sitecustomize.py").write_text(SITECUSTOMIZE)
        os.environ["DECKLAND_PROFILE_DIR"] = str(prof_dir)
        os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")]))
        try:
            r = run(
                RunOptions(
                    mission=args.mission.resolve(), out=out / "run", progress=False, camera=not args.no_camera
                )
            )
        finally:
            del os.environ["DECKLAND_PROFILE_DIR"]
        print(
            f"{args.mission.name}: {r.sim_s:.1f} sim-s, wall {r.wall_s:.1f} s, rusage CPU {r.cpu_s_by_process}"
        )
        for prof in sorted(prof_dir.glob("*.prof")):
            st = pstats.Stats(str(prof))
            print(f"\n===== {prof.stem}: {st.total_tt:.2f} CPU-s profiled (process time, with overhead)")
            st.sort_stats("tottime").print_stats(args.top)
            st.sort_stats("cumulative").print_stats(args.top)
        if args.out:
            print(f"profiles kept in {prof_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
