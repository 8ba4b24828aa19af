"""Benchmark of the SITL's physical core (not a test): python benchmarks/bench_physics.py [samples].

Times, each over ``samples`` (default 10,000) individually timed repetitions:

1. one physics step: RK4 rigid body + mixer + contact check (sitl.dynamics.step, sitl.mixer.mix,
   sitl.world.resolve_contact with the platform state), in flight above the deck; and the RK4
   step alone;
2. one 10 ms control tick: sitl.world.advance_rate_controlled with n = 10 (per step: gyro noise,
   PID rate controller, mixer, disturbance, RK4, platform, contact); and the same tick with the
   px4 law (rate loop + PX4 allocation every 4th step, SIH motor lag); each interpreted and
   compiled (sitl/kernel.py, the SITL's default: the same floats);
3. the baseline measured in the same run: a naive numpy implementation of the same derivative
   (3-vectors, 3x3 rotation matrix, quaternion as arrays) integrated by the same RK4 scheme.

Prints median and p99 (microseconds), the physics real-time factor (1 ms / median step,
10 ms / median tick) and the ratio baseline / plain-float RK4 step.  The numpy step is checked to
agree with sitl.dynamics.step (printed max difference).
"""

from __future__ import annotations

import math
import statistics
import sys
import time

import numpy as np
from benchstats import p99

from sitl.config import PhysicsConfig
from sitl.dynamics import VehicleState, Wrench, step
from sitl.mixer import mix
from sitl.platform import platform_state
from sitl.ratecontrol import make_rate_controller
from sitl.world import advance_rate_controlled, make_world, px4_rate_config_for, resolve_contact


def _percentiles(samples_ns: list[int]) -> tuple[float, float]:
    return statistics.median(samples_ns) / 1e3, p99(samples_ns) / 1e3


def numpy_step(state: VehicleState, rotor_cmd: np.ndarray, wrench: Wrench, prm, dt: float) -> VehicleState:
    """Naive numpy version of sitl.dynamics.step (same equations, same exact motor lag)."""
    a = prm.arm_length_m / math.sqrt(2.0)
    k = prm.yaw_moment_per_thrust_m
    alloc = np.array([[1, 1, 1, 1], [-a, a, a, -a], [a, -a, a, -a], [k, k, -k, -k]], dtype=float)
    cmd = np.clip(rotor_cmd, 0.0, prm.rotor_max_n)
    t0 = np.array(state.rotor_thrust_n)
    j = np.array(prm.inertia_kg_m2)
    f_b = np.array(wrench.force_frd_n)
    tau_d = np.array(wrench.torque_frd_n_m)
    f_n = np.array(wrench.force_ned_n)
    wind = np.array(prm.wind_ned_m_s)
    e3 = np.array([0.0, 0.0, 1.0])

    def rot(q):
        w, x, y, z = q
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )

    def deriv(x, s):
        v, q, w = x[3:6], x[6:10], x[10:13]
        wrench_r = alloc @ (cmd + (t0 - cmd) * math.exp(-s / prm.motor_time_constant_s))
        u = v - wind
        drag = -(prm.drag_linear_n_per_m_s + prm.drag_quadratic_n_per_m2_s2 * np.linalg.norm(u)) * u
        dv = (rot(q) @ (f_b - wrench_r[0] * e3) + f_n + drag) / prm.mass_kg + prm.gravity_m_s2 * e3
        omega = np.array(
            [[0, -w[0], -w[1], -w[2]], [w[0], 0, w[2], -w[1]], [w[1], -w[2], 0, w[0]], [w[2], w[1], -w[0], 0]]
        )
        dq = 0.5 * omega @ q
        dw = (wrench_r[1:] + tau_d - np.cross(w, j * w)) / j
        return np.concatenate([v, dv, dq, dw])

    x = np.concatenate([state.p_ned_m, state.v_ned_m_s, state.q, state.rate_frd_rad_s])
    k1 = deriv(x, 0.0)
    k2 = deriv(x + 0.5 * dt * k1, 0.5 * dt)
    k3 = deriv(x + 0.5 * dt * k2, 0.5 * dt)
    k4 = deriv(x + dt * k3, dt)
    x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    q = x[6:10] / np.linalg.norm(x[6:10])
    thrust = cmd + (t0 - cmd) * math.exp(-dt / prm.motor_time_constant_s)
    return VehicleState(tuple(x[0:3]), tuple(x[3:6]), tuple(q), tuple(x[10:13]), tuple(thrust))


def _tick_times(world, ctl, s0: VehicleState, hover: float, samples: int) -> tuple[float, float]:
    """Median and p99 (us) of ``samples`` 10-step control ticks, back at ``s0`` every 100."""
    clock = time.perf_counter_ns
    rng = np.random.default_rng(1)
    advance_rate_controlled(world, s0, None, ctl, ctl.initial_state(), (0.0, 0.0, 0.0), hover, 0.0, rng, 10)
    cs = ctl.initial_state()
    s, t_s = s0, 0.0
    times = []
    for k in range(samples):
        start = clock()
        r = advance_rate_controlled(world, s, None, ctl, cs, (0.0, 0.0, 0.0), hover, t_s, rng, 10)
        times.append(clock() - start)
        s, cs, t_s = r.state, r.ctl_state, r.t_s
        if k % 100 == 99:
            s, cs = s0, ctl.initial_state()
    return _percentiles(times)


def main(samples: int = 10_000) -> None:
    world = make_world(PhysicsConfig())
    prm = world.params
    dt = 0.001
    wrench = Wrench((0.1, 0.1, 0.1), (0.2, 0.2, 0.2))
    plat_cfg = world.cfg.platform
    hover = prm.weight_n
    s0 = VehicleState(
        (0.3, 1.8, -2.5), (0.4, 0.1, -0.05), (0.999, 0.02, -0.03, 0.01), (0.1, -0.2, 0.05), (2.7,) * 4
    )

    # 1. physics step: RK4 + mixer + contact
    s = s0
    times: list[int] = []
    clock = time.perf_counter_ns
    for k in range(samples):
        t_s = k * dt
        start = clock()
        m = mix(hover, (0.01, -0.02, 0.005), prm)
        s = step(s, m.rotor_thrust_n, wrench, prm, dt)
        s, _, _ = resolve_contact(world, s, platform_state(plat_cfg, t_s + dt), None, dt)
        times.append(clock() - start)
        if k % 500 == 499:
            s = s0  # stay in the air, above the deck
    step_med, step_p99 = _percentiles(times)

    # 1b. the RK4 step alone (like for like with the baseline)
    s = s0
    times = []
    cmd_t = m.rotor_thrust_n
    for k in range(samples):
        start = clock()
        s = step(s, cmd_t, wrench, prm, dt)
        times.append(clock() - start)
        if k % 500 == 499:
            s = s0
    rk4_med, rk4_p99 = _percentiles(times)

    # 2. control tick: 10 x (gyro noise + rate PID + mixer + disturbance + RK4 + platform + contact),
    # 2b. the same tick with the px4 law (250 Hz rate loop + PX4 allocation + SIH motor lag); each
    # interpreted and compiled (sitl/kernel.py: the free-flight steps in one numba call)
    pid = make_rate_controller("pid", prm.inertia_kg_m2)
    px4 = make_rate_controller("px4", prm.inertia_kg_m2, px4=px4_rate_config_for(world.cfg))
    compiled = make_world(world.cfg, compiled=True)
    ticks = {}
    for label, w, ctl in (
        ("pid", world, pid), ("pid compiled", compiled, pid), ("px4", world, px4), ("px4 compiled", compiled, px4)
    ):  # fmt: skip
        ticks[label] = _tick_times(w, ctl, s0, hover, samples)
    tick_med, tick_p99 = ticks["pid"]
    px4_med, px4_p99 = ticks["px4"]

    # 3. baseline: naive numpy derivative in the same RK4
    cmd = np.array(m.rotor_thrust_n)
    n_base = samples
    s = s0
    times = []
    for k in range(n_base):
        start = clock()
        s = numpy_step(s, cmd, wrench, prm, dt)
        times.append(clock() - start)
        if k % 500 == 499:
            s = s0
    base_med, base_p99 = _percentiles(times)
    a = step(s0, m.rotor_thrust_n, wrench, prm, dt)
    b = numpy_step(s0, cmd, wrench, prm, dt)
    diff = max(
        abs(x - y)
        for fa, fb in zip(
            (a.p_ned_m, a.v_ned_m_s, a.q, a.rate_frd_rad_s, a.rotor_thrust_n),
            (b.p_ned_m, b.v_ned_m_s, b.q, b.rate_frd_rad_s, b.rotor_thrust_n),
        )
        for x, y in zip(fa, fb)
    )

    print(f"samples: {samples} each; python {sys.version.split()[0]}")
    print(f"physics step (RK4 + mixer + contact): median {step_med:7.2f} us  p99 {step_p99:7.2f} us")
    print(
        f"control tick (10 x rate PID + mixer + RK4 + contact): median {tick_med:7.1f} us  p99 {tick_p99:7.1f} us"
    )
    print(
        f"control tick (10 x RK4 + contact, px4 law at 250 Hz): median {px4_med:7.1f} us  p99 {px4_p99:7.1f} us"
        f"  (ratio px4 / pid tick {px4_med / tick_med:4.2f}x)"
    )
    for law in ("pid", "px4"):
        med, hi = ticks[f"{law} compiled"]
        print(
            f"control tick, {law} law, compiled (sitl/kernel.py): median {med:7.1f} us  p99 {hi:7.1f} us"
            f"  (interpreted / compiled {ticks[law][0] / med:4.1f}x, real-time factor {10_000.0 / med:6.1f}x)"
        )
    print(f"RK4 step alone (plain floats):        median {rk4_med:7.2f} us  p99 {rk4_p99:7.2f} us")
    print(f"numpy baseline step (RK4 only):       median {base_med:7.2f} us  p99 {base_p99:7.2f} us")
    print(f"real-time factor: physics {1000.0 / step_med:6.1f}x, control tick {10_000.0 / tick_med:6.1f}x")
    print(
        f"ratio numpy baseline / plain-float RK4: {base_med / rk4_med:5.1f}x (median), {base_p99 / rk4_p99:5.1f}x (p99)"
    )
    print(f"numpy and plain-float step agree to {diff:.1e}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 10_000)
