"""Print the recorded vs SITL fits of docs/PX4-INNER-LOOP.md: ``python -m tests.sitl.px4_report``."""

from __future__ import annotations

import numpy as np

from tests.sitl.fopdt import fit_rate_step, fit_thrust_steps
from tests.sitl.px4_replay import (
    physics_for,
    recorded_doublets,
    recorded_thrust_steps,
    replay_doublet,
    replay_thrust,
)
from tests.sitl.px4_takeoff import fly_takeoff

AIRFRAMES = ("px4-sih", "paper")


def main() -> None:
    print(
        "| doublet | recorded delay / tau (ms) | "
        + " | ".join(f"{a} delay / tau (ms)" for a in AIRFRAMES)
        + " |"
    )
    print("|---|---|" + "---|" * len(AIRFRAMES))
    for d in recorded_doublets():
        cells = []
        for af in AIRFRAMES:
            t, y = replay_doublet(physics_for(af), d)
            y0 = float(y[(t >= d.t_edge_s - 0.05) & (t < d.t_edge_s)].mean())
            f = fit_rate_step(t, y, d.edges, y0, d.t_edge_s - 0.05, d.t_zero_s + 0.5)
            cells.append(f"{f.delay_s * 1e3:.0f} / {f.tau_s * 1e3:.0f}")
        print(
            f"| {d.axis} {d.amp:.1f} rad/s | {d.delay_ms:.0f} / {d.tau_ms:.0f} | " + " | ".join(cells) + " |"
        )
    edges, m = recorded_thrust_steps()
    rec = m["imu_fit_drag"]
    cells = []
    for af in AIRFRAMES:
        t, _, a_up, vz = replay_thrust(physics_for(af))
        f = fit_thrust_steps(t, a_up, vz, edges, 30.2, 35.2)
        cells.append(f"{f.delay_s * 1e3:.0f} / {f.tau_s * 1e3:.0f} (K {f.gain:.1f}, c {f.drag_per_s:.2f})")
    print(f"| thrust +-0.1 | {rec['delay_ms']:.0f} / {rec['tau_ms']:.0f} (K {rec['K']:.1f}, c {rec['c_per_vz_ned']:.2f}) | "
          + " | ".join(cells) + " |")  # fmt: skip
    print()
    for af in AIRFRAMES:
        tr = fly_takeoff(physics_for(af))
        t, h, climb = tr.handover()
        late = tr.t_s > 15.0
        print(f"takeoff {af}: AUTO_LOITER at t+{t:.2f} s, height {h:.2f} m, climbing {climb:.2f} m/s; "
              f"t+15..20 s height {np.mean(tr.height_m[late]):.2f} m")  # fmt: skip


if __name__ == "__main__":
    main()
