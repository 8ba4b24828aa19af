"""The SITL main loop: the imperative shell around the SITL's pure pieces (sockets, clock, dispatch).

``SitlApp`` owns the state and the sockets and calls, per tick and per received message:

- sitl/flightcontrol.py: sensors -> estimate, demand -> controllers -> physics;
- sitl/autopilot.py: the commander (modes, arming, the commands it answers, setpoints);
- sitl/paramservice.py, sitl/missionservice.py, sitl/commandservice.py, sitl/timesync.py: the
  protocol services, pure ``(state, msg, ...) -> (state, replies, effects)`` functions
  (sitl/effects.py: the log events and STATUSTEXT they ask for);
- sitl/router.py: whose messages a link carries, where a received one goes, and the links'
  impairment in sim time;
- sitl/telemetry.py (streams and their schedules), sitl/battery.py, sitl/truthlog.py.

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
   sim-time delay ends, and what is sent leaves when its delay ends; in lockstep the tick then
   ends with a barrier that the client answers (sitl/clock.py).  Commands, setpoints,
   parameter, mission and time-sync requests are answered at once;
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

from mavsign import SigningGuard
from missionfile import Mission
from sitl import autopilot as ap
from sitl import commandservice, missionservice, paramservice, router, timesync
from sitl import telemetry as tm
from sitl.autopilot_config import ShellConfig, load_shell
from sitl.battery import battery_at
from sitl.clock import (
    ClockMode,
    LockstepGate,
    LockstepTimeout,
    RealTimePacer,
    WallDeadline,
    barrier_token,
    gate_attitude_sent,
    gate_barrier_answered,
    gate_barrier_sent,
    gate_offboard_message,
    time_boot_ms,
)
from sitl.config import PhysicsConfig, load_physics
from sitl.dynamics import euler_from_quat, initial_state
from sitl.effects import BAD_INPUT, Announcement, Effect
from sitl.flightcontrol import make_flight_control
from sitl.link import PEER_TIMEOUT_S, BadInput, LinkName, Received, UdpLink
from sitl.mav import mavlink
from sitl.params import (
    ParamStore,
    make_store,
    sitl_param_specs,
)
from sitl.perf import NO_PERF, NoPerf, TickPerf
from sitl.platform import PlatformState, auth_at, platform_state
from sitl.platform_system import PlatformSystem
from sitl.router import Impairment
from sitl.truthlog import TruthLog, TruthRow
from sitl.world import (
    ContactOutcome,
    Landed,
    initial_landed,
    make_world,
)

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
            cfg.world.origin_lat_deg, cfg.world.origin_lon_deg, cfg.world.origin_alt_amsl_m
        )
        self.home_geo = self.geo.to_geodetic(self.home_world_ned_m)
        self.params: ParamStore = make_store(sitl_param_specs(self.shell.autopilot, cfg))
        self.settings = ap.settings_from(self.shell.autopilot, self.params)
        self.state = ap.AutopilotState(home_alt_amsl_m=self.home_geo[2])
        self.control = make_flight_control(
            cfg, self.shell.autopilot, self.params, seed, self.shell.sitl.physics_kernel, lockstep
        )
        self.rng = np.random.default_rng([seed, 1])

        self.tick_us = self.shell.sitl.tick_us
        self.tick_index = 0
        self.perf: TickPerf | NoPerf = (
            TickPerf(time.thread_time) if self.shell.sitl.perf_counters else NO_PERF
        )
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
        self._last_answered_ms = -1
        self._newest_left_ms = -1  # the newest ATTITUDE that left, awaited or not
        self._barrier_attempt = 0  # barriers sent at this tick (sitl/clock.py)
        self.barrier_resends = 0
        self.schedules = {
            LinkName.OFFBOARD: tm.default_schedule(tm.LinkKind.ONBOARD),
            LinkName.GCS: tm.default_schedule(tm.LinkKind.NORMAL),
        }
        self._gcs_type_seen: set[LinkName] = set()
        self._gcs_sysids: set[int] = set()  # systems that sent a GCS-type HEARTBEAT
        self._pending: deque[Received] = deque()
        # the platform gets its own converter: its anchor follows the platform, the vehicle's the vehicle
        platform_geo = tm.LocalGeodetic(
            cfg.world.origin_lat_deg, cfg.world.origin_lon_deg, cfg.world.origin_alt_amsl_m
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
        #: lockstep over impaired links: each tick ends with a barrier (sitl/clock.py)
        self._barrier = lockstep and self.shell.netem.active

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
        # link impairment in sim time (sitl/netem.py) on the offboard and platform links; the
        # datagram that ends a tick carries its ATTITUDE, awaited once it reaches the socket
        self.impairment = Impairment(
            self.shell.netem,
            seed,
            self.links,
            now_us=lambda: self.t_us,
            tag_of=lambda: self._attitude_out,
            on_tagged_left=lambda tag, overtaken: self._attitude_left(tag[0], tag[1], overtaken),
            at_tick_end=self._barrier,
        )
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

    def _perf_report(self) -> dict[str, Any]:
        """The STOP event's perf counters (``[sitl] perf_counters``), also logged; {} when off."""
        if not isinstance(self.perf, TickPerf):
            return {}
        log.info(self.perf.describe())
        return {"perf_ticks": self.perf.ticks, "perf_us_per_tick": self.perf.per_tick_us()}

    def close(self) -> None:
        """Close the sockets and flush the truth log (idempotent)."""
        counters = {name.value: link.counters.as_dict() for name, link in self.links.items()}
        if self.signing is not None:
            self.signing.close()  # persists the stream table (docs/SIGNING.md)
        if self.truth is not None:
            netem = self.impairment.counters()
            self._event(
                self.t_s,
                "STOP",
                links=counters,
                bad_input=dict(self.bad_input),
                late_ticks=self.late_ticks,
                max_lateness_s=round(self.max_lateness_s, 6),
                realtime_resyncs=self.realtime_resyncs,
                lockstep_resends=self.lockstep_resends,
                **({"barrier_resends": self.barrier_resends} if self._barrier else {}),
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
                **self._perf_report(),
            )
            self.truth.close()
            self.truth = None
        for link in self.links.values():
            link.close()
        self.links = {}

    # ------------------------------------------------------------------ the tick
    def _tick(self, pacer: RealTimePacer) -> None:  # noqa: C901 (complexity 17: to be split, issue 13)
        perf = self.perf
        perf.start()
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
        perf.lap("estimate and autopilot")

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

        if not self._barrier:  # impaired datagrams whose sim-time delay ends now go first
            self.impairment.release_outgoing()
        own_platform_link = LinkName.PLATFORM in self.links
        for name, link in self.links.items():
            ids: tuple[int, ...] = ()
            if router.carries_telemetry(name):
                self.schedules[name], ids = tm.due(self.schedules[name], t_us)
            if not est.gps_fix and tm.ID_GLOBAL_POSITION_INT in ids:  # no fix, no global position
                ids = tuple(i for i in ids if i != tm.ID_GLOBAL_POSITION_INT)
            if frame is None and ids:
                frame = self._frame(t_us, est, nav)
            ends_tick = bool(ids) and ids[-1] == tm.ID_ATTITUDE
            head = [msg_for(i) for i in (ids[:-1] if ends_tick else ids)]
            groups: list[tuple[list[mavlink.MAVLink_message], int, int]] = [(head, *_AUTOPILOT)]
            for p in self.participants:
                if router.carries(
                    name, p.sysid, gcs=getattr(p, "gcs", False), own_platform_link=own_platform_link
                ):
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
        if self._barrier:  # what is due leaves together, then the barrier that ends the tick
            self._barrier_attempt = 0
            last = self.impairment.release_outgoing().get(LinkName.OFFBOARD)
            # not needed when nothing left on the offboard link (the client has nothing new to
            # read or answer), nor when the last datagram out is an ATTITUDE awaited (its answer
            # comes after everything the client read before: a barrier of its own)
            if last is not None and not (last.tag is not None and last.tag[0] in self.gate.awaiting):
                self._send_barrier()
        perf.lap("telemetry and participants")

        # the truth row of t_k (after the sends: it overlaps the client's turn in lockstep)
        self._log_row(t_s, plat)
        perf.lap("truth row")

        # receive
        if self.clock_mode is ClockMode.LOCKSTEP:
            self._lockstep_wait(t_s, nav)
        else:
            self._realtime_wait(pacer, t_s, nav)
        perf.lap("receive")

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
        perf.lap("control and physics")
        perf.end_tick()

    # ------------------------------------------------------------------ receive phases
    def _hold_for_client(self) -> None:
        """Lockstep: hold at t = 0 until a HEARTBEAT arrives on the offboard link, sending ours
        every ``[sitl] lockstep_hold_heartbeat_s`` of wall time meanwhile."""
        last_hb = -math.inf
        frame = None
        period_s = self.shell.sitl.lockstep_hold_heartbeat_s
        while not self._stop.is_set() and self.gate.holding:
            now = self._monotonic()
            if now - last_hb >= period_s:
                last_hb = now
                est = self.control.estimate(0, self.vehicle, self.landed, self.rng)
                frame = self._frame(0, est, self._nav(est))
                for name, link in self.links.items():  # discovery on the wall clock: past the impairment
                    if name is not LinkName.PLATFORM:
                        link.send_groups([([tm.heartbeat(frame)], *_AUTOPILOT)], direct=True)
            self._poll(min(0.1, period_s))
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

        With impairment the tick also waits for its barrier (sitl/clock.py).  An ATTITUDE still
        unanswered when the barrier's answer is in was lost or refused on the way (the answer came
        after everything the client read before): it is sent again at once, with a new barrier,
        so that this does not hang on the wall clock; a barrier lost is sent again (a new one)
        every ``lockstep_resend_s``.  Neither changes state: the client answers a repeat from its
        cache, and answers to a barrier not awaited are dropped.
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
                waited = (
                    f"SET_ATTITUDE_TARGET answering ATTITUDE time_boot_ms={self.gate.awaiting_ms}"
                    if self.gate.awaiting
                    else f"TIMESYNC answering the lockstep barrier ts1={self.gate.barrier}"
                )
                raise LockstepTimeout(
                    f"lockstep: no {waited} "
                    f"within {self.shell.sitl.lockstep_timeout_s} s of wall time; the companion must answer every "
                    "ATTITUDE on the offboard link (docs/CONTRACTS.md 'Lockstep'). Stopping."
                )
            if self._barrier and self.gate.barrier is None and self._barrier_attempt == 1:
                self._resend_unanswered(wall=False)
                self._send_barrier()
                resend.restart()
            if resend.expired:
                self._resend_unanswered()
                if self._barrier:
                    self._send_barrier()
                    self.barrier_resends += 1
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
            if self._barrier:
                frames = self._take_barrier_answers(frames)
                if not frames:
                    return
                if all(rx.msg.get_type() == "HEARTBEAT" for rx in frames):
                    # the client's wall-clock discovery beacon: the shell's, past the impairment
                    # (where it falls among the client's datagrams is the wall clock's)
                    self.gate = gate_offboard_message(self.gate, "HEARTBEAT", None)
                    self._pending.extend(frames)
                    return
            before = gate = self.gate
            newest_answer = -1
            has_answer = False
            for rx in frames:
                mtype = rx.msg.get_type()
                stamp = getattr(rx.msg, "time_boot_ms", None)
                gate = gate_offboard_message(gate, mtype, stamp)
                if mtype == "SET_ATTITUDE_TARGET":
                    has_answer = True
                    newest_answer = max(newest_answer, rx.msg.time_boot_ms)
            # Without a barrier an answer to nothing awaited is a second answer to a tick answered
            # already (to a resend that crossed the first answer, to a duplicated copy), or one to
            # an ATTITUDE not awaited (overtaken): dropped whole, so that nothing in it acts at a
            # tick that depends on when it happened to arrive.  With a barrier where an answer is
            # read is fixed, so only one to a tick answered already (a repeat, an overtaken
            # ATTITUDE's stale answer) is dropped.
            if self._barrier:
                repeat = newest_answer <= self._last_answered_ms
            else:
                repeat = gate.awaiting == before.awaiting
            if has_answer and repeat:
                self.duplicate_answers += 1
                return
            answered = set(before.awaiting) - set(gate.awaiting)  # the ticks (not the stamps) answered
            if answered:
                self._last_answered_ms = max(self._last_answered_ms, *answered)
            if self._barrier:
                self._last_answered_ms = max(self._last_answered_ms, newest_answer)
            self.gate = gate
            if not gate.awaiting:
                self._unanswered.clear()
        self._pending.extend(self.impairment.arrived(name, frames))

    def _release_incoming(self) -> None:
        self._pending.extend(self.impairment.release_incoming())

    def _attitude_left(self, ms: int, msg: mavlink.MAVLink_message, overtaken: bool = False) -> None:
        """An ATTITUDE went out on the offboard socket: in lockstep, await its answer.

        A copy of one that left already (awaited, answered, or not: impairment duplication), or
        one overtaken by a datagram packed after it (reordering, jitter: a signing peer refuses
        it), is not awaited: its answer, if any, is a duplicate answer.
        """
        if self.clock_mode is ClockMode.LOCKSTEP:
            newest = max(self._last_answered_ms, self._newest_left_ms, max(self.gate.awaiting, default=-1))
            self._newest_left_ms = max(self._newest_left_ms, ms)
            if ms > newest and not overtaken:
                self.gate = gate_attitude_sent(self.gate, ms)
                self._unanswered[ms] = msg

    def _send_barrier(self) -> None:
        """End the tick with a barrier (sitl/clock.py): a TIMESYNC request past the impairment."""
        token = barrier_token(self.t_us, self._barrier_attempt)
        self._barrier_attempt += 1
        self.gate = gate_barrier_sent(self.gate, token)
        barrier = mavlink.MAVLink_timesync_message(0, token)
        self.links[LinkName.OFFBOARD].send_groups([([barrier], *_AUTOPILOT)], direct=True)

    def _take_barrier_answers(self, frames: list[Received]) -> list[Received]:
        """The frames but the TIMESYNC answers, which are the barrier's (never acted on)."""
        rest = []
        for rx in frames:
            m = rx.msg
            if m.get_type() == "TIMESYNC" and m.tc1 != 0:
                self.gate = gate_barrier_answered(self.gate, m.ts1)
            else:
                rest.append(rx)
        return rest

    def _resend_unanswered(self, wall: bool = True) -> None:
        """Send the unanswered ATTITUDEs again, past the impairment model (a loss outside;
        ``wall``: after ``lockstep_resend_s`` of wall time, else on the barrier's answer)."""
        if not self.gate.awaiting:
            return
        link = self.links[LinkName.OFFBOARD]
        for ms in sorted(set(self.gate.awaiting)):
            msg = self._unanswered.get(ms)
            if msg is not None:
                link.send_groups([([msg], *_AUTOPILOT)], direct=True)
        self.lockstep_resends += 1
        log.log(
            logging.WARNING if wall else logging.INFO,
            "lockstep: no answer to ATTITUDE time_boot_ms=%s %s; sent it again",
            self.gate.awaiting_ms,
            f"after {self.shell.sitl.lockstep_resend_s:.2f} s" if wall else "when the barrier's answer came",
        )

    # ------------------------------------------------------------------ message handling
    def _handle(self, rx: Received, t_s: float, nav: ap.Nav) -> None:
        msg = rx.msg
        where = router.route(rx.link, msg, [(p.sysid, p.compid) for p in self.participants])
        if where.heartbeat:
            if msg.type == _GCS_TYPE:
                self._gcs_type_seen.add(rx.link)
                self._gcs_sysids.add(msg.get_srcSystem())
            return
        if where.refused is not None:
            self._carry_out((where.refused,), t_s)
            return
        if where.autopilot and getattr(msg, "target_system", None) in (0, 1):
            # services of the autopilot that a participant provides (the gimbal manager)
            for p in self.participants:
                takes = getattr(p, "takes_for_autopilot", None)
                if takes is not None and takes(msg):
                    self._to_participant(p, rx)
                    return
        for i in where.participants:
            self._to_participant(self.participants[i], rx)
        if not where.autopilot:
            return
        mtype = msg.get_type()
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
        link = self.links[rx.link]
        command = msg.command
        if command in ap.COMMANDS:
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            params = commandservice.command_params(msg)
            new_state, fx = ap.handle_command(self.settings, self.state, t_s, command, params, nav)
            link.send([commandservice.ack(command, r, src) for r in fx.acks], *_AUTOPILOT)
            self._apply(new_state, replace(fx, acks=()), t_s)
            return
        est = self.control.last_estimate
        schedule, replies, effects = commandservice.handle(
            self.schedules[rx.link],
            msg,
            self._frame(self.t_us, est, nav),
            offboard_link=rx.link is LinkName.OFFBOARD,
            gps_fix=est is None or est.gps_fix,
            gcs_sysids=frozenset(self._gcs_sysids),
        )
        self.schedules[rx.link] = schedule
        self._carry_out(effects, t_s)
        for reply in replies:  # the ACK, then what it asked for: a datagram each
            link.send([reply], *_AUTOPILOT)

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

    def _on_param(self, rx: Received, t_s: float, nav: ap.Nav) -> None:
        store, replies, effects = paramservice.handle(self.params, rx.msg, frozenset(self._gcs_sysids))
        if store is not self.params:
            self.params = store
            self.settings = ap.settings_from(self.shell.autopilot, self.params)
            self.control.set_params(self.params)
        self._carry_out(effects, t_s)
        if replies:
            self.links[rx.link].send(replies, *_AUTOPILOT)

    def _on_mission(self, rx: Received, t_s: float, nav: ap.Nav) -> None:
        self.links[rx.link].send(missionservice.handle(rx.msg), *_AUTOPILOT)

    def _on_timesync(self, rx: Received, t_s: float, nav: ap.Nav) -> None:
        replies = timesync.handle(rx.msg, self.t_us)
        if replies:
            self.links[rx.link].send(replies, *_AUTOPILOT)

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

    def _carry_out(self, effects: Iterable[Effect], t_s: float) -> None:
        """A service's effects, in order: log events (``BAD_INPUT`` counted too), STATUSTEXT."""
        for fx in effects:
            if isinstance(fx, Announcement):
                self._statustext(fx.severity, fx.text)
            elif fx.kind == BAD_INPUT:
                self._bad(t_s, **dict(fx.data))
            else:
                self._event(t_s, fx.kind, **dict(fx.data))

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
        battery = battery_at(self.physics.battery, t_us / 1e6)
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
            baro_alt_amsl_m=est.baro_alt_amsl_m,
            range_m=est.range_m,
            range_min_m=self.physics.sensors.range_min_m,
            range_max_m=self.physics.sensors.range_max_m,
            battery_remaining_pct=battery.remaining_pct,
            battery_voltage_v=battery.voltage_v,
            prearm_ok=True,
            time_unix_us=self._boot_unix_us + t_us,
        )


_HANDLERS: dict[str, Callable[[SitlApp, Received, float, ap.Nav], None]] = {
    "COMMAND_LONG": SitlApp._on_command,
    "COMMAND_INT": SitlApp._on_command,
    "SET_ATTITUDE_TARGET": SitlApp._on_setpoint,
    **{mtype: SitlApp._on_param for mtype in paramservice.MESSAGES},
    **{mtype: SitlApp._on_mission for mtype in missionservice.MESSAGES},
    **{mtype: SitlApp._on_timesync for mtype in timesync.MESSAGES},
}


def run_in_thread(app: SitlApp) -> threading.Thread:
    """Start ``app.run()`` on a daemon thread (tests); stop with ``app.stop()`` then ``join()``."""
    th = threading.Thread(target=app.run, name="sitl", daemon=True)
    th.start()
    return th
