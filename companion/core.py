"""The companion's deterministic core: MAVLink messages in, MAVLink messages out.

:class:`CompanionCore` owns no socket and reads no clock: every decision is a function
of the messages it has been given, in order, and of the autopilot time they carry. The
daemon (``companion/daemon.py``) feeds it from the link; the replay
(``companion/replay.py``) feeds it from a tlog. Both therefore produce the same
setpoints for the same inputs.

Per ATTITUDE sample of the autopilot it runs one control step and answers with exactly
one SET_ATTITUDE_TARGET carrying that sample's ``time_boot_ms`` (the lockstep contract,
docs/CONTRACTS.md), preceded by any command, heartbeat or STATUSTEXT due.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from pymavlink.dialects.v20 import common as mavlink

from companion import descentparams as dp
from companion import inputs as inp
from companion import loopdelay as ld
from companion import sequencer as sq
from companion.flight import (
    FLIGHT_KEYS,
    FlightConfig,
    FlightInputError,
    FlightInputs,
    FlightOutput,
    FlightState,
    flight_step,
    initial_flight_state,
    load_flight_config,
    schedule_gains,
)
from companion.gimbal_pointing import PointingState, flight_config_for_mount, pointing_step
from companion.innerloop import latency_from_round_trips
from companion.measurements import VisionFix
from companion.vision import Mount, VisionFrontEnd
from companion.vision_config import GimbalPointing, VisionConfig, load_vision_config
from missionfile import Mission, bind

OUR_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
#: the supervisor's abort action -> the PX4 mode (pymavlink's name) the daemon commands
ABORT_MODES = {"hold": "LOITER", "land": "LAND", "rtl": "RTL"}
ATTITUDE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE


class CompanionMode(enum.Enum):
    LAND = "land"  # the mission: home on the platform and land on it
    BRINGUP = "bringup"  # first flight on a new vehicle: take off, hold in OFFBOARD, land back; no platform


@dataclass(frozen=True, slots=True)
class CompanionTable:
    """The daemon's keys of the ``[companion]`` table."""

    mode: CompanionMode = CompanionMode.LAND
    search_altitude_m: float = 2.5  # take-off height above the deck (bring-up: above the take-off point)
    hover_thrust: float = 0.5  # fallback for MPC_THR_HOVER when the autopilot does not tell
    heartbeat_period_s: float = 1.0
    vision_restart_s: float = 2.0  # re-request the image stream after this long without a frame
    request_retry_s: float = 1.0  # unanswered requests (camera calibration, parameters) go again this often
    linger_s: float = 1.0  # keep answering ticks this long after the sequence ends

    def __post_init__(self) -> None:
        if not 0.0 < self.hover_thrust < 1.0:
            raise ValueError(f"hover_thrust must be in (0, 1) (got {self.hover_thrust})")
        if not self.search_altitude_m > 0.5:
            raise ValueError(
                f"search_altitude_m must be > 0.5 m above the deck (got {self.search_altitude_m})"
            )


@dataclass(frozen=True, slots=True)
class LinkTable:
    """``[companion.link]``: the shell's link settings."""

    signing_key_hex: str = ""  # 64 hex digits: MAVLink 2 signing on; unsigned/badly signed frames refused
    signing_state_file: str = ""  # keeps the signing stream table between runs ("" = none; docs/SIGNING.md)
    link_timeout_s: float = 5.0  # wall seconds without an autopilot message: the link is lost

    def __post_init__(self) -> None:
        if self.signing_key_hex:
            try:
                ok = len(bytes.fromhex(self.signing_key_hex)) == 32
            except ValueError:
                ok = False
            if not ok:
                raise ValueError("signing_key_hex must be 64 hex digits (a 32-byte MAVLink 2 signing key)")
        if not self.link_timeout_s > 0:
            raise ValueError(f"link_timeout_s must be > 0 (got {self.link_timeout_s})")

    @property
    def signing_key(self) -> bytes | None:
        return bytes.fromhex(self.signing_key_hex) if self.signing_key_hex else None


@dataclass(frozen=True, slots=True)
class CompanionConfig:
    table: CompanionTable = field(default_factory=CompanionTable)
    link: LinkTable = field(default_factory=LinkTable)
    sequencer: sq.SequencerConfig = field(default_factory=sq.SequencerConfig)
    freshness: inp.Freshness = field(default_factory=inp.Freshness)
    flight: FlightConfig = field(default_factory=FlightConfig)
    vision: VisionConfig = field(default_factory=VisionConfig)
    loop_delay: ld.LoopDelayConfig = field(default_factory=ld.LoopDelayConfig)


# keys of [companion] that other binders own: the flight core's (controller, mass_kg and its
# sub-tables, from the flight binder itself) and the daemon's and the vision's sub-tables
OTHERS = FLIGHT_KEYS | {"vision", "link", "sequencer", "freshness", "loop_delay"}


def load_companion_config(mission: Mission | None) -> CompanionConfig:
    """Bind the ``[companion]`` tables of a mission file (errors name the file and the key)."""
    table = bind(mission, "companion", CompanionTable, allow=OTHERS)
    seq_cfg = bind(mission, "companion.sequencer", sq.SequencerConfig)
    seq_cfg = replace(
        seq_cfg, search_altitude_m=table.search_altitude_m, bringup=table.mode is CompanionMode.BRINGUP
    )
    return CompanionConfig(
        table=table,
        sequencer=seq_cfg,
        link=bind(mission, "companion.link", LinkTable),
        freshness=bind(mission, "companion.freshness", inp.Freshness),
        flight=load_flight_config(mission),
        vision=load_vision_config(mission),
        loop_delay=bind(mission, "companion.loop_delay", ld.LoopDelayConfig),
    )


class CompanionCore:
    """Messages in, messages out; see the module docstring."""

    def __init__(self, cfg: CompanionConfig, on_step: Callable[[float, object], None] | None = None) -> None:
        self.cfg = cfg
        self.inputs = inp.InputState()
        self.seq = sq.SequencerState()
        self.flight_state: FlightState | None = None
        self.flight_output: FlightOutput | None = None
        self.flight_cfg: FlightConfig | None = None  # cfg.flight with the scheduled gains (innerloop.py)
        self.link_latency_s: float | None = None  # measured from the command round trips
        self.delay = ld.DelayEstimator()  # the loop delay in flight (TIMESYNC probes, loopdelay.py)
        self.governor: ld.Governor | None = None  # re-schedules the gains on it, once flying
        self._swings = ld.SwingDetector()  # the rate commands' oscillation guard (G9)
        self.vision = VisionFrontEnd(cfg.vision, defer_frames=True)
        self.ticked = False  # the last message handled was a control tick (then run background())
        self.on_step = on_step
        self._fix: VisionFix | None = None
        self._last_heartbeat_t_s: float | None = None
        self._log_sent = 0
        self._statustext_id = 0  # STATUSTEXT.id of the last long (chunked) text
        self._vision_requested_t_s: float | None = None
        self._last_frame_t_s: float | None = None
        self._frames_seen = 0
        self._done_t_s: float | None = None
        self._param_t_s: float | None = None
        self._managed_original: dict[str, float] = {}  # the autopilot's values before we set any
        self._managed_sent_t_s: dict[str, float] = {}
        self._managed_read_t_s: float | None = None
        self._new_transitions: list = []
        self._last_setpoint: tuple[float, tuple[float, float, float]] = (
            cfg.table.hover_thrust,
            (0.0, 0.0, 0.0),
        )
        self.rejected_samples = 0
        self.transitions: list[str] = []
        self._pointing = PointingState()

    # ------------------------------------------------------------------ queries
    @property
    def outcome(self) -> sq.Outcome | None:
        return self.seq.outcome

    @property
    def finished(self) -> bool:
        """True once the sequence has ended and the linger time has passed."""
        return self._done_t_s is not None and self.inputs.t_s - self._done_t_s >= self.cfg.table.linger_s

    # ------------------------------------------------------------------ input
    def handle(self, msg) -> list:
        """Take one received message; return the messages to send, in order."""
        if msg.get_type() == "BAD_DATA":
            return []
        self.ticked = False
        self.inputs = inp.fold(self.inputs, msg)
        fix = self.vision.on_message(msg)
        if fix is not None:
            self._fix = fix
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "COMMAND_ACK" and src == inp.AUTOPILOT and _for_us(msg):
            self.seq = sq.on_ack(self.cfg.sequencer, self.seq, self.inputs.t_s, msg.command, msg.result)
            return []
        if kind == "TIMESYNC" and src == inp.AUTOPILOT and msg.tc1 != 0:
            self.delay = ld.answered(self.delay, msg.ts1, msg.tc1)
            return []
        if kind == "ATTITUDE" and src == inp.AUTOPILOT:
            self.ticked = True
            return self._tick(msg.time_boot_ms)
        return []

    def background(self) -> None:
        """The work that may overlap the autopilot's next integration step: image decoding and
        detection of the frames completed before the tick just answered. Call it after sending
        a tick's answer (``ticked``); its fix is used at the next tick. Replay calls it at the
        same point, so the result does not depend on timing."""
        self.ticked = False
        fix = self.vision.process_deferred()
        if fix is not None:
            self._fix = fix

    def stop_messages(self, confirmation: int = 0) -> list:
        """What to send before exiting on SIGTERM: put the vehicle in Hold if it is flying
        (``confirmation``: 0 the first time, counted up on each resend, as MAVLink asks)."""
        if self.inputs.armed and self.inputs.mode not in ("LOITER", "LAND"):
            return [sq.command_long(sq.set_mode("LOITER", True), min(confirmation, 255))]
        return []

    # ------------------------------------------------------------------ tick
    def _tick(self, time_boot_ms: int) -> list:
        t = time_boot_ms / 1000.0
        out: list = []
        cfg = self.cfg
        if self._last_heartbeat_t_s is None or t - self._last_heartbeat_t_s >= cfg.table.heartbeat_period_s:
            self._last_heartbeat_t_s = t
            out.append(heartbeat())
        out.extend(self._vision_requests(t))
        out.extend(self._gimbal_pointing(t))
        out.extend(self._param_requests(t))
        out.extend(self._descent_params(t))

        flight_done = self.flight_output is not None and self.flight_output.request_disarm
        flight_aborted = self.flight_output is not None and self.flight_output.phase.name == "ABORT"
        platform_fix = self.inputs.platform_fix
        platform_alt = platform_fix.alt_amsl_m if platform_fix is not None else None
        abort_mode = ABORT_MODES[cfg.flight.supervisor.abort_action.value]
        self.seq, commands = sq.advance(
            cfg.sequencer, self.seq, self.inputs, platform_alt, flight_done, flight_aborted, abort_mode
        )
        out.extend(sq.command_long(c, n) for c, n in commands)

        thrust_norm, rates = self._control(t)
        out.extend(self._statustexts())
        if self.seq.outcome is not None and self._done_t_s is None:
            self._done_t_s = t
        out.extend(self._delay_probe(t, time_boot_ms))
        out.append(attitude_target(time_boot_ms, thrust_norm, rates))
        return out

    def _governing(self) -> bool:
        return self.cfg.loop_delay.enabled and self.cfg.flight.inner_loop.schedule

    def _delay_probe(self, t_s: float, time_boot_ms: int) -> list:
        """A TIMESYNC request stamped with this tick's sample, sent with its setpoint (G6)."""
        ldc = self.cfg.loop_delay
        if (
            not self._governing()
            or self.inputs.heartbeat_t_s is None
            or not ld.probe_due(ldc, self.delay, t_s)
        ):
            return []
        ts1_ns = time_boot_ms * 1_000_000
        self.delay = ld.sent(ldc, self.delay, t_s, ts1_ns)
        return [mavlink.MAVLink_timesync_message(0, ts1_ns)]

    def _scheduled(self, latency_s: float | None) -> FlightConfig:
        """cfg.flight with the gains of (G1)-(G5) for ``latency_s`` (None: the configured or the
        start-up one), adapted to a gimbal mount."""
        flight = self.cfg.flight
        if latency_s is not None:
            flight = replace(flight, inner_loop=replace(flight.inner_loop, link_latency_s=latency_s))
        scheduled = schedule_gains(flight, self.link_latency_s)
        if self.vision.mount is Mount.GIMBAL:  # held down: the paper's vertical pole; or along the pole
            scheduled = flight_config_for_mount(scheduled, self.vision.mount, self.cfg.vision.gimbal_pointing)
        return scheduled

    def _govern(self, t_s: float) -> None:
        """(G7)/(G8): the in-flight estimate moves the schedule beyond its band, slewed."""
        g = self.governor
        if g is None:
            return
        ldc = self.cfg.loop_delay
        d = ld.loop_delay_s(ldc, self.delay, t_s)
        est = None if d is None else ld.equivalent_latency_s(d, self.cfg.flight.inner_loop.control_rate_hz)
        self.governor, why = ld.govern(ldc, g, t_s, est)
        if self.flight_output is not None:
            r = self.flight_output.rate_frd_rad_s
            self._swings, swinging = ld.swings(ldc, self._swings, t_s, (r[0], r[1]))
            if swinging:
                self.governor, why = ld.oscillation(ldc, self.governor)
        if why is not None:
            k3 = self._scheduled(self.governor.target_s).homing.k3_1_s
            self.transitions.append(f"{why} (k3 {k3:.2f}, slewed at {ldc.slew_s_per_s:g} s/s)")
        if self.governor.scheduled_s != g.scheduled_s:
            self.flight_cfg = self._scheduled(self.governor.scheduled_s)

    def _control(self, t_s: float) -> tuple[float, tuple[float, float, float]]:
        hover = self.inputs.hover_thrust or self.cfg.table.hover_thrust
        flying = self.seq.stage in (sq.Stage.OFFBOARD, sq.Stage.FLIGHT)
        if not (self.seq.flight_started and flying):
            # zero thrust until the autopilot says the vehicle is in the air (unknown = on the ground)
            idle = hover if self.inputs.landed_state in sq.AIRBORNE else 0.0
            return idle, (0.0, 0.0, 0.0)
        fi = self._flight_inputs(t_s)
        try:
            if self.flight_state is None:
                tick_s = 1.0 / self.cfg.flight.inner_loop.control_rate_hz
                self.link_latency_s = latency_from_round_trips(self.seq.round_trips_s, tick_s)
                self.flight_cfg = self._scheduled(None)
                if self.vision.mount is Mount.GIMBAL:
                    how = (
                        "view pole vertical"
                        if self.cfg.vision.gimbal_pointing is GimbalPointing.DOWN
                        else "pointed along the view pole"
                    )
                    self.transitions.append(f"camera on the gimbal 1/{self.vision.gimbal_compid}: {how}")
                self.flight_state = initial_flight_state(self.flight_cfg, fi)
                h = self.flight_cfg.homing
                self.transitions.append(
                    f"gains for link latency {self.link_latency_s or 0.0:.3f} s: k3 {h.k3_1_s:.2f}, "
                    f"K_mu {h.k_mu_1_s[0]:.2f}/{h.k_mu_1_s[2]:.2f}, k1 {h.k1_1_s:.2f}"
                )
                if self._governing():
                    loop = self.cfg.flight.inner_loop
                    floor = max(0.0, loop.link_latency_s)
                    start = (
                        loop.link_latency_s if loop.link_latency_s >= 0.0 else (self.link_latency_s or 0.0)
                    )
                    self.governor = ld.start(start, floor, t_s)
            else:
                self._govern(t_s)
            assert self.flight_cfg is not None
            self.flight_state, out = flight_step(self.flight_cfg, self.flight_state, fi)
        except FlightInputError as exc:
            # a sample the core cannot use: keep the last setpoint, skip the sample, say so once
            self.rejected_samples += 1
            if self.rejected_samples == 1:
                self.transitions.append(f"sample refused by the flight core: {exc}")
            return self._last_setpoint
        self.flight_output = out
        self._new_transitions.extend(out.transitions)
        if self.on_step is not None:
            self.on_step(t_s, out)
        air = self.cfg.flight.airframe
        thrust_norm = out.thrust_n / (air.mass_kg * air.gravity_m_s2) * hover
        thrust_norm = min(1.0, max(0.0, thrust_norm)) if math.isfinite(thrust_norm) else hover
        r = out.rate_frd_rad_s
        self._last_setpoint = (thrust_norm, (r[0], r[1], r[2]))
        return self._last_setpoint

    def _flight_inputs(self, t_s: float) -> FlightInputs:
        s, fresh = self.inputs, self.cfg.freshness
        p, v = inp.vehicle_position(s, t_s)
        fix, self._fix = self._fix, None
        if self.cfg.sequencer.bringup:  # no platform in a bring-up: the flight core holds where it is
            return FlightInputs(
                t_s=t_s, p_ned_m=p, v_ned_m_s=v, euler_rad=s.euler_rad, rate_frd_rad_s=s.rate_frd_rad_s,
                landed=s.landed_state == inp.LANDED_ON_GROUND,
            )  # fmt: skip
        return FlightInputs(
            t_s=t_s,
            p_ned_m=p,
            v_ned_m_s=v,
            euler_rad=s.euler_rad,
            rate_frd_rad_s=s.rate_frd_rad_s,
            p_rel_gps_ned_m=inp.relative_gps_ned_m(s, fresh),
            v_platform_ned_m_s=inp.platform_velocity_ned_m_s(s, fresh),
            vision=fix,
            chi=inp.chi(s, fresh),
            landed=s.landed_state == inp.LANDED_ON_GROUND,
            height_m=inp.height_m(s, fresh),
        )

    def _param_requests(self, t_s: float) -> list:
        """Ask for MPC_THR_HOVER (the autopilot's hover thrust) every request_retry_s until it answers."""
        if self.inputs.hover_thrust is not None or self.inputs.heartbeat_t_s is None:
            return []
        if self._param_t_s is not None and t_s - self._param_t_s < self.cfg.table.request_retry_s - 1e-9:
            return []
        self._param_t_s = t_s
        return [mavlink.MAVLink_param_request_read_message(1, 1, b"MPC_THR_HOVER", -1)]

    def _descent_params(self, t_s: float) -> list:
        """COM_OF_LOSS_T / COM_OBL_RC_ACT for the descent (companion/descentparams.py): read the
        autopilot's values first, set the descent's at DESCENT, restore them after; every request
        repeated each request_retry_s until the PARAM_VALUE shows it."""
        sc = self.cfg.sequencer
        if sc.descent_offboard_loss_s <= 0.0 or self.inputs.heartbeat_t_s is None:
            return []
        known = dict(self.inputs.params)
        for name, value in known.items():
            if name not in self._managed_original and name not in self._managed_sent_t_s:
                self._managed_original[name] = value
        retry = self.cfg.table.request_retry_s - 1e-9
        out: list = []
        unread = [n for n in dp.NAMES if n not in self._managed_original]
        if unread and (self._managed_read_t_s is None or t_s - self._managed_read_t_s >= retry):
            self._managed_read_t_s = t_s
            out.extend(mavlink.MAVLink_param_request_read_message(1, 1, n.encode(), -1) for n in unread)
        phase = self.flight_output.phase.name if self.flight_output is not None else ""
        descending = phase in ("DESCENT", "TOUCHDOWN") and self.seq.stage is sq.Stage.FLIGHT
        for name, value in dp.wanted(sc.descent_offboard_loss_s, sc.descent_loss_action, descending,
                                     self._managed_original).items():  # fmt: skip
            cur = known.get(name)
            if cur is not None and dp.same(name, cur, value):
                continue
            last = self._managed_sent_t_s.get(name)
            if last is None or t_s - last >= retry:
                self._managed_sent_t_s[name] = t_s
                out.append(dp.param_set(name, value))
        return out

    def _vision_requests(self, t_s: float) -> list:
        """Camera requests, only once the camera (1/100) has sent a HEARTBEAT: the stream and the
        calibration at once; the calibration again every request_retry_s until CAMERA_INFORMATION
        is in (a restarted companion needs it while the images still flow); the stream again
        whenever no whole frame came for vision_restart_s."""
        frames = self.vision.link.frames_ok
        if frames != self._frames_seen:
            self._frames_seen = frames
            self._last_frame_t_s = t_s
        last = self._last_frame_t_s if self._last_frame_t_s is not None else self._vision_requested_t_s
        if self.inputs.camera_heartbeat_t_s is None:
            return []
        uncalibrated = self.vision.intrinsics is None and (
            self._vision_requested_t_s is None
            or t_s - self._vision_requested_t_s >= self.cfg.table.request_retry_s - 1e-9
        )
        if uncalibrated or last is None or t_s - last >= self.cfg.table.vision_restart_s:
            self._vision_requested_t_s = t_s
            self._last_frame_t_s = None
            return list(self.vision.start_messages())
        return []

    def _gimbal_pointing(self, t: float) -> list:
        """The gimbal's pointing (companion/gimbal_pointing.py): nothing unless the camera rides a
        gimbal and ``[companion.vision] gimbal_look_ahead`` or ``gimbal_pointing = "pole"`` asks."""
        v = self.vision
        vc = self.cfg.vision
        active = vc.gimbal_look_ahead or vc.gimbal_pointing is GimbalPointing.POLE
        if v.mount is not Mount.GIMBAL or not active or v.gimbal_compid is None:
            return []
        out = self.flight_output
        searching = out is None or out.phase.name == "SEARCH"
        p_rel = inp.relative_gps_ned_m(self.inputs, self.cfg.freshness)
        pole = self.flight_state.pole_ned if self.flight_state is not None else None
        self._pointing, msgs = pointing_step(
            vc, self._pointing, t, searching, p_rel, self.inputs.euler_rad[2], v.gimbal_compid, pole
        )
        return msgs

    def _statustexts(self) -> list:
        lines = list(self.seq.log[self._log_sent :])
        self._log_sent = len(self.seq.log)
        lines.extend(f"{tr.to_phase.name}: {tr.reason}" for tr in self._new_transitions)
        self._new_transitions.clear()
        self.transitions.extend(lines)
        msgs: list = []
        for line in lines:
            if len(line) > STATUSTEXT_CHUNK:
                self._statustext_id = self._statustext_id % 65535 + 1
            msgs.extend(statustext_chunks(line, self._statustext_id))
        return msgs


def _for_us(msg) -> bool:
    ts = getattr(msg, "target_system", 0)
    tc = getattr(msg, "target_component", 0)
    return ts in (0, 1) and tc in (0, OUR_COMPONENT)


def heartbeat() -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
    )


STATUSTEXT_CHUNK = 50  # characters of text in one STATUSTEXT


def statustext(text: str) -> mavlink.MAVLink_statustext_message:
    return mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, text[:50].encode("ascii", "replace"))


def statustext_chunks(text: str, text_id: int) -> list[mavlink.MAVLink_statustext_message]:
    """A text longer than 50 characters as MAVLink 2 STATUSTEXT chunks: the same ``id`` (1..65535),
    ``chunk_seq`` 0, 1, ...; the last chunk is shorter than 50 (or an empty one follows), which
    ends the text for the receiver. A short text is one message with id 0 (not chunked)."""
    raw = text.encode("ascii", "replace")
    if len(raw) <= STATUSTEXT_CHUNK:
        return [statustext(text)]
    parts = [raw[i : i + STATUSTEXT_CHUNK] for i in range(0, len(raw), STATUSTEXT_CHUNK)]
    if len(parts[-1]) == STATUSTEXT_CHUNK:
        parts.append(b"")
    return [
        mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, part, text_id, seq)
        for seq, part in enumerate(parts)
    ]


def attitude_target(
    time_boot_ms: int, thrust_norm: float, rate_frd_rad_s: tuple[float, float, float]
) -> mavlink.MAVLink_set_attitude_target_message:
    """SET_ATTITUDE_TARGET with the attitude ignored: body rates (rad/s, FRD) + normalised thrust."""
    p, q, r = rate_frd_rad_s
    return mavlink.MAVLink_set_attitude_target_message(
        time_boot_ms, 1, 1, ATTITUDE_IGNORE, [1.0, 0.0, 0.0, 0.0], p, q, r, thrust_norm
    )
