"""The px4 rate law, allocation and airframe preset as specifications (docs/PX4-INNER-LOOP.md).

``px4_rate_step`` is hand-unrolled over the axes for speed; :class:`ReferenceRateLoop` below is
the readable restatement of PX4's structure (one LowPassFilter2p, AlphaFilter and RateControl
object per axis) that it must equal to rounding.
"""

from __future__ import annotations

import cmath
import json
import math

import numpy as np
import pytest

from sitl.autopilot_config import AutopilotConfig
from sitl.config import Airframe, PhysicsConfig, VehicleConfig, vehicle_for_airframe
from sitl.flightcontrol import FlightControl
from sitl.mixer import allocate_px4, px4_allocation
from sitl.params import make_store, set_param, sitl_param_specs
from sitl.ratecontrol import (
    Px4LoopState,
    Px4RateConfig,
    alpha_filter_gain,
    lpf2p_coeffs,
    px4_coeffs,
    px4_rate_step,
)
from tests.sitl.px4_replay import FIXTURES

RECORDED = {k: v["value"] for k, v in json.loads((FIXTURES / "params.json").read_text())["params"].items()}


# ------------------------------------------------------------------------- the reference
class Lpf2p:
    """PX4 math::LowPassFilter2p, direct form II, reset to the first sample."""

    def __init__(self, fs: float, fc: float) -> None:
        self.c = lpf2p_coeffs(fs, fc)
        self.d1 = self.d2 = None

    def apply(self, x: float) -> float:
        if self.c is None:
            return x
        b0, b1, b2, a1, a2 = self.c
        if self.d1 is None:
            self.d1 = self.d2 = x / (b0 + b1 + b2)
        d0 = x - self.d1 * a1 - self.d2 * a2
        y = d0 * b0 + self.d1 * b1 + self.d2 * b2
        self.d2, self.d1 = self.d1, d0
        return y


class Alpha:
    """PX4 AlphaFilter."""

    def __init__(self, dt: float, fc: float) -> None:
        self.a = alpha_filter_gain(dt, fc)
        self.y = None

    def update(self, x: float) -> float:
        self.y = x if self.y is None else self.y + self.a * (x - self.y)
        return self.y


class ReferenceRateLoop:
    """VehicleAngularVelocity + RateControl + the yaw torque filter, one axis at a time."""

    def __init__(self, cfg: Px4RateConfig) -> None:
        fs = cfg.loop_rate_hz
        self.dt = 1.0 / fs
        self.lpf = [Lpf2p(fs, cfg.IMU_GYRO_CUTOFF) for _ in range(3)]
        self.dlpf = [Alpha(self.dt, cfg.IMU_DGYRO_CUTOFF) for _ in range(3)]
        self.prev = [None] * 3
        self.yaw = Alpha(self.dt, cfg.MC_YAW_TQ_CUTOFF)
        names = ("ROLL", "PITCH", "YAW")
        g = lambda ax, s: getattr(cfg, f"MC_{names[ax]}RATE_{s}")  # noqa: E731
        self.p = [g(a, "K") * g(a, "P") for a in range(3)]
        self.i = [g(a, "K") * g(a, "I") for a in range(3)]
        self.d = [g(a, "K") * g(a, "D") for a in range(3)]
        self.ff = [g(a, "FF") for a in range(3)]
        self.lim = [cfg.MC_RR_INT_LIM, cfg.MC_PR_INT_LIM, cfg.MC_YR_INT_LIM]
        self.integral = [0.0, 0.0, 0.0]

    def step(self, sp, gyro, landed=False, sat_pos=(False,) * 3, sat_neg=(False,) * 3):
        torque = []
        for ax in range(3):
            rate = self.lpf[ax].apply(gyro[ax])
            prev = rate if self.prev[ax] is None else self.prev[ax]
            accel = self.dlpf[ax].update((rate - prev) / self.dt)
            self.prev[ax] = rate
            e = sp[ax] - rate
            torque.append(self.p[ax] * e + self.integral[ax] - self.d[ax] * accel + self.ff[ax] * sp[ax])
            if not landed:
                if sat_pos[ax]:
                    e = min(e, 0.0)
                if sat_neg[ax]:
                    e = max(e, 0.0)
                f = max(0.0, 1.0 - (e / math.radians(400.0)) ** 2)
                v = self.integral[ax] + f * self.i[ax] * e * self.dt
                self.integral[ax] = min(max(v, -self.lim[ax]), self.lim[ax])
        torque[2] = self.yaw.update(torque[2])
        return torque


@pytest.mark.parametrize(
    "cfg",
    [
        Px4RateConfig(),
        Px4RateConfig(MC_ROLLRATE_FF=0.1, MC_YAWRATE_D=0.001, MC_PITCHRATE_K=1.5, IMU_GYRO_CUTOFF=0.0),
    ],
)
def test_px4_rate_step_equals_the_readable_reference(cfg) -> None:
    rng = np.random.default_rng(7)
    k = px4_coeffs(cfg)
    ref = ReferenceRateLoop(cfg)
    st = Px4LoopState()
    for n in range(600):
        sp = tuple(rng.normal(0.0, 2.0, 3)) if n % 50 == 0 else sp  # noqa: F821 (held setpoint)
        gyro = tuple(rng.normal(0.0, 1.0, 3))
        sat = (n % 7 == 0, False, n % 5 == 0)
        st = Px4LoopState(*[getattr(st, f) for f in ("lpf_delay", "rate_filt_rad_s", "accel_filt_rad_s2",
                                                      "integral", "yaw_torque")],
                          sat, (False, n % 3 == 0, False), st.actuator, 0, st.started, st.motor)  # fmt: skip
        st, torque = px4_rate_step(k, st, sp, gyro, landed=n < 20)
        expect = ref.step(sp, gyro, landed=n < 20, sat_pos=sat, sat_neg=(False, n % 3 == 0, False))
        np.testing.assert_allclose(torque, expect, rtol=1e-12, atol=1e-12)
    assert max(abs(x) for x in st.integral) <= 0.3 + 1e-12


def test_gyro_filter_is_a_butterworth_at_its_cutoff() -> None:
    """|H| = 1 at DC and 1/sqrt(2) at IMU_GYRO_CUTOFF (bilinear transform with prewarping)."""
    b0, b1, b2, a1, a2 = lpf2p_coeffs(250.0, 40.0)

    def gain(f_hz: float) -> float:
        z = cmath.exp(-2j * math.pi * f_hz / 250.0)
        return abs((b0 + b1 * z + b2 * z * z) / (1.0 + a1 * z + a2 * z * z))

    assert gain(0.0) == pytest.approx(1.0, abs=1e-12)
    assert gain(40.0) == pytest.approx(math.sqrt(0.5), abs=1e-9)
    assert lpf2p_coeffs(250.0, 0.0) is None and lpf2p_coeffs(250.0, 130.0) is None
    assert alpha_filter_gain(0.004, 2.0) == pytest.approx(0.004 / (0.004 + 1.0 / (4.0 * math.pi)))


# ------------------------------------------------------------------------- allocation
def test_allocation_is_pxs_normalised_quad_x_mix() -> None:
    """PX4's normalisation of the CA_ROTOR geometry gives the classic quad X mix."""
    mix = np.array(px4_allocation().mix)
    h = math.sqrt(0.5)
    expect = np.array([[-h, h, 1, 1], [h, -h, 1, 1], [h, h, -1, 1], [-h, -h, -1, 1]])
    np.testing.assert_allclose(mix, expect, atol=1e-9)


def test_allocation_within_range_is_exact() -> None:
    u, unalloc = allocate_px4(px4_allocation(), 0.5, (0.1, -0.05, 0.08))
    assert all(0.0 <= x <= 1.0 for x in u)
    assert sum(u) / 4.0 == pytest.approx(0.5)
    np.testing.assert_allclose(unalloc, 0.0, atol=1e-9)


def test_allocation_gives_up_yaw_first_and_never_raises_thrust() -> None:
    alloc = px4_allocation()
    # high thrust: thrust is reduced to keep roll, and yaw cannot be had in full
    u, unalloc = allocate_px4(alloc, 0.95, (0.2, 0.0, 0.5))
    assert max(u) <= 1.0 and sum(u) / 4.0 < 0.95
    assert abs(unalloc[0]) < 1e-9 and unalloc[2] > 0.0
    # low thrust, airmode off: roll is cut rather than thrust raised
    u, unalloc = allocate_px4(alloc, 0.05, (0.3, 0.0, 0.0))
    assert min(u) >= 0.0 and sum(u) / 4.0 <= 0.05 + 1e-9
    assert unalloc[0] > 0.0
    with pytest.raises(ValueError, match="not finite"):
        allocate_px4(alloc, math.nan, (0.0, 0.0, 0.0))


# ------------------------------------------------------------------------- airframe and params
def test_px4_sih_airframe_is_the_recorded_sih() -> None:
    phys = PhysicsConfig(vehicle=vehicle_for_airframe("px4-sih"))
    s = make_store(sitl_param_specs(AutopilotConfig(), phys))
    for name in ("SIH_MASS", "SIH_IXX", "SIH_IYY", "SIH_IZZ", "SIH_T_MAX", "SIH_Q_MAX", "SIH_L_ROLL",
                 "SIH_L_PITCH", "SIH_KDV", "SIH_KDW", "SIH_T_TAU"):  # fmt: skip
        assert s[name] == pytest.approx(RECORDED[name], rel=1e-6), name
    for name in ("MC_ROLLRATE_P", "MC_ROLLRATE_I", "MC_ROLLRATE_D", "MC_PITCHRATE_P", "MC_YAWRATE_P",
                 "MC_YAWRATE_I", "MC_RR_INT_LIM", "MC_YR_INT_LIM", "MC_YAW_TQ_CUTOFF", "IMU_GYRO_CUTOFF",
                 "IMU_DGYRO_CUTOFF", "IMU_GYRO_RATEMAX"):  # fmt: skip
        assert s[name] == pytest.approx(RECORDED[name], rel=1e-6), name
    assert s["MPC_THR_HOVER"] == pytest.approx(0.49, abs=0.001)  # the recorded physical hover thrust


def test_mission_keys_override_the_airframe_preset() -> None:
    from missionfile import MissionFileError, loads
    from sitl.config import load_physics

    v = load_physics(loads('[vehicle]\nairframe = "px4-sih"\nmass_kg = 1.2\n')).vehicle
    assert v.airframe is Airframe.PX4_SIH and v.mass_kg == 1.2 and v.rotational_drag_n_m_s == 0.025
    assert load_physics(None).vehicle == VehicleConfig()  # "paper" is the default
    with pytest.raises(MissionFileError, match="airframe"):
        load_physics(loads('[vehicle]\nairframe = "x500"\n'))


def test_rate_parameters_change_live() -> None:
    phys = PhysicsConfig(vehicle=vehicle_for_airframe("px4-sih"))
    cfg = AutopilotConfig()
    store = make_store(sitl_param_specs(cfg, phys))
    fc = FlightControl(phys, cfg, store)
    assert fc.rate_ctl.px4 == Px4RateConfig()
    store, _ = set_param(store, "MC_YAWRATE_P", 0.3)
    store, _ = set_param(store, "IMU_GYRO_CUTOFF", 60.0)
    fc.set_params(store)
    assert pytest.approx(0.3) == fc.rate_ctl.px4.MC_YAWRATE_P
    assert px4_coeffs(fc.rate_ctl.px4).lpf == lpf2p_coeffs(250.0, 60.0)


def test_the_rate_law_defaults_to_the_airframes() -> None:
    """px4 on the px4-sih airframe; pid on the paper airframe until the companion's OFFBOARD
    entry is gentler (docs/PX4-INNER-LOOP.md); an explicit [autopilot] rate_controller wins."""
    from sitl.autopilot_config import RateControllerKind, rate_controller_for

    assert rate_controller_for(AutopilotConfig(), Airframe.PX4_SIH) is RateControllerKind.PX4
    assert rate_controller_for(AutopilotConfig(), Airframe.PAPER) is RateControllerKind.PID
    explicit = AutopilotConfig(rate_controller=RateControllerKind.PX4)
    assert rate_controller_for(explicit, Airframe.PAPER) is RateControllerKind.PX4
    fc = FlightControl(PhysicsConfig(), explicit, make_store(sitl_param_specs(explicit, PhysicsConfig())))
    assert pytest.approx(0.12) == fc.rate_ctl.px4.MC_ROLLRATE_P  # PX4's gains scaled to the paper airframe
