"""The SITL's own takeoff, flown in process with the SITL's real pieces (no sockets).

Per 100 Hz tick, in the order of ``sitl.app.SitlApp._tick``: sensors -> estimate
(``FlightControl.estimate``), commander (``sitl.autopilot.tick``), demand
(``control_demand``), inner loop + physics (``FlightControl.advance``).  ARM at t = 0.5 s,
NAV_TAKEOFF (MIS_TAKEOFF_ALT) 1 s after arming, as the recording's client did it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl import autopilot as ap
from sitl.autopilot_config import AutopilotConfig
from sitl.config import PhysicsConfig
from sitl.dynamics import initial_state
from sitl.flightcontrol import FlightControl
from sitl.params import make_store, sitl_param_specs
from sitl.world import initial_landed

NAN7 = (math.nan,) * 7


@dataclass(frozen=True)
class TakeoffTrace:
    t_s: np.ndarray  # since the NAV_TAKEOFF command
    height_m: np.ndarray  # above the start point (truth)
    climb_m_s: np.ndarray  # up positive (truth)
    mode: list[str]

    def handover(self) -> tuple[float, float, float]:
        """(t, height, climb rate) at the first tick in AUTO_LOITER after AUTO_TAKEOFF."""
        was = False
        for i, m in enumerate(self.mode):
            was = was or m == "AUTO_TAKEOFF"
            if was and m == "AUTO_LOITER":
                return float(self.t_s[i]), float(self.height_m[i]), float(self.climb_m_s[i])
        raise AssertionError("the takeoff never ended")


def fly_takeoff(physics: PhysicsConfig, seconds: float = 20.0, seed: int = 3) -> TakeoffTrace:
    cfg = AutopilotConfig()
    params = make_store(sitl_param_specs(cfg, physics))
    fc = FlightControl(physics, cfg, params)
    settings = ap.settings_from(cfg, params)
    st = ap.AutopilotState()
    vehicle = initial_state(physics.vehicle)
    landed = initial_landed(fc.world, vehicle)
    z0 = vehicle.p_ned_m[2]
    rng = np.random.default_rng(seed)
    tick_us, substeps = 10_000, 10
    t_arm, t_takeoff = 0.5, 1.5
    ts, hs, vs, modes = [], [], [], []
    for k in range(round((t_takeoff + seconds) / 0.01)):
        t_us = k * tick_us
        t_s = t_us / 1e6
        est = fc.estimate(t_us, vehicle, landed, rng)
        nav = ap.Nav(est.p_local_ned_m, est.euler_rad[2], landed is not None)
        st, _ = ap.tick(settings, st, t_s, nav)
        if k == round(t_arm / 0.01):
            st, _ = ap.handle_command(
                settings, st, t_s, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, *NAN7[1:]), nav
            )
        if k == round(t_takeoff / 0.01):
            st, _ = ap.handle_command(settings, st, t_s, mavlink.MAV_CMD_NAV_TAKEOFF, NAN7, nav)
        demand = ap.control_demand(st, nav)
        r = fc.advance(t_us, tick_us, substeps, vehicle, landed, demand, est, rng)
        vehicle, landed = r.state, r.landed
        ts.append(t_s + 0.01 - t_takeoff)
        hs.append(z0 - vehicle.p_ned_m[2])
        vs.append(-vehicle.v_ned_m_s[2])
        modes.append(st.mode.name)
    return TakeoffTrace(np.array(ts), np.array(hs), np.array(vs), modes)
