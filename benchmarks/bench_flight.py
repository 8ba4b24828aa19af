"""Benchmark: time of one full flight-core control step (observer + supervisor + guidance + homing),
median and p99 over 10,000 steps, for the paper controller and the PX4-style cascade baseline.

The inputs are recorded first from a closed-loop flight on the SITL's physics (paper platform,
constant disturbance, vision at 30 Hz, chi never granted so the whole record is homing + orbit),
then replayed through ``flight_step`` (pure: the same inputs give the same states) under the timer.
The ratio is against the cascade baseline measured in the same run. Aim (issue 3): <= 50 us median,
<= 150 us p99 for the paper controller on one core.

    python benchmarks/bench_flight.py [--steps 10000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import replace

from benchstats import p99

from companion.flight import ControllerKind, FlightConfig, FlightInputs, flight_step, initial_flight_state
from companion.measurements import VisionFix
from sitl.config import PhysicsConfig
from sitl.dynamics import VehicleState, euler_from_quat, quat_from_euler
from sitl.mixer import mix
from sitl.platform import platform_state
from sitl.world import advance, make_world


def record(steps: int) -> list[FlightInputs]:
    """Fly the paper controller with a simple PI rate loop and record every FlightInputs."""
    phys = PhysicsConfig()
    phys = replace(
        phys, vehicle=replace(phys.vehicle, yaw_moment_per_thrust_m=0.03)
    )  # yaw authority > 0.2 N m
    world = make_world(phys)
    prm = world.params
    jx, jy, jz = phys.vehicle.inertia_kg_m2
    st = VehicleState(
        (-1.0, 1.0, -2.5), (0.0, 0.0, 0.0), quat_from_euler(0, 0, 0), (0, 0, 0), (prm.weight_n / 4,) * 4
    )
    cfg = FlightConfig()
    fst = None
    landed = None
    integ = [0.0, 0.0, 0.0]
    pending: list[tuple[float, VisionFix]] = []
    out: list[FlightInputs] = []
    t = 0.0
    for k in range(steps):
        plat = platform_state(phys.platform, t)
        rel = tuple(a - b for a, b in zip(plat.p_ned_m, st.p_ned_m))
        if k % 3 == 0:
            pending.append((t + 0.04, VisionFix(t, rel)))  # type: ignore[arg-type]
        fix = None
        while pending and pending[0][0] <= t + 1e-9:
            fix = pending.pop(0)[1]
        fi = FlightInputs(
            t, st.p_ned_m, st.v_ned_m_s, euler_from_quat(st.q), st.rate_frd_rad_s,
            rel, plat.v_ned_m_s, fix, False, False, None,  # type: ignore[arg-type]
        )  # fmt: skip
        out.append(fi)
        if fst is None:
            fst = initial_flight_state(cfg, fi)
        fst, o = flight_step(cfg, fst, fi)
        for _ in range(10):
            w = st.rate_frd_rad_s
            tau = []
            for i, (j, kp, ki) in enumerate(((jx, 25, 40), (jy, 25, 40), (jz, 10, 10))):
                e = o.rate_frd_rad_s[i] - w[i]
                integ[i] = max(-20.0, min(20.0, integ[i] + e * 0.001))
                tau.append(j * (kp * e + ki * integ[i]))
            adv = advance(world, st, landed, mix(o.thrust_n, tuple(tau), prm).rotor_thrust_n, t, n=1)  # type: ignore[arg-type]
            st, landed, t = adv.state, adv.landed, adv.t_s
        t = round(t, 9)
    return out


def time_steps(cfg: FlightConfig, inputs: list[FlightInputs], clock=time.perf_counter_ns) -> list[float]:
    fst = initial_flight_state(cfg, inputs[0])
    dts = []
    for fi in inputs:
        t0 = clock()
        fst, _ = flight_step(cfg, fst, fi)
        dts.append((clock() - t0) * 1e-3)
    return dts


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    inputs = record(args.steps)
    paper = FlightConfig()
    base = replace(FlightConfig(), controller=ControllerKind.BASELINE)
    print(f"flight_step over {args.steps} steps x {args.repeats} repeats (median of repeats), "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")  # fmt: skip
    # wall: perf_counter, includes being descheduled by other load on the machine;
    # cpu: this thread's CPU time, the cost of the code itself
    for clock_name, clock in (("wall", time.perf_counter_ns), ("cpu", time.thread_time_ns)):
        res: dict[str, tuple[list[float], list[float]]] = {"paper": ([], []), "baseline": ([], [])}
        for _ in range(args.repeats):  # interleaved, so both see the same machine load
            for name, cfg in (("paper", paper), ("baseline", base)):
                d = time_steps(cfg, inputs, clock)
                res[name][0].append(statistics.median(d))
                res[name][1].append(p99(d))
        med = {k: statistics.median(v[0]) for k, v in res.items()}
        hi = {k: statistics.median(v[1]) for k, v in res.items()}
        for k in ("paper", "baseline"):
            print(f"  {clock_name:4s} {k:9s} median {med[k]:6.1f} us   p99 {hi[k]:6.1f} us   "
                  f"(least disturbed repeat: {min(res[k][0]):.1f} / {min(res[k][1]):.1f} us)")  # fmt: skip
        print(f"  {clock_name:4s} ratio paper / baseline: median {med['paper'] / med['baseline']:.2f}, "
              f"p99 {hi['paper'] / hi['baseline']:.2f}")  # fmt: skip
        ok = med["paper"] <= 50.0 and hi["paper"] <= 150.0
        print(f"  {clock_name:4s} aim for the paper controller (<= 50 us median, <= 150 us p99): "
              f"{'met' if ok else 'NOT met'}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
