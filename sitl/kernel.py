"""The compiled physics tick: the free-flight steps of the inner loop as one numba call.

The SITL integrates 10 physics steps per 10 ms control tick.  With the pid law each step runs
the law (sitl/ratecontrol.py :func:`~sitl.ratecontrol.pid_floats`), the mixer
(sitl/mixer.py :func:`~sitl.mixer.mix_floats`) and the RK4 step of (11)-(12)
(sitl/dynamics.py :func:`~sitl.dynamics.rk4_step`); the px4 law samples the gyro at 250 Hz
(:func:`~sitl.ratecontrol.px4_rate_floats`, :func:`~sitl.mixer.allocate_px4_floats`, SIH's motor
lag) and holds its command over the RK4 steps between.  Interpreted, a tick is 200-240 us,
half the SITL's tick without the camera (docs/RESULTS.md, session 7).  This module compiles those same
functions, unchanged, with numba (``njit``, no fastmath: IEEE operations in the source's order,
libm's ``exp`` and ``sqrt``), so a compiled step gives the interpreted step's floats bit for bit
and a flight is byte-identical either way (tests/sitl/test_kernel.py checks both, step by step
and over whole flights).

Only free flight is compiled: a kernel stops after the first step that ends with the CoG or
the feet at or below the deck top's height (:func:`sitl.world._clear_above`), before any step whose
inputs are not finite, and hands the rest of the tick back to the interpreted loop in
sitl/world.py, which resolves contact and raises the errors it always raised.

Compiled code is cached on disk (numba's ``cache=True``: ``__pycache__`` beside the sources,
or numba's user-wide cache when that is read-only; the first compilation on a machine takes a few
seconds).  A SITL start after the first pays ``import numba`` and the cache load, 0.5-0.8 CPU-s,
which a flight earns back after 30-40 simulated seconds: so ``[sitl] physics_kernel = "auto"``
compiles in real time and not in lockstep (sitl/autopilot_config.py ``physics_compiled``), and
this module is imported only when the physics is compiled.
"""

from __future__ import annotations

import functools
import hashlib
import operator
import sys
import types
from collections.abc import Callable
from typing import Any

import numba
import numba.extending
import numpy as np

from sitl import mixer, ratecontrol
from sitl.config import DisturbanceConfig, DisturbanceKind
from sitl.disturbances import disturbance_at
from sitl.dynamics import DynamicsParams, Rotor4, Vec3, VehicleState, _new_state, rk4_step
from sitl.mixer import MixerResult, Px4Allocation, _new_result, allocate_px4_floats, mix_floats
from sitl.ratecontrol import (
    Px4Coeffs,
    Px4LoopState,
    RateController,
    RateControlState,
    pid_floats,
    px4_rate_floats,
)
from sitl.ratecontrol import _new_state as _new_ctl_state
from sitl.world import World, _clear_above, lowest_deck_top_z_m


def _load_numba_cpu_target() -> None:
    """Load numba's array support without its BLAS probe.

    At its first compilation or cache load numba imports ``numba.np.arraymath``, which probes for
    BLAS by importing ``scipy.linalg`` (0.39 CPU-s measured, more than the cache load itself).
    These kernels use no linear algebra and the SITL imports no scipy, so the probe is answered
    "not installed" while that module loads (an import of a ``None`` entry in ``sys.modules``
    fails at once), and the entry is removed again: a later ``import scipy.linalg`` is normal.
    """
    probe = "scipy.linalg.cython_blas"
    if probe in sys.modules or "numba.np.arraymath" in sys.modules:
        return
    sys.modules[probe] = None  # type: ignore[assignment]
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        del sys.modules[probe]


_load_numba_cpu_target()
# IEEE operations in the source's order; the GIL held (a release per call would offer it to the
# camera's render thread in the middle of a tick)
_jit = numba.njit(cache=True, fastmath=False)
# the helpers the px4 functions call by name: compiled where jitted code calls them, left as they
# are for the interpreted callers (numba's register_jitable)
for _helper in (ratecontrol._px4_integrated, mixer._desaturated, mixer._desat_gain):
    numba.extending.register_jitable(_helper)
_rk4 = _jit(rk4_step)
_mix = _jit(mix_floats)
_pid = _jit(pid_floats)
_px4_rate = _jit(px4_rate_floats)
_alloc = _jit(allocate_px4_floats)
_clear = _jit(_clear_above)


@_jit
def _finite3(a: tuple[float, float, float]) -> bool:
    return (a[0] - a[0]) == 0.0 and (a[1] - a[1]) == 0.0 and (a[2] - a[2]) == 0.0


@_jit
def _step_row(hot, cmd, t, wr, p, v, q, w, dt):
    """One RK4 step under the disturbance row ``wr`` (f_D FRD, tau_w, f_D NED, as wrench_table lays it)."""
    return _rk4(
        hot, cmd, t, (wr[0], wr[1], wr[2]), (wr[3], wr[4], wr[5]), (wr[6], wr[7], wr[8]), p, v, q, w, dt
    )


def _pid_kernel(callees: str):
    """The pid kernel: a closure over ``callees``, the fingerprint of the code it calls.

    numba's cache key for a function is its own bytecode, closure cells and this file's
    timestamp: a change to :func:`~sitl.dynamics.rk4_step` (another file) would leave a kernel
    that inlined the old one valid in the cache.  The fingerprint in a closure cell makes it part
    of the key, so such a change compiles the kernels anew.
    """

    @_jit
    def pid_steps(
        hot, kp, ki_s2, kd, kff, i_lim, d_cutoff_hz, ff_tau_s, gyroscopic, inertia,
        st_i, st_d, prev, has_prev, has_filt, sp_filt, sp, thrust_n, deficit,
        hi, arm_m, yaw_k, noise, wrench, p, v, q, w, t, feet_m, top_z, dt,
    ):  # fmt: skip
        """Up to ``len(noise)`` steps of sitl.world.advance_rate_controlled's pid loop in free flight.

        ``prev`` is the previous step's measured rate when ``has_prev``, ``sp_filt`` the reference
        model's state when ``has_filt``.  ``noise[k]`` is step k's gyro noise, ``wrench[k]`` its disturbance (f_D FRD, tau_w, f_D NED).
        Returns (steps done, contact due after the last of them, p, v, q, w, t, integral,
        filtered derivative, previous measurement, filtered setpoint, has_filt, deficit, and the
        last step's mixer outputs: u1..u4, T, L, M, N achieved, saturated).
        """
        callees  # noqa: B018 (a closure cell: part of numba's cache key)
        n = noise.shape[0]
        done = 0
        contact = False
        mixed = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False)
        if not (_finite3(sp) and (thrust_n - thrust_n) == 0.0):
            n = 0
        for k in range(n):
            meas = (w[0] + noise[k, 0], w[1] + noise[k, 1], w[2] + noise[k, 2])
            if not _finite3(meas):
                break
            if not has_prev:
                prev = meas  # the first step's derivative is zero
            st_i, st_d, f, torque = _pid(
                kp, ki_s2, kd, kff, i_lim, d_cutoff_hz, ff_tau_s, gyroscopic, inertia,
                st_i, st_d, prev, has_filt, sp_filt, sp, meas, dt, deficit,
            )  # fmt: skip
            if not _finite3(torque):
                break  # the interpreted step raises the mixer's error
            prev, sp_filt, has_prev, has_filt = meas, f, True, True
            mixed = _mix(thrust_n, torque[0], torque[1], torque[2], hi, arm_m, yaw_k)
            u = (mixed[0], mixed[1], mixed[2], mixed[3])
            deficit = (torque[0] - mixed[5], torque[1] - mixed[6], torque[2] - mixed[7])
            p, v, q, w, t = _step_row(hot, u, t, wrench[k], p, v, q, w, dt)
            done = k + 1
            if not _clear(p, q, feet_m, top_z):
                contact = True
                break
        return done, contact, p, v, q, w, t, st_i, st_d, prev, sp_filt, has_filt, deficit, mixed

    return pid_steps


def _px4_kernel(callees: str):
    """The px4 kernel, a closure over ``callees`` (see :func:`_pid_kernel`)."""

    @_jit
    def px4_steps(
        hot, dt_rate, has_lpf, lpf, alpha_d, alpha_yaw, kp, ki, kd, kff, int_lim, mix, effect,
        d, rate_filt, acc, integral, yaw, sat_pos, sat_neg, actuator, started, mo, cmd,
        countdown, every, has_noise, noise, sp, thrust_norm, is_landed, hi, alpha_m,
        wrench, p, v, q, w, t, feet_m, top_z, dt,
    ):  # fmt: skip
        """sitl.world.advance_px4's loop in free flight: a gyro sample through the px4 rate step and
        PX4's allocation whenever ``countdown`` reaches 0, the motors' discrete lag, RK4 steps with
        the command held.  Stops after the first step that reaches the deck height, or before a
        sample whose torque or thrust is not finite (the interpreted loop then raises).

        Returns (steps done, contact due after the last, p, v, q, w, t, the loop state: d,
        rate_filt, acc, integral, yaw, sat_pos, sat_neg, actuator, started, mo, cmd, countdown,
        gyro samples used).
        """
        callees  # noqa: B018
        n = wrench.shape[0]
        step_i = 0
        j = 0
        contact = False
        while step_i < n:
            if countdown == 0:
                g = w
                if has_noise:
                    g = (w[0] + noise[j, 0], w[1] + noise[j, 1], w[2] + noise[j, 2])
                d2, rate2, acc2, int2, yaw2, torque = _px4_rate(
                    dt_rate, has_lpf, lpf, alpha_d, alpha_yaw, kp, ki, kd, kff, int_lim, d, rate_filt, acc,
                    integral, yaw, sat_pos, sat_neg, started, sp, g, is_landed,
                )  # fmt: skip
                if not (_finite3(torque) and (thrust_norm - thrust_norm) == 0.0):
                    break  # the interpreted sample raises the allocation's error
                j += 1
                d, rate_filt, acc, integral, yaw, started = d2, rate2, acc2, int2, yaw2, True
                u, unalloc = _alloc(mix, effect, thrust_norm, torque[0], torque[1], torque[2])
                sat_pos = (unalloc[0] > 1e-6, unalloc[1] > 1e-6, unalloc[2] > 1e-6)
                sat_neg = (unalloc[0] < -1e-6, unalloc[1] < -1e-6, unalloc[2] < -1e-6)
                actuator = u
                mo = (
                    mo[0] + alpha_m * (u[0] - mo[0]),
                    mo[1] + alpha_m * (u[1] - mo[1]),
                    mo[2] + alpha_m * (u[2] - mo[2]),
                    mo[3] + alpha_m * (u[3] - mo[3]),
                )
                cmd = (mo[0] * hi, mo[1] * hi, mo[2] * hi, mo[3] * hi)
                countdown = every
            wr = wrench[step_i]
            p, v, q, w, t = _step_row(hot, cmd, t, wr, p, v, q, w, dt)
            countdown -= 1
            step_i += 1
            if not _clear(p, q, feet_m, top_z):
                contact = True
                break
        return (
            step_i, contact, p, v, q, w, t, d, rate_filt, acc, integral, yaw, sat_pos, sat_neg, actuator,
            started, mo, cmd, countdown, j,
        )  # fmt: skip

    return px4_steps


def _fingerprint(*funcs: object) -> str:
    """SHA-256 of what the functions compute: each code object's bytecode, names and constants
    (nested code objects in turn).  Not ``marshal.dumps``, whose output follows reference counts,
    and not line numbers: a kernel is compiled anew when a callee changes, not when it moves."""
    h = hashlib.sha256()

    def feed(code: types.CodeType) -> None:
        h.update(code.co_code)
        h.update(repr((code.co_names, code.co_varnames, code.co_freevars)).encode())
        for const in code.co_consts:
            if isinstance(const, types.CodeType):
                feed(const)
            elif isinstance(const, frozenset):  # (its order follows the string hash seed)
                h.update(repr(sorted(map(repr, const))).encode())
            else:
                h.update(repr(const).encode())

    for f in funcs:
        feed(f.__code__)  # type: ignore[attr-defined]
    return h.hexdigest()


_CALLEES = _fingerprint(
    rk4_step,
    mix_floats,
    pid_floats,
    px4_rate_floats,
    ratecontrol._px4_integrated,
    allocate_px4_floats,
    mixer._desaturated,
    mixer._desat_gain,
    _clear_above,
)
pid_steps, px4_steps = _pid_kernel(_CALLEES), _px4_kernel(_CALLEES)


def wrench_table(world: World, t_s: float, n: int, dt_s: float) -> np.ndarray:
    """The (n, 9) disturbances of a tick's steps at their midpoints ``t_s + k dt_s + dt_s / 2``,
    as the interpreted loop evaluates them: f_D FRD, tau_w, f_D NED.  A disturbance that does not
    depend on t is tabled once per configuration."""
    cfg = world.cfg.disturbances
    if cfg.kind is DisturbanceKind.SINUSOIDAL:
        rows = [disturbance_at(cfg, t_s + k * dt_s + 0.5 * dt_s) for k in range(n)]
        return np.array([(*x.force_frd_n, *x.torque_frd_n_m, *x.force_ned_n) for x in rows], dtype=np.float64)
    return _remembered(("wrench", n), (cfg,), lambda: _constant_table(cfg, n))


def _constant_table(cfg: DisturbanceConfig, n: int) -> np.ndarray:
    x = disturbance_at(cfg, 0.0)
    return np.tile(np.array((*x.force_frd_n, *x.torque_frd_n_m, *x.force_ned_n), dtype=np.float64), (n, 1))


_REMEMBERED: dict[tuple[object, ...], tuple[tuple[object, ...], Any]] = {}


def _remembered(tag: tuple[object, ...], owners: tuple[object, ...], build: Callable[[], Any]) -> Any:
    """``build()``, kept for these very ``owners`` (by identity: hashing the frozen configs every
    tick would cost more than the call saves); ``tag`` tells the uses apart."""
    key = (*tag, *map(id, owners))
    hit = _REMEMBERED.get(key)
    if hit is None or not all(map(operator.is_, hit[0], owners)):
        if len(_REMEMBERED) > 64:
            _REMEMBERED.clear()
        hit = _REMEMBERED[key] = (owners, build())
    return hit[1]


@functools.cache
def _zero_noise(n: int) -> np.ndarray:
    """The noise rows of a noiseless gyro (read only)."""
    return np.zeros((n, 3))


def _f3(x: tuple[float, float, float]) -> tuple[float, float, float]:
    return (float(x[0]), float(x[1]), float(x[2]))


def _f4(x: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    return (float(x[0]), float(x[1]), float(x[2]), float(x[3]))


def _pid_consts(ctl: RateController, world: World) -> tuple:
    """pid_steps' constant arguments as floats (a mission's integers would compile anew)."""

    def build() -> tuple:
        cfg, prm = ctl.pid, world.params
        return (
            tuple(float(x) for x in prm.hot), _f3(cfg.kp_s), _f3(cfg.ki_s2), _f3(cfg.kd_s), _f3(cfg.kff),
            _f3(cfg.integrator_limit_n_m), float(cfg.d_cutoff_hz), float(cfg.ff_tau_s), bool(cfg.gyroscopic),
            _f3(ctl.inertia_kg_m2), float(prm.rotor_max_n), float(prm.arm_length_m),
            float(prm.yaw_moment_per_thrust_m), float(world.cfg.vehicle.feet_below_cog_m),
            float(lowest_deck_top_z_m(world)),
        )  # fmt: skip

    return _remembered(("pid",), (ctl, world), build)


def pid_free_flight(
    world: World,
    state: VehicleState,
    ctl: RateController,
    ctl_state: RateControlState,
    rate_sp_frd_rad_s: Vec3,
    thrust_n: float,
    noise: np.ndarray | None,
    t_s: float,
    n: int,
    dt_s: float,
    deficit: Vec3,
) -> tuple[int, bool, VehicleState, RateControlState, Vec3, MixerResult | None]:
    """:func:`pid_steps` on the inner loop's objects, for a tick of ``n`` steps from ``t_s``:
    (steps done, contact due after the last, state, controller state, mixer deficit, the last
    step's mixer result or None if none ran).  ``noise``: the tick's (n, 3) gyro noise, or None.
    """
    if noise is None:
        noise = _zero_noise(n)
    hot, kp, ki, kd, kff, i_lim, d_hz, ff_tau, gyro, inertia, hi, arm, yaw_k, feet_m, top_z = _pid_consts(
        ctl, world
    )
    prev = ctl_state.prev_meas_rad_s
    sp_filt = ctl_state.sp_filt_rad_s
    (done, contact, p, v, q, w, t, st_i, st_d, prev, sp_filt, _, deficit, mixed) = pid_steps(
        hot, kp, ki, kd, kff, i_lim, d_hz, ff_tau, gyro, inertia,
        _f3(ctl_state.integral_rad), _f3(ctl_state.d_filt_rad_s2), _f3(prev) if prev is not None else _ZERO3,
        prev is not None, sp_filt is not None, _f3(sp_filt) if sp_filt is not None else _ZERO3,
        _f3(rate_sp_frd_rad_s), float(thrust_n), _f3(deficit), hi, arm, yaw_k,
        noise, wrench_table(world, t_s, n, dt_s), _f3(state.p_ned_m), _f3(state.v_ned_m_s), _f4(state.q),
        _f3(state.rate_frd_rad_s), _f4(state.rotor_thrust_n), feet_m, top_z, float(dt_s),
    )  # fmt: skip
    if done == 0:
        return 0, False, state, ctl_state, deficit, None
    u1, u2, u3, u4, t_ach, l_ach, m_ach, n_ach, saturated = mixed
    return (
        done,
        contact,
        _new_state(p, v, q, w, t),
        _new_ctl_state(st_i, st_d, prev, sp_filt, ctl_state.tau_hat_n_m),
        deficit,
        _new_result((u1, u2, u3, u4), t_ach, (l_ach, m_ach, n_ach), deficit, saturated),
    )


_ZERO3 = (0.0, 0.0, 0.0)


def _px4_consts(k: Px4Coeffs, params: DynamicsParams, world: World, alloc: Px4Allocation) -> tuple:
    """px4_steps' constant arguments as floats."""

    def build() -> tuple:
        lpf = k.lpf
        return (
            tuple(float(x) for x in params.hot), float(k.dt_s), lpf is not None,
            tuple(float(x) for x in lpf) if lpf is not None else (0.0,) * 5, float(k.alpha_d),
            float(k.alpha_yaw), _f3(k.kp), _f3(k.ki), _f3(k.kd), _f3(k.kff), _f3(k.int_lim),
            tuple(_f4(r) for r in alloc.mix), tuple(_f4(r) for r in alloc.effect),
            float(world.cfg.vehicle.feet_below_cog_m), float(lowest_deck_top_z_m(world)),
        )  # fmt: skip

    return _remembered(("px4",), (k, params, world, alloc), build)


def px4_free_flight(
    world: World,
    params: DynamicsParams,
    k: Px4Coeffs,
    alloc: Px4Allocation,
    pst: Px4LoopState,
    state: VehicleState,
    rate_sp_frd_rad_s: Vec3,
    thrust_norm: float,
    noise: np.ndarray | None,
    wrench: np.ndarray,
    countdown: int,
    every: int,
    mo: tuple[float, ...],
    cmd: Rotor4,
    is_landed: bool,
    dt_s: float,
) -> tuple[int, bool, VehicleState, Px4LoopState, int, int, tuple[float, ...], Rotor4]:
    """:func:`px4_steps` on the inner loop's objects, ``params`` the instant-motor dynamics:
    (steps done, contact due after the last, state, loop state, countdown, gyro samples used,
    motor outputs, rotor command)."""
    hot, dt_rate, has_lpf, lpf, alpha_d, alpha_yaw, kp, ki, kd, kff, int_lim, mix, effect, feet_m, top_z = (
        _px4_consts(k, params, world, alloc)
    )
    has_noise = noise is not None
    if noise is None:
        noise = _zero_noise(1)  # (not read: has_noise is False)
    sp = _f3(rate_sp_frd_rad_s)
    (done, contact, p, v, q, w, t, d, rate_filt, acc, integral, yaw, sat_pos, sat_neg, actuator, started,
     mo_out, cmd_out, countdown_out, used) = px4_steps(
        hot, dt_rate, has_lpf, lpf, alpha_d, alpha_yaw, kp, ki, kd, kff, int_lim, mix, effect,
        tuple(float(x) for x in pst.lpf_delay), _f3(pst.rate_filt_rad_s), _f3(pst.accel_filt_rad_s2),
        _f3(pst.integral), float(pst.yaw_torque), tuple(bool(x) for x in pst.sat_positive),
        tuple(bool(x) for x in pst.sat_negative), _f4(pst.actuator), bool(pst.started), tuple(float(x) for x in mo), _f4(cmd),
        int(countdown), int(every), has_noise, noise, sp, float(thrust_norm), bool(is_landed),
        float(params.rotor_max_n), float(min(1.0, k.dt_s / world.params.motor_time_constant_s)),
        wrench, _f3(state.p_ned_m), _f3(state.v_ned_m_s), _f4(state.q), _f3(state.rate_frd_rad_s),
        _f4(state.rotor_thrust_n), feet_m, top_z, float(dt_s),
    )  # fmt: skip
    if done == 0:
        return 0, False, state, pst, countdown, 0, mo, cmd
    if used:
        pst = Px4LoopState(d, rate_filt, acc, integral, yaw, sat_pos, sat_neg, actuator, 0, started, mo_out)
    return done, contact, _new_state(p, v, q, w, t), pst, countdown_out, used, mo_out, cmd_out


def warm_up(world: World) -> None:
    """Load (or, the first time on a machine, compile and cache) the kernels for the argument types
    the SITL calls them with: one tick of each rate law from a hover 10 m above the deck, on a
    generator of its own, so that the cost falls at start-up, not in the first ticks."""
    from sitl.ratecontrol import make_rate_controller
    from sitl.world import advance_rate_controlled, px4_rate_config_for

    top = lowest_deck_top_z_m(world)
    hover = VehicleState(
        (0.0, 0.0, top - 10.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0,) * 4
    )
    inertia = world.params.inertia_kg_m2
    for ctl in (
        make_rate_controller("pid", inertia),
        make_rate_controller("px4", inertia, px4=px4_rate_config_for(world.cfg)),
    ):
        advance_rate_controlled(
            world, hover, None, ctl, ctl.initial_state(), (0.0, 0.0, 0.0), world.params.weight_n, 0.0,
            np.random.default_rng(0), 10, 0.001,
        )  # fmt: skip
