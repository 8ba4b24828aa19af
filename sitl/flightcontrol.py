"""The autopilot's flight control: sensors -> estimate, demand -> controllers -> physics.

:class:`FlightControl` is the SITL's estimator and controller glue, held by ``SitlApp`` and
called once per control tick (sitl/app.py, steps 1 and 4):

- :meth:`FlightControl.estimate` samples the sensor models (sitl/sensors.py) at their own
  rates and holds the samples between them: the truth seen through them is the
  :class:`Estimate`, what a GPS-aided EKF would deliver;
- :meth:`FlightControl.advance` turns the commander's demand (sitl/autopilot.py) into rotor
  commands: motors off or idle, offboard body rates, or internal position control
  (sitl/poscontrol.py) -> rate controller (sitl/ratecontrol.py) -> mixer -> physics
  (sitl/world.py), integrated ``substeps`` times per tick.

It holds the controllers' states and the held sensor samples; everything it calls is pure.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np

from sitl import autopilot as ap
from sitl import poscontrol as pc
from sitl import sensors
from sitl.autopilot_config import AutopilotConfig, PhysicsKernel, physics_compiled, rate_controller_for
from sitl.config import PhysicsConfig
from sitl.disturbances import disturbance_at
from sitl.dynamics import VehicleState, acceleration_ned
from sitl.params import ParamStore, px4_rate_values, rate_gain_values
from sitl.platform import PlatformState, platform_state
from sitl.ratecontrol import RateController, RateLaw, make_rate_controller
from sitl.world import (
    ContactEvent,
    Landed,
    advance_rate_controlled,
    make_world,
    px4_rate_config_for,
)
from sitl.world import advance as world_advance


@dataclass(frozen=True, slots=True)
class Estimate:
    """The autopilot's state estimate at one tick: the truth seen through the sensor models.

    Attitude (AHRS noise) and gyro are sampled every tick, accelerometer and baro at 50 Hz; GPS
    at ``[sensors] gps_rate_hz`` with its error held between fixes, so position and velocity
    are the truth plus a piecewise-constant GPS error (what a GPS-aided EKF delivers); the
    rangefinder at 20 Hz.  Between samples the last one is held.  ``p_local_ned_m`` is
    relative to home (the boot position).  ``gps_fix`` is False inside a ``[sensors]
    gps_outages_s`` window: no new fix, the last GPS error held (dead reckoning without drift).
    """

    t_us: int
    q_wxyz: tuple[float, float, float, float]
    euler_rad: tuple[float, float, float]
    rate_frd_rad_s: tuple[float, float, float]
    p_local_ned_m: tuple[float, float, float]
    v_ned_m_s: tuple[float, float, float]
    gps_p_world_ned_m: tuple[float, float, float]
    gps_v_ned_m_s: tuple[float, float, float]
    accel_frd_m_s2: tuple[float, float, float]
    gyro_frd_rad_s: tuple[float, float, float]
    baro_alt_amsl_m: float
    range_m: float | None
    gps_fix: bool = True


@dataclass(frozen=True, slots=True)
class AdvanceResult:
    state: VehicleState
    landed: Landed | None
    thrust_cmd_n: float
    events: tuple[tuple[float, ContactEvent], ...]


log = logging.getLogger("sitl")


def make_flight_control(
    physics: PhysicsConfig,
    autopilot_cfg: AutopilotConfig,
    params: ParamStore,
    seed: int,
    kernel: PhysicsKernel,
    lockstep: bool,
) -> FlightControl:
    """The SITL's :class:`FlightControl`, its physics compiled as ``[sitl] physics_kernel`` says.

    If numba does not import here, "auto" runs the physics interpreted (the same floats) and says
    so; an explicit "compiled" is refused with what to do.
    """
    compiled = physics_compiled(kernel, lockstep)
    try:
        return FlightControl(physics, autopilot_cfg, params, seed, compiled=compiled)
    except ImportError as exc:
        if not compiled:
            raise
        if kernel is PhysicsKernel.COMPILED:
            raise RuntimeError(
                f'[sitl] physics_kernel = "compiled" needs numba, which does not import here ({exc}): '
                'install the project\'s dependencies (pip install -e .), or set "interpreted" or "auto"'
            ) from exc
        log.warning("numba does not import (%s): the physics steps run interpreted (the same floats)", exc)
        return FlightControl(physics, autopilot_cfg, params, seed, compiled=False)


_POS_MODE = {
    ap.DemandKind.TAKEOFF: pc.PosMode.TAKEOFF,
    ap.DemandKind.HOLD: pc.PosMode.HOLD,
    ap.DemandKind.LAND: pc.PosMode.LAND,
}


class FlightControl:
    """Sensors -> estimate, and demand -> (position control) -> rate control -> mixer -> physics.

    Holds the controllers' states and the held sensor samples; everything it calls is pure.
    """

    rate_ctl: RateController  # set by _init_controllers (and set_params)

    RANGE_PERIOD_US = 50_000  # rangefinder at 20 Hz
    IMU_PERIOD_US = 20_000  # accelerometer and baro at 50 Hz

    def __init__(
        self,
        physics: PhysicsConfig,
        autopilot_cfg: AutopilotConfig,
        params: ParamStore,
        seed: int = 1,
        *,
        compiled: bool = False,
    ) -> None:
        """``compiled``: free-flight physics steps in one numba call a tick (sitl/kernel.py)."""
        self.physics = physics
        self.autopilot_cfg = autopilot_cfg
        self.world = make_world(physics, compiled=compiled)
        if compiled:
            from sitl import kernel  # numba: imported only when the physics is compiled

            kernel.warm_up(self.world)  # at start-up (in lockstep, while the client starts), not mid-flight
        self.params = params
        self._gps_period_us = round(1e6 / physics.sensors.gps_rate_hz)
        self._next_gps_us = 0
        self._gps_dp: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._gps_dv: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._next_range_us = 0
        self._range_m: float | None = None
        # sensor faults ([sensors] fault keys): the glitches' own stream, and what happened
        self._glitch_rng = np.random.default_rng([seed, 3])
        self.gps_fixes_lost = 0
        self.range_glitches: dict[str, int] = {}
        self._next_imu_us = 0
        self._accel: tuple[float, float, float] = (0.0, 0.0, -physics.world.gravity_m_s2)
        self._baro = physics.world.origin_alt_amsl_m
        self.home_world_ned_m = physics.vehicle.initial_position_ned_m
        self.last_estimate: Estimate | None = None
        self._init_controllers()

    def set_params(self, params: ParamStore) -> None:
        """New parameter values: the rate-loop gains take effect at the next step."""
        self.params = params
        if self.rate_ctl.law is RateLaw.PX4:
            px4 = replace(self.rate_ctl.px4, **px4_rate_values(params))
            if px4 != self.rate_ctl.px4:
                self.rate_ctl = replace(self.rate_ctl, px4=px4)
            return
        gains = rate_gain_values(params)
        pid = replace(self.rate_ctl.pid, **gains)
        if pid != self.rate_ctl.pid:
            self.rate_ctl = replace(self.rate_ctl, pid=pid)

    def estimate(
        self,
        t_us: int,
        vehicle: VehicleState,
        landed: Landed | None,
        rng: np.random.Generator,
        plat: PlatformState | None = None,
    ) -> Estimate:
        """Sample the sensors at ``t_us`` (each call consumes the RNG: call once per tick).

        ``plat``: the platform's state at ``t_us`` if the caller has it already.
        """
        if self.last_estimate is not None and self.last_estimate.t_us == t_us:
            return self.last_estimate
        cfg = self.physics
        sc = cfg.sensors
        p, v, q = vehicle.p_ned_m, vehicle.v_ned_m_s, vehicle.q
        gps_fix = not sensors.in_outage(sc.gps_outages_s, t_us / 1e6)
        if t_us >= self._next_gps_us:
            fix = sensors.gps(p, v, rng, sc)  # drawn in an outage too: the other noise stays the same
            if gps_fix:
                self._gps_dp = (fix.p_ned_m[0] - p[0], fix.p_ned_m[1] - p[1], fix.p_ned_m[2] - p[2])
                self._gps_dv = (fix.v_ned_m_s[0] - v[0], fix.v_ned_m_s[1] - v[1], fix.v_ned_m_s[2] - v[2])
            else:
                self.gps_fixes_lost += 1
            self._next_gps_us += self._gps_period_us
            if self._next_gps_us <= t_us:
                self._next_gps_us = t_us + self._gps_period_us
        if plat is None:
            plat = platform_state(cfg.platform, t_us / 1e6)
        if t_us >= self._next_range_us:
            rs = sensors.glitch_range(
                sensors.rangefinder(self.world, p, q, plat, rng, sc), self._glitch_rng, sc
            )
            if rs.glitch is not None:
                self.range_glitches[rs.glitch.value] = self.range_glitches.get(rs.glitch.value, 0) + 1
            self._range_m = rs.distance_m if rs.valid else None
            self._next_range_us = t_us + self.RANGE_PERIOD_US
        att = sensors.attitude(q, rng, sc)
        gyro = sensors.gyro(vehicle.rate_frd_rad_s, rng, sc)
        rates = gyro
        px4_state = self.rate_state.px4
        if px4_state is not None and px4_state.started:
            rates = (
                px4_state.rate_filt_rad_s
            )  # ATTITUDE: vehicle_angular_velocity (the filtered gyro), as PX4
        if t_us >= self._next_imu_us:  # accelerometer and baro at 50 Hz (HIGHRES_IMU's rate)
            wrench = disturbance_at(cfg.disturbances, t_us / 1e6)
            a_ned = (
                (0.0, 0.0, 0.0)
                if landed is not None
                else acceleration_ned(vehicle, wrench, self.world.params)
            )
            self._accel = sensors.accelerometer(a_ned, q, cfg.world.gravity_m_s2, rng, sc)
            self._baro = sensors.baro(p, cfg.world.origin_alt_amsl_m, rng, sc)
            self._next_imu_us = t_us + self.IMU_PERIOD_US
        accel, baro = self._accel, self._baro
        h = self.home_world_ned_m
        dp, dv = self._gps_dp, self._gps_dv
        p_est = (p[0] + dp[0] - h[0], p[1] + dp[1] - h[1], p[2] + dp[2] - h[2])
        v_est = (v[0] + dv[0], v[1] + dv[1], v[2] + dv[2])
        est = Estimate(
            t_us=t_us,
            q_wxyz=att.q,
            euler_rad=(att.roll_rad, att.pitch_rad, att.yaw_rad),
            rate_frd_rad_s=rates,
            p_local_ned_m=p_est,
            v_ned_m_s=v_est,
            gps_p_world_ned_m=(p[0] + dp[0], p[1] + dp[1], p[2] + dp[2]),
            gps_v_ned_m_s=v_est,
            accel_frd_m_s2=accel,
            gyro_frd_rad_s=gyro,
            baro_alt_amsl_m=baro,
            range_m=self._range_m,
            gps_fix=gps_fix,
        )
        self.last_estimate = est
        return est

    # ---------------------------------------------------------------- control
    def _init_controllers(self) -> None:
        cfg = self.physics
        law = rate_controller_for(self.autopilot_cfg, cfg.vehicle.airframe)
        self.rate_ctl = make_rate_controller(law, cfg.vehicle.inertia_kg_m2)
        if self.rate_ctl.law is RateLaw.PX4:  # PX4's parameters: the store is their source
            self.rate_ctl = replace(
                self.rate_ctl, px4=replace(px4_rate_config_for(cfg), **px4_rate_values(self.params))
            )
        self.rate_state = self.rate_ctl.initial_state()
        self.pos_cfg = pc.PosControlConfig()
        self.pos_state: pc.PosControlState | None = None
        self._deficit: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def _reset_controllers(self) -> None:
        self.rate_state = self.rate_ctl.initial_state()
        self.pos_state = None
        self._deficit = (0.0, 0.0, 0.0)

    def advance(
        self,
        t_us: int,
        tick_us: int,
        substeps: int,
        vehicle: VehicleState,
        landed: Landed | None,
        demand: ap.ControlDemand,
        est: Estimate,
        rng: np.random.Generator,
    ) -> AdvanceResult:
        """Integrate one tick: ``substeps`` physics steps, the rate loop at every step.

        ``sitl.world.advance_rate_controlled`` runs gyro (noisy) -> rate controller -> mixer ->
        RK4 -> contact per step; with the motors off ``sitl.world.advance`` integrates alone.
        """
        world = self.world
        t_s = t_us / 1e6
        dt = tick_us / 1e6 / substeps
        kind = demand.kind
        if kind is ap.DemandKind.MOTORS_OFF or kind is ap.DemandKind.IDLE:
            self._reset_controllers()
            adv = world_advance(world, vehicle, landed, (0.0, 0.0, 0.0, 0.0), t_s, n=substeps, dt_s=dt)
            return AdvanceResult(adv.state, adv.landed, 0.0, adv.events)
        if kind is ap.DemandKind.RATES:
            self.pos_state = None
            rate_sp, thrust_norm = demand.rate_frd_rad_s, demand.thrust_norm
        else:
            rate_sp, thrust_norm = self._position_control(demand, est, landed, tick_us / 1e6)
        thrust_n = thrust_norm * world.params.thrust_max_n
        r = advance_rate_controlled(
            world,
            vehicle,
            landed,
            self.rate_ctl,
            self.rate_state,
            rate_sp,
            thrust_n,
            t_s,
            rng,
            substeps,
            dt,
            self._deficit,
        )
        self.rate_state = r.ctl_state
        self._deficit = r.mixer.torque_deficit_frd_n_m
        return AdvanceResult(r.state, r.landed, thrust_n, r.events)

    def _position_control(
        self, demand: ap.ControlDemand, est: Estimate, landed: Landed | None, dt_s: float
    ) -> tuple[tuple[float, float, float], float]:
        """Internal position control (TAKEOFF / Hold / POSCTL / LAND) -> rate setpoint, thrust 0..1."""
        mode = _POS_MODE[demand.kind]
        pos_est = pc.Estimate(est.p_local_ned_m, est.v_ned_m_s, est.q_wxyz, est.range_m)
        sp = pc.PositionSetpoint(mode, demand.target_ned_m, demand.yaw_rad)
        if self.pos_state is None:
            on_ground = landed is not None and mode is pc.PosMode.TAKEOFF
            self.pos_state = pc.takeoff_from_ground() if on_ground else pc.PosControlState()
        self.pos_state, rates, thrust = pc.update(
            self.pos_cfg, self.world.params, pos_est, sp, self.pos_state, dt_s
        )
        return rates, thrust
