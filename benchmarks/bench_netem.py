"""Cost of the link impairment model per datagram (sitl/netem.py), as the SITL pays it.

Prints median / p99 of one submit + release cycle, for a perfect link's bypass (no model at
all), loss only, and 50 ms latency with jitter (about 20 datagrams in flight at 100 Hz with 4
datagrams a tick), and the ratio to the ~1 ms budget of a lockstep tick.

    .venv/bin/python benchmarks/bench_netem.py
"""

from __future__ import annotations

import statistics
import time

from benchstats import p99

from sitl.netem import Direction, NetemConfig, NetemPath

TICK_US = 10_000
PER_TICK = 4
TICKS = 5000


def bench(cfg: NetemConfig) -> list[float]:
    path = NetemPath(cfg, 1, 0, Direction.OUT)
    payload = b"\xfd" * 600
    samples = []
    for k in range(TICKS):
        t = k * TICK_US
        t0 = time.perf_counter_ns()
        for _ in range(PER_TICK):
            path.submit(t, payload)
            path.due(t)
        samples.append((time.perf_counter_ns() - t0) / PER_TICK / 1000.0)
    return samples


def main() -> None:
    cases = {
        "loss 1 %": NetemConfig(loss_probability=0.01),
        "latency 50 ms +- 5 ms, loss 1 %": NetemConfig(latency_s=0.05, jitter_s=0.005, loss_probability=0.01),
        "latency 100 ms, dup 5 %, reorder 5 %": NetemConfig(
            latency_s=0.1, duplicate_probability=0.05, reorder_probability=0.05
        ),
    }
    print(f"{'case':<40} {'median us':>10} {'p99 us':>8} {'per tick / 1 ms':>16}")
    for name, cfg in cases.items():
        s = bench(cfg)
        med = statistics.median(s)
        print(f"{name:<40} {med:10.1f} {p99(s):8.1f} {med * PER_TICK / 1000:16.3f}")


if __name__ == "__main__":
    main()
