"""Benchmark: a campaign of the paper mission under randomised wind (0-4 m/s) and disturbances
(missions/paper-random.toml), in the local pool on every core, then the same flights on one worker.

Prints the wall time, flights per minute, the per-flight wall time (median / p99), the success rate
with its 95 % Wilson interval, and the speed-up of K workers over one.

    python benchmarks/bench_campaign.py [--flights 100] [--serial-flights N] [--workers K]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import tempfile
from pathlib import Path

from benchstats import p99

from missions.campaign import flight_specs, mission_ref, run_campaign
from missions.stats import wilson_interval

ROOT = Path(__file__).resolve().parents[1]


def _cpu_s() -> float:
    """CPU of this process and of every reaped descendant: the pool's workers (reaped at its
    shutdown) carry their flights' SITL and companion (reaped by wait4) in their own counts."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def campaign(mission: Path, flights: int, workers: int, out: Path) -> tuple[float, list[dict]]:
    specs = flight_specs([mission_ref(mission)], None, range(1, flights + 1))
    cpu0 = _cpu_s()
    r = run_campaign(specs, out, workers=workers, progress=True, figures=False)
    total = _cpu_s() - cpu0
    flown = sum(s.get("cpu_time_s") or 0.0 for s in r.summaries)
    print(f"all CPU of the campaign (this process, the pool and the flights): {total:.0f} CPU-s = "
          f"{total / max(1, len(r.summaries)):.2f} per flight, of which the pool's and this process's own "
          f"work (scoring, archives, tables, start-up) {(total - flown) / max(1, len(r.summaries)):.2f}")  # fmt: skip
    return r.wall_s, list(r.summaries)


def report(tag: str, workers: int, wall_s: float, summaries: list[dict]) -> float:
    n = len(summaries)
    ok = sum(1 for s in summaries if s.get("passed"))
    lo, hi = wilson_interval(ok, n)
    walls = sorted(s["wall_time_s"] for s in summaries if s.get("wall_time_s"))
    hi = p99(walls) if walls else float("nan")
    fpm = 60.0 * n / wall_s
    print(f"{tag}: {n} flights on {workers} worker(s) in {wall_s:.1f} s wall = {fpm:.2f} flights/min; "
          f"per flight wall median {statistics.median(walls):.1f} s, p99 {hi:.1f} s; "
          f"success {ok}/{n} = {100.0 * ok / n:.1f} % (95 % Wilson [{100 * lo:.1f}, {100 * hi:.1f}] %)")  # fmt: skip
    cpus = sorted(s["cpu_time_s"] for s in summaries if s.get("cpu_time_s"))
    if cpus:
        cores = os.cpu_count() or 1
        budget = 300.0 * cores / 100
        print(f"{tag}: flight processes' CPU (SITL + companion, from wait4) per flight median {statistics.median(cpus):.2f} s, "
              f"p99 {p99(cpus):.2f} s; all flights {sum(cpus):.0f} CPU-s "
              f"= {100.0 * sum(cpus) / (wall_s * cores):.0f} % of {cores} cores over the wall time; "
              f"100 flights in 5 min on {cores} cores allow {budget:.1f} CPU-s per flight, the pool's own work included")  # fmt: skip
    return fpm


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--flights", type=int, default=100)
    ap.add_argument("--serial-flights", type=int, help="flights of the one-worker run (default: --flights)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--mission", type=Path, default=ROOT / "missions" / "paper-random.toml")
    args = ap.parse_args()
    serial = args.serial_flights or args.flights
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores", file=sys.stderr)
    with tempfile.TemporaryDirectory() as d:
        wall_k, sum_k = campaign(args.mission, args.flights, args.workers, Path(d) / "pool")
        fpm_k = report("pool", args.workers, wall_k, sum_k)
        wall_1, sum_1 = campaign(args.mission, serial, 1, Path(d) / "one")
        fpm_1 = report("one worker", 1, wall_1, sum_1)
    print(f"speed-up of {args.workers} workers over 1: {fpm_k / fpm_1:.2f}x (flights per minute ratio); "
          f"100 flights would take {100 / fpm_k:.1f} min on {args.workers} workers")  # fmt: skip
    print(f"load average after: {os.getloadavg()[0]:.2f}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
