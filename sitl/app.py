"""The SITL main loop: links, clock, autopilot, controllers, physics, telemetry, truth log.

One control tick (``[sitl] control_rate_hz``, 100 Hz) at sim time t_k:

1. the estimate (sensor models) and the commander's time-driven transitions (arming delay,
   offboard loss, takeoff done, RTL legs, auto-disarm);
2. telemetry due at t_k on each link (PX4 default rates, SET_MESSAGE_INTERVAL), the tick
   participants' messages (platform system, camera), and on the offboard link ATTITUDE last;
   then the truth row of t_k (written while a lockstep client computes its answer);
3. receive: in lockstep, read datagrams in order until the SET_ATTITUDE_TARGET answering
   each ATTITUDE that left this tick has arrived (docs/CONTRACTS.md "Lockstep"), resending an
   unanswered ATTITUDE after ``[sitl] lockstep_resend_s``; in real time, read every tick
   however late it runs (late ticks counted), then until the tick's wall deadline.  With link
   impairment (``[link] latency_s`` ..., sitl/netem.py) what arrives is acted on when its
   sim-time delay ends, and what is sent leaves when its delay ends.  Commands, setpoints,
   parameter and mission requests are answered at once;
4. control: the mode decides the controller (offboard rate setpoint, or internal position
   control for TAKEOFF / Hold / POSCTL / LAND) -> rate controller -> mixer -> rotor commands,
   integrated at ``physics_rate_hz`` with contact checked at every step (sitl.world).

Tick participants (the platform system, the camera) are objects with ``sysid``, ``compid``,
``on_tick(t_s, world) -> list[MAVLink_message]`` and ``handle(msg) -> list | None``; ``world``
is a :class:`WorldSnapshot`.  Their messages go out on the offboard link with their own
source ids (and on the GCS link too if the participant has ``gcs = True``); messages
addressed to their (sysid, compid) are handed to ``handle`` and the replies sent back on the
link the request came from.  Register one with :meth:`SitlApp.add_participant`.  A participant
with ``takes_for_autopilot(msg) -> bool`` provides a service of the autopilot itself (the gimbal
manager, sitl/gimbal_device.py): the messages addressed to 1/1 (or 1/0) that it takes go to its
``handle`` instead of the autopilot's handlers.
"""

from __future__ import annotations

import enum
import logging
import math
import select
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mavsign import SigningGuard
from missionfile import Mission
from sitl import authority, sensors
from sitl import autopilot as ap
from sitl import poscontrol as pc
from sitl import telemetry as tm
from sitl.autopilot_config import AutopilotConfig, ShellConfig, load_shell, rate_controller_for
from sitl.clock import (
    ClockMode,
    LockstepGate,
    LockstepTimeout,
    RealTimePacer,
    WallDeadline,
    gate_attitude_sent,
    gate_offboard_message,
    time_boot_ms,
)
from sitl.config import PhysicsConfig, load_physics
from sitl.disturbances import disturbance_at
from sitl.dynamics import VehicleState, acceleration_ned, euler_from_quat, initial_state
from sitl.link import PEER_TIMEOUT_S, BadInput, LinkName, Received, UdpLink
from sitl.netem import Direction, NetemPath
from sitl.params import (
    ParamStore,
    SetOutcome,
    decode_wire,
    make_store,
    param_id_text,
    param_value_message,
    px4_rate_values,
    rate_gain_values,
    set_param,
    sitl_param_specs,
)
from sitl.platform import PlatformState, auth_at, platform_state
from sitl.platform_system import PlatformSystem
from sitl.ratecontrol import RateController, RateLaw, make_rate_controller
from sitl.truthlog import TruthLog, TruthRow
from sitl.world import (
    ContactEvent,
    ContactOutcome,
    Landed,
    advance_rate_controlled,
    initial_landed,
    make_world,
    px4_rate_config_for,
)
from sitl.world import advance as world_advance

log = logging.getLogger("sitl")

_AUTOPILOT = (1, 1)
_GCS_TYPE = mavlink.MAV_TYPE_GCS


# ----------------------------------------------------------------------------- snapshots
@dataclass(frozen=True, slots=True)
class VehicleTruth:
    """The vehicle's true state (world NED; q body FRD -> NED)."""

    p_ned_m: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float]
    v_ned_m_s: tuple[float, float, float]
    rate_frd_rad_s: tuple[float, float, float]

    @property
    def q(self) -> tuple[float, float, float, float]:
        return self.q_wxyz


@dataclass(frozen=True, slots=True)
class WorldSnapshot:
    """What tick participants see: sim time, vehicle truth, platform state."""

    t_s: float
    vehicle: VehicleTruth
    platform: PlatformState


class TickParticipant(Protocol):
    sysid: int
    compid: int

    def on_tick(self, t_s: float, world: WorldSnapshot) -> list[mavlink.MAVLink_message]: ...

    def handle(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message] | None: ...


class ExitReason(enum.Enum):
    """Why :meth:`SitlApp.run` returned (a lockstep timeout raises instead)."""

    STOPPED = "stopped"  # stop() / SIGTERM / Ctrl-C
    DURATION = "duration"  # [sitl] duration_s or max_ticks reached


# ------------------------------------------------------------------- estimate and control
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
    baro_alt_m: float
    range_m: float | None
    gps_fix: bool = True


@dataclass(frozen=True, slots=True)
class AdvanceResult:
    state: VehicleState
    landed: Landed | None
    thrust_cmd_n: float
    events: tuple[tuple[float, ContactEvent], ...]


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
        self, physics: PhysicsConfig, autopilot_cfg: AutopilotConfig, params: ParamStore, seed: int = 1
    ) -> None:
        self.physics = physics
        self.autopilot_cfg = autopilot_cfg
        self.world = make_world(physics)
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
        self._baro = physics.world.origin_alt_m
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
            self._baro = sensors.baro(p, cfg.world.origin_alt_m, rng, sc)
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
            baro_alt_m=baro,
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
            adv = world_advance(world, vehicle, landed, (0.0, 0.0, 0.0, 0.0), t_s, n=substeps, dt=dt)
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
        self, demand: ap.ControlDemand, est: Estimate, landed: Landed | None, dt: float
    ) -> tuple[tuple[float, float, float], float]:
        """Internal position control (TAKEOFF / Hold / POSCTL / LAND) -> rate setpoint, thrust 0..1."""
        mode = _POS_MODE[demand.kind]
        pos_est = pc.Estimate(est.p_local_ned_m, est.v_ned_m_s, est.q_wxyz, est.range_m)
        sp = pc.PositionSetpoint(mode, demand.target_ned_m, demand.yaw_rad)
        if self.pos_state is None:
            on_ground = landed is not None and mode is pc.PosMode.TAKEOFF
            self.pos_state = pc.takeoff_from_ground() if on_ground else pc.PosControlState()
        self.pos_state, rates, thrust = pc.update(
            self.pos_cfg, self.world.params, pos_est, sp, self.pos_state, dt
        )
        return rates, thrust


# ------------------------------------------------------------------------------- the app
class SitlApp:
    """The SITL process: build with a mission, then :meth:`run` until stopped."""

    def __init__(
        self,
        mission: Mission | None = None,
        *,
        lockstep: bool = False,
        out_dir: str | Path | None = None,
        seed: int | None = None,
        shell: ShellConfig | None = None,
        physics: PhysicsConfig | None = None,
        monotonic: Callable[[], float] = time.monotonic,
        unix_time: Callable[[], float] = time.time,
    ) -> None:
        self.physics = physics if physics is not None else load_physics(mission)
        self.shell = shell if shell is not None else load_shell(mission)
        if seed is None:
            seed = int(mission.doc.get("mission", {}).get("seed", 1)) if mission is not None else 1
        self.seed = seed
        self.clock_mode = ClockMode.LOCKSTEP if lockstep else ClockMode.REALTIME
        self._monotonic = monotonic
        self._unix_time = unix_time
        self._boot_unix_us = int(unix_time() * 1e6)
        self._stop = threading.Event()

        cfg = self.physics
        self.world = make_world(cfg)
        self.vehicle = initial_state(cfg.vehicle)
        self.landed: Landed | None = initial_landed(self.world, self.vehicle)
        self.home_world_ned_m = cfg.vehicle.initial_position_ned_m
        self.geo = tm.LocalGeodetic(
            cfg.world.origin_lat_deg, cfg.world.origin_lon_deg, cfg.world.origin_alt_m
        )
        self.home_geo = self.geo.to_geodetic(self.home_world_ned_m)
        self.params: ParamStore = make_store(sitl_param_specs(self.shell.autopilot, cfg))
        self.settings = ap.settings_from(self.shell.autopilot, self.params)
        self.state = ap.AutopilotState(home_alt_amsl_m=self.home_geo[2])
        self.control = FlightControl(cfg, self.shell.autopilot, self.params, seed)
        self.rng = np.random.default_rng([seed, 1])

        self.tick_us = self.shell.sitl.tick_us
        self.tick_index = 0
        self.gate = LockstepGate()
        # receive-loop bookkeeping: the ATTITUDEs out and unanswered (for the lockstep resend),
        # the one being packed (tags its datagram for the impairment queue), lateness counts
        self._unanswered: dict[int, mavlink.MAVLink_message] = {}
        self._attitude_out: tuple[int, mavlink.MAVLink_message] | None = None
        self.late_ticks = 0
        self.max_lateness_s = 0.0
        self.realtime_resyncs = 0
        self.lockstep_resends = 0
        self.duplicate_answers = 0
        self._released_order: dict[LinkName, int] = {}  # per impaired link: the latest packed one out
        self._last_answered_ms = -1
        self.schedules = {
            LinkName.OFFBOARD: tm.default_schedule(tm.LinkKind.ONBOARD),
            LinkName.GCS: tm.default_schedule(tm.LinkKind.NORMAL),
        }
        self._gcs_type_seen: set[LinkName] = set()
        self._gcs_sysids: set[int] = set()  # systems that sent a GCS-type HEARTBEAT
        self._pending: deque[Received] = deque()
        # the platform gets its own converter: its anchor follows the platform, the vehicle's the vehicle
        platform_geo = tm.LocalGeodetic(
            cfg.world.origin_lat_deg, cfg.world.origin_lon_deg, cfg.world.origin_alt_m
        )
        self.participants: list[Any] = [PlatformSystem(cfg.platform, cfg.sensors, platform_geo, seed)]
        self._chi = False
        self._thrust_cmd_n = 0.0
        self.bad_input: dict[str, int] = {}

        link_cfg = self.shell.link
        key = link_cfg.signing_key
        # one signing state (stream table, own timestamp, state file) for every link
        self.signing = (
            SigningGuard(key, state_file=link_cfg.signing_state_file or None, unix_time=unix_time)
            if key is not None
            else None
        )
        self.links: dict[LinkName, UdpLink] = {}

        def open_link(name: LinkName, bind_port: int, port: int, link_id: int) -> None:
            self.links[name] = UdpLink(
                name,
                (link_cfg.bind_host, bind_port),
                (link_cfg.host, port),
                signing=self.signing,
                link_id=link_id,
                unix_time=unix_time,
                on_bad=self._on_bad_frame,
                # the platform's radio sends to its configured receiver only: the companion never
                # talks on that link, so a stranger's first frame would otherwise take it over
                peer_timeout_s=math.inf if name is LinkName.PLATFORM else PEER_TIMEOUT_S,
            )

        try:
            if link_cfg.platform_port:  # sent first in a tick: a client reads it before ATTITUDE
                open_link(LinkName.PLATFORM, link_cfg.platform_bind_port, link_cfg.platform_port, 2)
            open_link(LinkName.OFFBOARD, link_cfg.offboard_bind_port, link_cfg.offboard_port, 0)
            if link_cfg.gcs_enabled:
                open_link(LinkName.GCS, link_cfg.gcs_bind_port, link_cfg.gcs_port, 1)
        except OSError:
            for link in self.links.values():
                link.close()
            raise
        # link impairment in sim time (sitl/netem.py) on the offboard and platform links
        self._out_paths: dict[LinkName, NetemPath] = {}
        self._in_paths: dict[LinkName, NetemPath] = {}
        if self.shell.netem.active:
            for stream, name in enumerate((LinkName.OFFBOARD, LinkName.PLATFORM)):
                if name in self.links:
                    self._out_paths[name] = NetemPath(self.shell.netem, seed, stream, Direction.OUT)
                    self._in_paths[name] = NetemPath(self.shell.netem, seed, stream, Direction.IN)
                    self.links[name].egress = self._egress_for(name)
        self.truth = TruthLog(out_dir) if out_dir is not None else None
        self._event(0.0, "BOOT", mode=self.state.mode.px4_name, clock=self.clock_mode.value, seed=seed)

    # ------------------------------------------------------------------ public API
    def add_participant(self, participant: Any) -> None:
        """Register a tick participant (see the module docstring)."""
        self.participants.append(participant)

    def stop(self) -> None:
        """Ask :meth:`run` to return at the next opportunity (thread-safe)."""
        self._stop.set()

    @property
    def t_us(self) -> int:
        return self.tick_index * self.tick_us

    @property
    def t_s(self) -> float:
        return self.t_us / 1e6

    def run(self, max_ticks: int | None = None) -> ExitReason:
        """Run until stopped (or ``[sitl] duration_s`` / ``max_ticks``); returns the reason.

        Raises :class:`LockstepTimeout` if a lockstep client stops answering.
        """
        duration_ticks = (
            round(self.shell.sitl.duration_s * 1e6 / self.tick_us) if self.shell.sitl.duration_s else 0
        )
        pacer = RealTimePacer(self.tick_us / 1e6, self._monotonic)
        if self.clock_mode is ClockMode.LOCKSTEP:
            self._hold_for_client()
        ticks = 0
        while not self._stop.is_set():
            if max_ticks is not None and ticks >= max_ticks:
                return ExitReason.DURATION
            if duration_ticks and self.tick_index >= duration_ticks:
                return ExitReason.DURATION
            self._tick(pacer)
            ticks += 1
        return ExitReason.STOPPED

    def close(self) -> None:
        """Close the sockets and flush the truth log (idempotent)."""
        counters = {name.value: link.counters.as_dict() for name, link in self.links.items()}
        if self.signing is not None:
            self.signing.close()  # persists the stream table (docs/SIGNING.md)
        if self.truth is not None:
            netem = {
                f"{name.value}_{d}": path.counters.as_dict()
                for d, paths in (("out", self._out_paths), ("in", self._in_paths))
                for name, path in paths.items()
            }
            self._event(
                self.t_s,
                "STOP",
                links=counters,
                bad_input=dict(self.bad_input),
                late_ticks=self.late_ticks,
                max_lateness_s=round(self.max_lateness_s, 6),
                realtime_resyncs=self.realtime_resyncs,
                lockstep_resends=self.lockstep_resends,
                duplicate_answers=self.duplicate_answers,
                sensor_faults={
                    "gps_fixes_lost": self.control.gps_fixes_lost,
                    "platform_gps_fixes_lost": sum(
                        getattr(p, "gps_fixes_lost", 0) for p in self.participants
                    ),
                    "range_glitches": dict(self.control.range_glitches),
                },
                **({"netem": netem} if netem else {}),
                **({"signing": self.signing.counts_dict()} if self.signing is not None else {}),
            )
            self.truth.close()
            self.truth = None
        for link in self.links.values():
            link.close()
        self.links = {}

    # ------------------------------------------------------------------ the tick
    def _tick(self, pacer: RealTimePacer) -> None:
        t_us = self.t_us
        t_s = t_us / 1e6
        plat = platform_state(self.physics.platform, t_s)
        chi = auth_at(self.physics.platform, t_s)
        if chi != self._chi or self.tick_index == 0:
            self._chi = chi
            self._event(t_s, "AUTH", chi=int(chi))
        est = self.control.estimate(t_us, self.vehicle, self.landed, self.rng, plat)
        nav = self._nav(est)
        self._apply(*ap.tick(self.settings, self.state, t_s, nav), t_s)

        # telemetry, participants, ATTITUDE last on the offboard link
        frame: tm.TelemetryFrame | None = None
        world_snap = WorldSnapshot(
            t_s,
            VehicleTruth(
                self.vehicle.p_ned_m, self.vehicle.q, self.vehicle.v_ned_m_s, self.vehicle.rate_frd_rad_s
            ),
            plat,
        )
        attitude_sent_ms = None
        self._participant_cache: dict[int, list[mavlink.MAVLink_message]] = {}
        built: dict[int, mavlink.MAVLink_message] = {}  # a message is built once per tick, packed per link

        def msg_for(msg_id: int) -> mavlink.MAVLink_message:
            m = built.get(msg_id)
            if m is None:
                assert frame is not None  # built before the first message of a tick
                m = built[msg_id] = tm.build(msg_id, frame)
            return m

        self._release_outgoing()  # impaired datagrams whose sim-time delay ends now go first
        own_platform_link = LinkName.PLATFORM in self.links
        for name, link in self.links.items():
            if name is LinkName.PLATFORM:
                ids: tuple[int, ...] = ()
            else:
                sched, ids = tm.due(self.schedules[name], t_us)
                self.schedules[name] = sched
            if not est.gps_fix and tm.ID_GLOBAL_POSITION_INT in ids:  # no fix, no global position
                ids = tuple(i for i in ids if i != tm.ID_GLOBAL_POSITION_INT)
            if frame is None and ids:
                frame = self._frame(t_us, est, nav)
            ends_tick = bool(ids) and ids[-1] == tm.ID_ATTITUDE
            head = [msg_for(i) for i in (ids[:-1] if ends_tick else ids)]
            groups: list[tuple[list[mavlink.MAVLink_message], int, int]] = [(head, *_AUTOPILOT)]
            for p in self.participants:
                is_platform = p.sysid == PlatformSystem.sysid
                if name is LinkName.PLATFORM:
                    carried = is_platform
                elif name is LinkName.OFFBOARD:
                    carried = not (own_platform_link and is_platform)
                else:
                    carried = getattr(p, "gcs", False)
                if carried:
                    msgs = self._participant_tick(p, t_s, world_snap)
                    if msgs:
                        groups.append((msgs, p.sysid, p.compid))
            attitude = None
            if ends_tick:
                attitude = msg_for(tm.ID_ATTITUDE)
                groups.append(([attitude], *_AUTOPILOT))
                if name is LinkName.OFFBOARD:
                    attitude_sent_ms = time_boot_ms(t_us)
                    self._attitude_out = (attitude_sent_ms, attitude)
            link.send_groups(groups)
            if self._attitude_out is not None:
                if link.egress is None:  # unimpaired: it left now
                    self._attitude_left(*self._attitude_out)
                self._attitude_out = None

        # the truth row of t_k (after the sends: it overlaps the client's turn in lockstep)
        self._log_row(t_s, plat)

        # receive
        if self.clock_mode is ClockMode.LOCKSTEP:
            self._lockstep_wait(t_s, nav)
        else:
            self._realtime_wait(pacer, t_s, nav)

        # control + physics to t_{k+1}
        nav = self._nav(est)
        demand = ap.control_demand(self.state, nav)
        result = self.control.advance(
            t_us,
            self.tick_us,
            self.shell.sitl.substeps,
            self.vehicle,
            self.landed,
            demand,
            est,
            self.rng,
        )
        self.vehicle, self.landed, self._thrust_cmd_n = result.state, result.landed, result.thrust_cmd_n
        for t_ev, ev in result.events:
            self._contact_event(t_ev, ev, nav)
        self.tick_index += 1

    # ------------------------------------------------------------------ receive phases
    def _hold_for_client(self) -> None:
        """Lockstep: hold at t = 0 until a HEARTBEAT arrives on the offboard link."""
        last_hb = -math.inf
        frame = None
        while not self._stop.is_set() and self.gate.holding:
            now = self._monotonic()
            if now - last_hb >= 1.0:
                last_hb = now
                est = self.control.estimate(0, self.vehicle, self.landed, self.rng)
                frame = self._frame(0, est, self._nav(est))
                for name, link in self.links.items():  # discovery on the wall clock: past the impairment
                    if name is not LinkName.PLATFORM:
                        link.send_groups([([tm.heartbeat(frame)], *_AUTOPILOT)], direct=True)
            self._poll(0.1)
            self._release_incoming()
            while self._pending and self.gate.holding:
                rx = self._pending.popleft()
                est = self.control.estimate(0, self.vehicle, self.landed, self.rng)
                self._handle(rx, 0.0, self._nav(est))

    def _lockstep_wait(self, t_s: float, nav: ap.Nav) -> None:
        """Read until every ATTITUDE that left this tick is answered (docs/CONTRACTS.md "Lockstep").

        Only datagrams that physically arrive count for the gate, so impairment inside the SITL
        never stalls it: a ATTITUDE that the model loses never left, an answer that the model
        delays or loses has arrived.  A datagram lost outside (a relay, a full buffer) is
        covered by resending the unanswered ATTITUDE every ``lockstep_resend_s``; the client
        answers a repeat with the same setpoint.
        """
        self._release_incoming()
        deadline = WallDeadline(self.shell.sitl.lockstep_timeout_s, self._monotonic)
        resend = WallDeadline(self.shell.sitl.lockstep_resend_s, self._monotonic)
        spin_until = self._monotonic() + self.shell.sitl.lockstep_spin_us * 1e-6
        while True:
            while self._pending:
                self._handle(self._pending.popleft(), t_s, nav)
            if self.gate.may_advance or self._stop.is_set():
                return
            remaining = deadline.remaining()
            if remaining <= 0.0:
                raise LockstepTimeout(
                    f"lockstep: no SET_ATTITUDE_TARGET answering ATTITUDE time_boot_ms={self.gate.awaiting_ms} "
                    f"within {self.shell.sitl.lockstep_timeout_s} s of wall time; the companion must answer every "
                    "ATTITUDE on the offboard link (docs/CONTRACTS.md 'Lockstep'). Stopping."
                )
            if resend.expired:
                self._resend_unanswered()
                resend.restart()
            if self._monotonic() < spin_until:
                self._poll(0.0)  # poll without sleeping: the answer usually comes within microseconds
            else:
                self._poll(min(remaining, resend.remaining(), 0.1))

    def _realtime_wait(self, pacer: RealTimePacer, t_s: float, nav: ap.Nav) -> None:
        """Read the links however late the tick runs, then listen until the next tick's deadline.

        A tick whose next deadline has already passed is late (counted, with the worst
        lateness); later than ``realtime_resync_s`` the schedule restarts from now rather than
        running the missed ticks back to back.  Either way one tick is integrated per pass of
        the loop, after a read: the physics never flies a stale setpoint past what has come.
        """
        nxt = self.tick_index + 1
        late_s = -pacer.remaining(nxt)
        if late_s > 0.0:
            self.late_ticks += 1
            self.max_lateness_s = max(self.max_lateness_s, late_s)
            if late_s > self.shell.sitl.realtime_resync_s:
                pacer.resync(nxt)
                self.realtime_resyncs += 1
        self._release_incoming()
        self._poll(0.0)
        while True:
            while self._pending:
                self._handle(self._pending.popleft(), t_s, nav)
            remaining = pacer.remaining(nxt)
            if remaining <= 0.0 or self._stop.is_set():
                return
            self._poll(remaining)

    def _poll(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for datagrams and take them in arrival order.

        In lockstep the offboard socket is read no further once the gate may advance: what
        comes after the tick's answer belongs to the next tick.
        """
        socks = list(self.links.values())
        try:
            ready, _, _ = select.select(socks, [], [], max(0.0, timeout_s))
        except (InterruptedError, ValueError):
            return
        lockstep = self.clock_mode is ClockMode.LOCKSTEP
        for link in ready:
            gated = lockstep and link.name is LinkName.OFFBOARD
            for _ in range(256):
                if gated and self.gate.may_advance:
                    break
                got = link.recv_datagram()
                if got is None:
                    break
                self._arrived(link.name, link.accept(*got))

    def _arrived(self, name: LinkName, frames: list[Received]) -> None:
        """One datagram's frames arrived now: the gate sees them at once, the handlers when the
        impairment model delivers them (at once on a perfect link)."""
        if not frames:
            return
        if name is LinkName.OFFBOARD and self.clock_mode is ClockMode.LOCKSTEP:
            before = gate = self.gate
            has_answer = False
            for rx in frames:
                mtype = rx.msg.get_type()
                gate = gate_offboard_message(gate, mtype, getattr(rx.msg, "time_boot_ms", None))
                has_answer = has_answer or mtype == "SET_ATTITUDE_TARGET"
            if has_answer and gate.awaiting == before.awaiting:
                # an answer to nothing awaited: a second answer to a tick answered already (to a
                # resend that crossed the first answer, to a duplicated copy), or one to an
                # ATTITUDE that was not awaited (overtaken): dropped whole, so that nothing in it
                # acts at a tick that depends on when it happened to arrive
                self.duplicate_answers += 1
                return
            answered = set(before.awaiting) - set(gate.awaiting)  # the ticks (not the stamps) answered
            if answered:
                self._last_answered_ms = max(self._last_answered_ms, *answered)
            self.gate = gate
            if not gate.awaiting:
                self._unanswered.clear()
        path = self._in_paths.get(name)
        if path is None:
            self._pending.extend(frames)
            return
        path.submit(self.t_us, tuple(frames))
        for held in path.due(self.t_us):
            self._pending.extend(held.payload)

    def _release_incoming(self) -> None:
        for path in self._in_paths.values():
            for held in path.due(self.t_us):
                self._pending.extend(held.payload)

    def _egress_for(self, name: LinkName) -> Callable[[bytes, bool], None]:
        path = self._out_paths[name]

        def egress(data: bytes, final: bool) -> None:
            tag = self._attitude_out if final and name is LinkName.OFFBOARD else None
            path.submit(self.t_us, data, tag)
            self._flush_out(name)

        return egress

    def _release_outgoing(self) -> None:
        for name in self._out_paths:
            self._flush_out(name)

    def _flush_out(self, name: LinkName) -> None:
        link = self.links[name]
        for held in self._out_paths[name].due(self.t_us):
            link.transmit(held.payload)
            overtaken = held.order < self._released_order.get(name, -1)
            self._released_order[name] = max(held.order, self._released_order.get(name, -1))
            if held.tag is not None and not overtaken:
                # (one packed before a datagram already out would be refused by a signing peer)
                self._attitude_left(*held.tag)

    def _attitude_left(self, ms: int, msg: mavlink.MAVLink_message) -> None:
        """An ATTITUDE went out on the offboard socket: in lockstep, await its answer.

        A copy of one awaited or answered already, or one overtaken by a later one (impairment:
        duplication, reordering), is not awaited: its answer, if any, is a duplicate answer.
        """
        if self.clock_mode is ClockMode.LOCKSTEP:
            newest = max(self._last_answered_ms, max(self.gate.awaiting, default=-1))
            if ms > newest:
                self.gate = gate_attitude_sent(self.gate, ms)
                self._unanswered[ms] = msg

    def _resend_unanswered(self) -> None:
        """Send the unanswered ATTITUDEs again, past the impairment model (a loss outside)."""
        link = self.links[LinkName.OFFBOARD]
        for ms in sorted(set(self.gate.awaiting)):
            msg = self._unanswered.get(ms)
            if msg is not None:
                link.send_groups([([msg], *_AUTOPILOT)], direct=True)
        self.lockstep_resends += 1
        log.warning(
            "lockstep: no answer to ATTITUDE time_boot_ms=%s after %.2f s; sent it again",
            self.gate.awaiting_ms,
            self.shell.sitl.lockstep_resend_s,
        )

    # ------------------------------------------------------------------ message handling
    def _handle(self, rx: Received, t_s: float, nav: ap.Nav) -> None:
        msg = rx.msg
        mtype = msg.get_type()
        if rx.link is LinkName.PLATFORM:
            # the platform's own link carries the platform system only (it takes no commands)
            for p in self.participants:
                if p.sysid == PlatformSystem.sysid:
                    self._to_participant(p, rx)
            return
        if mtype == "HEARTBEAT":
            if msg.type == _GCS_TYPE:
                self._gcs_type_seen.add(rx.link)
                self._gcs_sysids.add(msg.get_srcSystem())
            return
        target_sys = getattr(msg, "target_system", None)
        target_comp = getattr(msg, "target_component", None)
        if target_sys in (0, 1) and target_comp in (0, 1):
            # services of the autopilot that a participant provides (the gimbal manager)
            for p in self.participants:
                takes = getattr(p, "takes_for_autopilot", None)
                if takes is not None and takes(msg):
                    self._to_participant(p, rx)
                    return
        if target_sys is not None and target_sys not in (0, 1):
            for p in self.participants:
                if p.sysid == target_sys and target_comp in (0, p.compid):
                    self._to_participant(p, rx)
                    return
            self._bad(t_s, "message for another system", msg=mtype, target_system=target_sys)
            return
        if target_comp is not None and target_comp not in (0, 1):
            handled = False
            for p in self.participants:
                if p.sysid == 1 and p.compid == target_comp:
                    self._to_participant(p, rx)
                    handled = True
            if not handled and mtype in ("COMMAND_LONG", "COMMAND_INT"):
                pass  # no such component: PX4 stays silent too
            return
        if target_comp == 0 or (target_sys is None and mtype == "DATA_TRANSMISSION_HANDSHAKE"):
            # broadcasts, and the image-stream request (a message without target fields), go
            # to this system's components (the camera, 1/100)
            for p in self.participants:
                if p.sysid == 1:
                    self._to_participant(p, rx)
        handler = _HANDLERS.get(mtype)
        if handler is not None:
            try:
                handler(self, rx, t_s, nav)
            except (ValueError, TypeError, OverflowError, struct.error) as exc:
                # a well-framed message with values we cannot use: refuse it, never crash
                self._bad(t_s, f"{mtype} refused: {type(exc).__name__}: {exc}"[:120])

    def _participant_tick(self, p: Any, t_s: float, world: WorldSnapshot) -> list[mavlink.MAVLink_message]:
        """A participant's messages for this tick (computed once per tick, shared by links)."""
        cache = self._participant_cache
        key = id(p)
        if key not in cache:
            try:
                cache[key] = list(p.on_tick(t_s, world) or [])
            except Exception:  # a participant's bug must not stop the autopilot
                log.exception("tick participant %s/%s failed at t = %.3f s", p.sysid, p.compid, t_s)
                cache[key] = []
        return cache[key]

    def _to_participant(self, p: Any, rx: Received) -> None:
        try:
            replies = p.handle(rx.msg)
        except Exception:  # a participant's bug must not stop the autopilot
            log.exception("tick participant %s/%s failed on %s", p.sysid, p.compid, rx.msg.get_type())
            return
        if replies and getattr(rx.msg, "target_component", None) == 0:
            # a broadcast command: only the components that know it answer (no UNSUPPORTED noise)
            replies = [
                r
                for r in replies
                if not (r.get_type() == "COMMAND_ACK" and r.result == mavlink.MAV_RESULT_UNSUPPORTED)
            ]
        if replies:
            self.links[rx.link].send(replies, p.sysid, p.compid)

    def _on_command(self, rx: Received, t_s: float, nav: ap.Nav) -> None:
        msg = rx.msg
        if msg.get_type() == "COMMAND_INT":
            x, y = msg.x, msg.y
            if msg.frame in _GLOBAL_FRAMES:
                x, y = x / 1e7, y / 1e7
            params = (msg.param1, msg.param2, msg.param3, msg.param4, float(x), float(y), msg.z)
        else:
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        command = msg.command
        link = self.links[rx.link]
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        after: list[mavlink.MAVLink_message] = []
        if command in ap.COMMANDS:
            new_state, fx = ap.handle_command(self.settings, self.state, t_s, command, params, nav)
            results = fx.acks
            self._send_acks(link, command, results, src)
            self._apply(new_state, replace(fx, acks=()), t_s)
            return
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid = params[0]
            if not math.isfinite(mid) or not math.isfinite(params[1]):
                result = mavlink.MAV_RESULT_DENIED
            else:
                refusal = authority.interval_refusal(
                    int(mid), params[1], src, offboard_link=rx.link is LinkName.OFFBOARD
                )
                if refusal is None:
                    sched, result = tm.set_interval(self.schedules[rx.link], int(mid), params[1], self.t_us)
                    self.schedules[rx.link] = sched
                else:
                    result = refusal
                    if refusal == mavlink.MAV_RESULT_DENIED:
                        self._bad(
                            t_s,
                            "SET_MESSAGE_INTERVAL refused: would stop another peer's stream",
                            msg_id=int(mid),
                            source=list(src),
                        )
        elif command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            mid = int(params[0]) if math.isfinite(params[0]) else -1
            no_fix = self.control.last_estimate is not None and not self.control.last_estimate.gps_fix
            if mid in tm.REQUESTABLE_IDS and not (no_fix and mid == tm.ID_GLOBAL_POSITION_INT):
                result = mavlink.MAV_RESULT_ACCEPTED
                after.append(tm.build(mid, self._frame(self.t_us, self.control.last_estimate, nav)))
            else:
                result = mavlink.MAV_RESULT_DENIED
        elif command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = mavlink.MAV_RESULT_ACCEPTED
            after.append(
                tm.build(tm.ID_AUTOPILOT_VERSION, self._frame(self.t_us, self.control.last_estimate, nav))
            )
        elif command == mavlink.MAV_CMD_GET_HOME_POSITION:
            result = mavlink.MAV_RESULT_ACCEPTED
            after.append(
                tm.build(tm.ID_HOME_POSITION, self._frame(self.t_us, self.control.last_estimate, nav))
            )
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self._send_acks(link, command, (result,), src)
        if after:
            link.send(after, *_AUTOPILOT)

    def _send_acks(self, link: UdpLink, command: int, results: Iterable[int], src: tuple[int, int]) -> None:
        link.send(
            [mavlink.MAVLink_command_ack_message(command, r, 0, 0, src[0], src[1]) for r in results],
            *_AUTOPILOT,
        )

    def _on_setpoint(self, rx: Received, t_s: float, nav: ap.Nav) -> None:
        msg = rx.msg
        new_state, verdict = ap.handle_setpoint(
            self.settings,
            self.state,
            t_s,
            msg.type_mask,
            (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
            msg.thrust,
        )
        if verdict is ap.SetpointVerdict.ACCEPTED:
            self.state = new_state
        else:
            self._bad(t_s, f"SET_ATTITUDE_TARGET refused: {verdict.value}")

    def _on_param_request_list(self, rx: Received, t_s: float, nav: ap.Nav) -> None:
        self.links[rx.link].send(
            [param_value_message(self.params, i) for i in range(len(self.params))], *_AUTOPILOT
        )

    def _on_param_request_read(self, rx: Received, t_s: float, nav: ap.Nav) -> None:
        msg = rx.msg
        idx = msg.param_index
        if idx < 0:
            found = self.params.index_of(param_id_text(msg.param_id))
            if found is None:
                return
            idx = found
        if 0 <= idx < len(self.params):
            self.links[rx.link].send([param_value_message(self.params, idx)], *_AUTOPILOT)

    def _on_param_set(self, rx: Received, t_s: float, nav: ap.Nav) -> None:
        msg = rx.msg
        name = param_id_text(msg.param_id)
        spec = self.params.spec(name)
        if spec is None:
            self._bad(t_s, "PARAM_SET for an unknown parameter", name=name)
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if not authority.may_set_param(src, frozenset(self._gcs_sysids)):
            # answered as a refusal is: the unchanged value, and a word to the ground station
            self._bad(t_s, "PARAM_SET refused: not from a GCS or the companion", name=name, source=list(src))
            self._statustext(
                mavlink.MAV_SEVERITY_WARNING, f"Param {name} not set: {src[0]}/{src[1]} not a GCS"[:50]
            )
            idx = self.params.index_of(name)
            assert idx is not None
            self.links[rx.link].send([param_value_message(self.params, idx)], *_AUTOPILOT)
            return
        value = decode_wire(spec, msg.param_value, msg.param_type)
        store, outcome = set_param(self.params, name, value)
        if outcome is SetOutcome.ACCEPTED:
            self.params = store
            self.settings = ap.settings_from(self.shell.autopilot, self.params)
            self.control.set_params(self.params)
            self._event(t_s, "PARAM", name=name, value=value)
        else:
            self._bad(t_s, f"PARAM_SET refused: {outcome.value}", name=name)
        idx = self.params.index_of(name)
        assert idx is not None
        self.links[rx.link].send([param_value_message(self.params, idx)], *_AUTOPILOT)

    def _on_mission_request_list(self, rx: Received, t_s: float, nav: ap.Nav) -> None:
        msg = rx.msg
        self.links[rx.link].send(
            [
                mavlink.MAVLink_mission_count_message(
                    msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type
                )
            ],
            *_AUTOPILOT,
        )

    def _on_mission_other(self, rx: Received, t_s: float, nav: ap.Nav) -> None:
        msg = rx.msg
        mtype = msg.get_type()
        result = (
            mavlink.MAV_MISSION_ACCEPTED if mtype == "MISSION_CLEAR_ALL" else mavlink.MAV_MISSION_UNSUPPORTED
        )
        self.links[rx.link].send(
            [
                mavlink.MAVLink_mission_ack_message(
                    msg.get_srcSystem(), msg.get_srcComponent(), result, getattr(msg, "mission_type", 0)
                )
            ],
            *_AUTOPILOT,
        )

    def _on_timesync(self, rx: Received, t_s: float, nav: ap.Nav) -> None:
        msg = rx.msg
        if msg.tc1 == 0:
            tc1 = max(1, self.t_us * 1000)  # ns since boot; 0 would read as a request
            self.links[rx.link].send([mavlink.MAVLink_timesync_message(tc1, msg.ts1)], *_AUTOPILOT)

    # ------------------------------------------------------------------ effects and logs
    def _apply(self, new_state: ap.AutopilotState, fx: ap.Effects, t_s: float) -> None:
        old = self.state
        self.state = new_state
        for ev in fx.events:
            self._event(t_s, ev.kind, **dict(ev.data))
        for a in fx.announcements:
            self._statustext(a.severity, a.text)
        if old.mode is not new_state.mode or old.armed != new_state.armed:
            log.info(
                "t=%.2f s: %s %s", t_s, new_state.mode.px4_name, "armed" if new_state.armed else "disarmed"
            )

    def _statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT goes only to links that have heard a GCS-type HEARTBEAT, as on PX4 1.16
        (a companion, type 18, gets none).  PX4's EVENT (410) on every link is not sent: the
        common dialect of pymavlink has no EVENT message."""
        msg = tm.statustext(severity, text)
        for name, link in self.links.items():
            if name in self._gcs_type_seen:
                link.send([msg], *_AUTOPILOT)

    def _contact_event(self, t_s: float, ev: Any, nav: ap.Nav) -> None:
        data = {
            "surface": ev.surface.value,
            "p_surface_m": list(ev.p_surface_m),
            "v_rel_ned_m_s": list(ev.v_rel_ned_m_s),
            "tilt_deg": math.degrees(ev.tilt_rad),
        }
        if ev.reason:
            data["reason"] = ev.reason
        kind = {
            ContactOutcome.TOUCHDOWN: "TOUCHDOWN",
            ContactOutcome.CRASH: "CRASH",
            ContactOutcome.LIFTOFF: "LIFTOFF",
        }.get(ev.outcome)
        if kind is None:
            return
        self._event(t_s, kind, **data)
        if ev.outcome is ContactOutcome.CRASH and self.state.arming:
            self._statustext(mavlink.MAV_SEVERITY_CRITICAL, f"Crash detected: {ev.reason}"[:50])
            new_state, fx = ap.handle_command(
                self.settings,
                self.state,
                t_s,
                mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                (0.0, float(ap.FORCE_MAGIC), math.nan, math.nan, math.nan, math.nan, math.nan),
                nav,
            )
            self._apply(new_state, replace(fx, acks=()), t_s)

    def _event(self, t_s: float, kind: str, **data: Any) -> None:
        if self.truth is not None:
            self.truth.event(t_s, kind, **data)

    def _bad(self, t_s: float, what: str, **data: Any) -> None:
        self.bad_input[what] = self.bad_input.get(what, 0) + 1
        self._event(t_s, "BAD_INPUT", what=what, **data)

    def _on_bad_frame(self, link: LinkName, kind: BadInput) -> None:
        self._bad(self.t_s, f"frame dropped: {kind.value}", link=link.value)

    def _log_row(self, t_s: float, plat: PlatformState) -> None:
        if self.truth is None:
            return
        v = self.vehicle
        nav_landed = self.landed is not None
        state = self.state
        landed_name = ap.landed_state(state, ap.Nav(v.p_ned_m, 0.0, nav_landed)).name
        self.truth.row(
            TruthRow(
                t_s=t_s,
                p_ned_m=v.p_ned_m,
                v_ned_m_s=v.v_ned_m_s,
                q_wxyz=v.q,
                euler_rad=euler_from_quat(v.q),
                rate_frd_rad_s=v.rate_frd_rad_s,
                rotor_thrust_n=v.rotor_thrust_n,
                thrust_cmd_n=self._thrust_cmd_n,
                plat_p_ned_m=plat.p_ned_m,
                plat_v_ned_m_s=plat.v_ned_m_s,
                plat_yaw_rad=plat.yaw_rad,
                chi=self._chi,
                mode=state.mode.px4_name,
                armed=state.armed,
                landed_state=landed_name,
                contact="none" if self.landed is None else self.landed.surface.value,
            )
        )

    # ------------------------------------------------------------------ estimate views
    def _nav(self, est: Any) -> ap.Nav:
        return ap.Nav(est.p_local_ned_m, est.euler_rad[2], self.landed is not None)

    def _frame(self, t_us: int, est: Any, nav: ap.Nav) -> tm.TelemetryFrame:
        h = self.home_world_ned_m
        p_world = (est.p_local_ned_m[0] + h[0], est.p_local_ned_m[1] + h[1], est.p_local_ned_m[2] + h[2])
        lat, lon, alt = self.geo.to_geodetic(p_world)
        g = est.gps_p_world_ned_m
        glat, glon, galt = self.geo.to_geodetic(g)
        battery = max(0.0, 100.0 - 100.0 * (t_us / 1e6) / 1800.0)
        return tm.TelemetryFrame(
            t_us=t_us,
            armed=self.state.armed,
            mode=self.state.mode,
            system_status=ap.system_status(self.state),
            landed_state=int(ap.landed_state(self.state, nav)),
            q_wxyz=est.q_wxyz,
            euler_rad=est.euler_rad,
            rate_frd_rad_s=est.rate_frd_rad_s,
            p_local_ned_m=est.p_local_ned_m,
            v_ned_m_s=est.v_ned_m_s,
            lat_deg=lat,
            lon_deg=lon,
            alt_amsl_m=alt,
            home_lat_deg=self.home_geo[0],
            home_lon_deg=self.home_geo[1],
            home_alt_amsl_m=self.home_geo[2],
            gps=tm.GpsFix(glat, glon, galt, est.gps_v_ned_m_s)
            if getattr(est, "gps_fix", True)
            else tm.NO_FIX,
            accel_frd_m_s2=est.accel_frd_m_s2,
            gyro_frd_rad_s=est.gyro_frd_rad_s,
            baro_alt_m=est.baro_alt_m,
            range_m=est.range_m,
            range_min_m=self.physics.sensors.range_min_m,
            range_max_m=self.physics.sensors.range_max_m,
            battery_remaining_pct=round(battery),
            battery_voltage_v=14.8 + 2.0 * battery / 100.0,
            prearm_ok=True,
            time_unix_us=self._boot_unix_us + t_us,
        )


_GLOBAL_FRAMES = frozenset(
    {
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink.MAV_FRAME_GLOBAL_INT,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)

_HANDLERS: dict[str, Callable[[SitlApp, Received, float, ap.Nav], None]] = {
    "COMMAND_LONG": SitlApp._on_command,
    "COMMAND_INT": SitlApp._on_command,
    "SET_ATTITUDE_TARGET": SitlApp._on_setpoint,
    "PARAM_REQUEST_LIST": SitlApp._on_param_request_list,
    "PARAM_REQUEST_READ": SitlApp._on_param_request_read,
    "PARAM_SET": SitlApp._on_param_set,
    "MISSION_REQUEST_LIST": SitlApp._on_mission_request_list,
    "MISSION_COUNT": SitlApp._on_mission_other,
    "MISSION_CLEAR_ALL": SitlApp._on_mission_other,
    "TIMESYNC": SitlApp._on_timesync,
}


def run_in_thread(app: SitlApp) -> threading.Thread:
    """Start ``app.run()`` on a daemon thread (tests); stop with ``app.stop()`` then ``join()``."""
    th = threading.Thread(target=app.run, name="sitl", daemon=True)
    th.start()
    return th
