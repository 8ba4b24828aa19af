"""The compiled physics tick (sitl/kernel.py) gives the interpreted loop's floats, bit for bit.

Every case flies the same ticks twice from the same state and the same noise stream, once in a
compiled world and once in an interpreted one, and compares every result with ``==``: state,
controller memory, mixer result, contact events.  The cases cover what the kernel hands back to
the interpreted loop (contact with the deck, non-finite input), both rate laws, mixer
saturation, each kind of disturbance and a noiseless gyro.  Whole flights are compared in
tests/e2e/test_missions.py (``paper_again`` flies the interpreted kernel).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from missionfile import MissionFileError, loads
from sitl import kernel, mixer, ratecontrol
from sitl.autopilot_config import PhysicsKernel, load_shell, physics_compiled
from sitl.config import DisturbanceConfig, DisturbanceKind, PhysicsConfig, SensorConfig
from sitl.dynamics import VehicleState, quat_from_euler, rk4_step, step
from sitl.mixer import allocate_px4_floats, mix_floats
from sitl.platform import platform_state
from sitl.ratecontrol import RateLaw, make_rate_controller, pid_floats, px4_rate_floats
from sitl.world import (
    _clear_above,
    advance_rate_controlled,
    lowest_deck_top_z_m,
    make_world,
    px4_rate_config_for,
)

ROOT = Path(__file__).resolve().parents[2]

DISTURBANCES = {
    "off": DisturbanceConfig(kind=DisturbanceKind.OFF),
    "constant": DisturbanceConfig(),
    "sinusoidal": DisturbanceConfig(kind=DisturbanceKind.SINUSOIDAL),
}


def _controller(law: str, phys: PhysicsConfig):
    ctl = make_rate_controller(law, phys.vehicle.inertia_kg_m2)
    if ctl.law is RateLaw.PX4:
        ctl = dataclasses.replace(ctl, px4=px4_rate_config_for(phys))
    return ctl


def _fly(world, ctl, state, ticks: int, seed: int, *, sp_scale: float, thrust_n: float):
    """``ticks`` control ticks of 10 steps with a drawn rate setpoint per tick: every result."""
    rng = np.random.default_rng([seed, 1])
    draw = np.random.default_rng([seed, 2])
    cs, deficit, landed = ctl.initial_state(), (0.0, 0.0, 0.0), None
    out = []
    for i in range(ticks):
        sp = tuple(float(x) for x in draw.normal(0.0, sp_scale, 3))
        r = advance_rate_controlled(
            world, state, landed, ctl, cs, sp, thrust_n, i * 0.01, rng, 10, 0.001, deficit
        )
        state, cs, landed, deficit = r.state, r.ctl_state, r.landed, r.mixer.torque_deficit_frd_n_m
        out.append(r)
    return out


def _start(z_m: float, vz_m_s: float, seed: int, xy_m: tuple[float, float] = (0.1, -0.2)) -> VehicleState:
    draw = np.random.default_rng([seed, 3])
    roll, pitch, yaw = draw.normal(0.0, 0.1, 3)
    return VehicleState(
        (xy_m[0], xy_m[1], z_m),
        (float(draw.normal(0.0, 0.5)), float(draw.normal(0.0, 0.5)), vz_m_s),
        quat_from_euler(float(roll), float(pitch), float(yaw)),
        tuple(float(x) for x in draw.normal(0.0, 0.3, 3)),
        (2.0, 2.1, 1.9, 2.0),
    )


def _pair(phys: PhysicsConfig):
    return make_world(phys, compiled=True), make_world(phys)


@pytest.mark.parametrize("law", ["pid", "px4"])
@pytest.mark.parametrize("disturbance", sorted(DISTURBANCES))
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_free_flight_ticks_are_bit_identical(law, disturbance, seed):
    phys = dataclasses.replace(PhysicsConfig(), disturbances=DISTURBANCES[disturbance])
    compiled, interpreted = _pair(phys)
    ctl = _controller(law, phys)
    hover = compiled.params.weight_n
    state = _start(-3.0, 0.0, seed)
    a = _fly(compiled, ctl, state, 60, seed, sp_scale=0.5, thrust_n=hover)
    b = _fly(interpreted, ctl, state, 60, seed, sp_scale=0.5, thrust_n=hover)
    assert a == b
    assert a[-1].state != state


@pytest.mark.parametrize("law", ["pid", "px4"])
def test_saturated_mixer_ticks_are_bit_identical(law):
    phys = PhysicsConfig()
    compiled, interpreted = _pair(phys)
    ctl = _controller(law, phys)
    state = _start(-20.0, 0.0, 4)
    full = compiled.params.thrust_max_n
    a = _fly(compiled, ctl, state, 30, 4, sp_scale=8.0, thrust_n=0.97 * full)
    b = _fly(interpreted, ctl, state, 30, 4, sp_scale=8.0, thrust_n=0.97 * full)
    assert a == b
    assert any(r.mixer.saturated for r in a), "the case must reach the mixer's limits"


@pytest.mark.parametrize("law", ["pid", "px4"])
@pytest.mark.parametrize("vz_m_s", [0.3, 2.5])
def test_ticks_that_reach_the_deck_hand_over_to_the_contact_model_identically(law, vz_m_s):
    """Descending onto the deck: the kernel stops at the step that reaches it, the interpreted
    loop resolves the contact (a touchdown at 0.3 m/s, a crash at 2.5) and flies the rest."""
    phys = PhysicsConfig()
    compiled, interpreted = _pair(phys)
    ctl = _controller(law, phys)
    top_z = lowest_deck_top_z_m(compiled)
    deck = platform_state(phys.platform, 0.0).p_ned_m
    state = _start(top_z - phys.vehicle.feet_below_cog_m - 0.05, vz_m_s, 5, (deck[0], deck[1]))
    thrust = 0.9 * compiled.params.weight_n
    a = _fly(compiled, ctl, state, 30, 5, sp_scale=0.05, thrust_n=thrust)
    b = _fly(interpreted, ctl, state, 30, 5, sp_scale=0.05, thrust_n=thrust)
    assert a == b
    assert any(r.events for r in a), "the case must reach the deck"


def test_a_noiseless_gyro_is_bit_identical():
    phys = dataclasses.replace(PhysicsConfig(), sensors=SensorConfig(gyro_sigma_rad_s=0.0))
    compiled, interpreted = _pair(phys)
    ctl = _controller("pid", phys)
    state = _start(-3.0, 0.0, 6)
    hover = compiled.params.weight_n
    assert _fly(compiled, ctl, state, 20, 6, sp_scale=0.5, thrust_n=hover) == _fly(
        interpreted, ctl, state, 20, 6, sp_scale=0.5, thrust_n=hover
    )


def test_the_kernel_flies_whole_free_flight_ticks():
    """The pid kernel does all 10 steps of a tick in free flight (no silent fallback)."""
    phys = PhysicsConfig()
    world = make_world(phys, compiled=True)
    ctl = _controller("pid", phys)
    state = _start(-3.0, 0.0, 7)
    noise = np.random.default_rng(7).normal(0.0, 0.01, (10, 3))
    done, contact, after, _, _, mixer = kernel.pid_free_flight(
        world, state, ctl, ctl.initial_state(), (0.1, 0.0, 0.0), world.params.weight_n, noise, 0.0, 10, 0.001,
        (0.0, 0.0, 0.0),
    )  # fmt: skip
    assert (done, contact) == (10, False)
    assert after.p_ned_m != state.p_ned_m and mixer is not None


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_a_non_finite_setpoint_raises_the_interpreted_error(bad):
    phys = PhysicsConfig()
    compiled, interpreted = _pair(phys)
    ctl = _controller("pid", phys)
    state = _start(-3.0, 0.0, 8)
    messages = []
    for world in (compiled, interpreted):
        with pytest.raises(ValueError) as info:
            advance_rate_controlled(
                world, state, None, ctl, ctl.initial_state(), (bad, 0.0, 0.0), 10.0, 0.0,
                np.random.default_rng(1), 10, 0.001,
            )  # fmt: skip
        messages.append(str(info.value))
    assert messages[0] == messages[1]
    assert "not finite" in messages[0]


def test_the_compiled_start_imports_no_scipy_linalg_and_leaves_it_importable():
    """numba's BLAS probe would import scipy.linalg (0.39 CPU-s) at the first cache load."""
    code = (
        "import sys\n"
        "import numpy as np\n"
        "from sitl.config import PhysicsConfig\n"
        "from sitl.dynamics import VehicleState\n"
        "from sitl.ratecontrol import make_rate_controller\n"
        "from sitl.world import _clear_above, advance_rate_controlled, make_world\n"
        "phys = PhysicsConfig()\n"
        "w = make_world(phys, compiled=True)\n"
        "ctl = make_rate_controller('pid', phys.vehicle.inertia_kg_m2)\n"
        "s = VehicleState((0.0, 0.0, -3.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (2.0,) * 4)\n"
        "advance_rate_controlled(w, s, None, ctl, ctl.initial_state(), (0.0, 0.0, 0.0), 10.0, 0.0,\n"
        "                        np.random.default_rng(1), 10, 0.001)\n"
        "assert 'numba' in sys.modules\n"
        "print('scipy.linalg' in sys.modules)\n"
        "import scipy.linalg\n"
        "print(scipy.linalg.cython_blas.__name__)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["False", "scipy.linalg.cython_blas"]


def test_physics_kernel_is_a_sitl_key():
    assert load_shell(None).sitl.physics_kernel is PhysicsKernel.AUTO
    shell = load_shell(loads('[sitl]\nphysics_kernel = "interpreted"', "k.toml"))
    assert shell.sitl.physics_kernel is PhysicsKernel.INTERPRETED
    with pytest.raises(MissionFileError) as info:
        load_shell(loads('[sitl]\nphysics_kernel = "fast"', "k.toml"))
    assert str(info.value).startswith("k.toml: [sitl] physics_kernel")


def test_the_kernels_cache_key_covers_the_code_they_inline():
    """numba keys a cached kernel on its own file; the callees' fingerprint is a closure cell (which
    numba's key hashes), so an edit of any function they inline (in dynamics.py, mixer.py,
    ratecontrol.py) compiles them anew."""
    fingerprint = kernel._fingerprint(
        rk4_step, mix_floats, pid_floats, px4_rate_floats, ratecontrol._px4_integrated, allocate_px4_floats,
        mixer._desaturated, mixer._desat_gain, _clear_above,
    )  # fmt: skip
    for compiled in (kernel.pid_steps, kernel.px4_steps):
        cells = [c.cell_contents for c in compiled.py_func.__closure__ or ()]
        assert fingerprint in cells
    assert kernel._fingerprint(step, mix_floats, pid_floats) != kernel._fingerprint(
        rk4_step, mix_floats, pid_floats
    )


@pytest.mark.parametrize(
    ("kernel_key", "lockstep", "compiled"),
    [
        (PhysicsKernel.AUTO, False, True),  # real time: as long as someone flies
        (PhysicsKernel.AUTO, True, False),  # lockstep: short flights, where the start costs more
        (PhysicsKernel.COMPILED, True, True),
        (PhysicsKernel.COMPILED, False, True),
        (PhysicsKernel.INTERPRETED, False, False),
        (PhysicsKernel.INTERPRETED, True, False),
    ],
)
def test_auto_compiles_the_physics_in_real_time_only(kernel_key, lockstep, compiled):
    assert physics_compiled(kernel_key, lockstep) is compiled


def test_the_fingerprint_is_the_same_in_every_process():
    """The cache only hits if a new SITL process computes the same closure cell (string hashing
    is randomised per process; marshal's output follows reference counts: neither may leak in)."""
    code = "from sitl import kernel; print(kernel._CALLEES)"
    seen = set()
    for seed in ("1", "2", "random"):
        proc = subprocess.run(
            [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
            env={**os.environ, "PYTHONPATH": str(ROOT), "PYTHONHASHSEED": seed},
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        seen.add(proc.stdout.strip())
    assert seen == {kernel._CALLEES}


_WITHOUT_NUMBA = (
    "import logging, sys\n"
    "sys.modules['numba'] = None  # as on a machine where numba does not import\n"
    "logging.basicConfig(level=logging.WARNING)\n"
    "from sitl.autopilot_config import AutopilotConfig, PhysicsKernel\n"
    "from sitl.config import PhysicsConfig\n"
    "from sitl.flightcontrol import make_flight_control\n"
    "from sitl.params import make_store, sitl_param_specs\n"
    "phys, cfg = PhysicsConfig(), AutopilotConfig()\n"
    "store = make_store(sitl_param_specs(cfg, phys))\n"
    "fc = make_flight_control(phys, cfg, store, 1, PhysicsKernel[sys.argv[1]], lockstep=False)\n"
    "print('compiled' if fc.world.compiled else 'interpreted')\n"
)


@pytest.mark.parametrize(
    ("kernel_name", "outcome"), [("AUTO", "interpreted"), ("INTERPRETED", "interpreted"), ("COMPILED", None)]
)
def test_without_numba_auto_runs_interpreted_and_compiled_is_refused(kernel_name, outcome):
    proc = subprocess.run(
        [sys.executable, "-c", _WITHOUT_NUMBA, kernel_name], cwd=ROOT, capture_output=True, text=True,
        timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)},
    )  # fmt: skip
    if outcome is None:
        assert proc.returncode != 0
        assert 'physics_kernel = "compiled" needs numba' in proc.stderr
        assert 'set "interpreted" or "auto"' in proc.stderr
    else:
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.split() == [outcome]
        assert ("numba does not import" in proc.stderr) is (kernel_name == "AUTO")
