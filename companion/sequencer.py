"""The flight sequence around the landing: connect, configure, arm, take off, OFFBOARD, land, disarm.

A pure state machine in autopilot time. It issues standard MAVLink commands one at a
time, checks every COMMAND_ACK, retries on timeout or TEMPORARILY_REJECTED, and counts a
mode change only once the autopilot's HEARTBEAT shows it (PX4 1.16 ACKs DO_SET_MODE with
ACCEPTED at once and may then reject it). The landing itself (SEARCH .. LANDED) is the
supervisor's, inside the flight core; this machine only hands over to it and takes back.

``advance(cfg, seq, inputs, platform_alt_amsl_m, flight_done, flight_aborted, abort_mode) ->
(seq, commands)`` is called on every attitude sample (``commands`` pairs each command with its
confirmation count; notes go to ``seq.log``) and ``on_ack(cfg, seq, t_s, command, result)`` on
every COMMAND_ACK addressed to us.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from companion.inputs import InputState

NAN = float("nan")
LANDED_IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR


class Stage(enum.Enum):
    WAIT_AUTOPILOT = "wait_autopilot"
    CONFIGURE = "configure"
    WAIT_READY = "wait_ready"
    ARM = "arm"
    TAKEOFF = "takeoff"
    OFFBOARD = "offboard"
    FLIGHT = "flight"
    LAND_BACK = "land_back"  # bring-up: the autopilot lands where it took off
    DISARM = "disarm"
    HOLD = "hold"
    DONE = "done"
    FAILED = "failed"


class Outcome(enum.Enum):
    """How the sequence ended (None while it runs)."""

    LANDED = "LANDED"
    ABORTED = "ABORTED"
    FAILED = "FAILED"


@dataclass(frozen=True, slots=True)
class SequencerConfig:
    """Timings in autopilot seconds; heights in metres."""

    search_altitude_m: float = 2.5  # takeoff height above the deck
    ack_timeout_s: float = 0.6
    max_tries: int = 6
    mode_confirm_timeout_s: float = 2.5
    ready_timeout_s: float = 30.0
    takeoff_timeout_s: float = 30.0
    takeoff_tolerance_m: float = 0.3
    retry_delay_s: float = 0.5
    # hand over to OFFBOARD only once the climb has settled: PX4 ends AUTO.TAKEOFF 0.65-0.8 m below
    # the target still climbing at ~0.6 m/s (docs/GAINS.md); |v_z| below this for handover_settle_s
    handover_climb_rate_m_s: float = 0.25
    handover_settle_s: float = 0.5
    # bring-up ([companion] mode = "bringup", or --bringup): take off to search_altitude_m above
    # the take-off point, hold in OFFBOARD for bringup_hold_s, land back in AUTO.LAND; no platform
    bringup: bool = False
    bringup_hold_s: float = 10.0
    land_back_timeout_s: float = 60.0
    # near-deck loss of the companion (companion/descentparams.py): during the descent the autopilot's
    # COM_OF_LOSS_T is this (0 = leave it) and COM_OBL_RC_ACT this action (3 = Return: climbs first)
    descent_offboard_loss_s: float = 0.3
    descent_loss_action: int = 3

    def __post_init__(self) -> None:
        from companion.descentparams import check

        check(self.descent_offboard_loss_s, self.descent_loss_action)

    message_rates_hz: tuple[tuple[int, float], ...] = (
        (mavlink.MAVLINK_MSG_ID_ATTITUDE, 100.0),
        (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0),
        (mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR, 30.0),
        (mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, -1.0),  # not used: disabled to save the link
        (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, -1.0),
    )


@dataclass(frozen=True, slots=True)
class Command:
    """One COMMAND_LONG to send (target system/component, id, 7 params)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    target: tuple[int, int] = (1, 1)
    essential: bool = True


@dataclass(frozen=True, slots=True)
class Pending:
    cmd: Command
    sent_t_s: float
    tries: int
    accepted: bool = False
    retry_at_t_s: float | None = None


@dataclass(frozen=True, slots=True)
class SequencerState:
    stage: Stage = Stage.WAIT_AUTOPILOT
    stage_t_s: float = 0.0
    queue: tuple[Command, ...] = ()
    pending: Pending | None = None
    outcome: Outcome | None = None
    reason: str = ""
    takeoff_alt_amsl_m: float | None = None
    flight_started: bool = False
    takeoff_seen: bool = False
    log: tuple[str, ...] = field(default=())
    round_trips_s: tuple[float, ...] = ()  # COMMAND_LONG -> first COMMAND_ACK, autopilot time
    settled_since_t_s: float | None = None  # climb rate below handover_climb_rate_m_s since


def set_interval(msg_id: int, rate_hz: float) -> Command:
    interval_us = -1.0 if rate_hz < 0 else (0.0 if rate_hz == 0 else 1e6 / rate_hz)
    return Command(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
        (float(msg_id), interval_us, NAN, NAN, NAN, NAN, 0.0),
        essential=False,
    )


def set_mode(name: str, armed: bool) -> Command:
    """DO_SET_MODE with pymavlink's PX4 map (param1 carries the armed flag as MAVSDK does)."""
    base, main, sub = mavutil.px4_map[name]
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    del base
    return Command(mavlink.MAV_CMD_DO_SET_MODE, (float(flags), float(main), float(sub), NAN, NAN, NAN, NAN))


def arm(on: bool) -> Command:
    return Command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0 if on else 0.0, 0.0, NAN, NAN, NAN, NAN, NAN))


def takeoff(alt_amsl_m: float) -> Command:
    return Command(mavlink.MAV_CMD_NAV_TAKEOFF, (NAN, NAN, NAN, NAN, NAN, NAN, alt_amsl_m))


def _to(seq: SequencerState, stage: Stage, t_s: float, note: str) -> SequencerState:
    return replace(seq, stage=stage, stage_t_s=t_s, log=(*seq.log, f"{stage.value}: {note}"))


def _fail(seq: SequencerState, t_s: float, reason: str) -> SequencerState:
    seq = _to(seq, Stage.FAILED, t_s, reason)
    return replace(seq, outcome=Outcome.FAILED, reason=reason, queue=(), pending=None)


def on_ack(
    cfg: SequencerConfig, seq: SequencerState, t_s: float, command: int, result: int
) -> SequencerState:
    """Take a COMMAND_ACK for the pending command; acks for anything else are ignored."""
    p = seq.pending
    if p is None or p.cmd.command != command:
        return seq
    if p.tries == 1 and not p.accepted and len(seq.round_trips_s) < 16:
        seq = replace(seq, round_trips_s=(*seq.round_trips_s, t_s - p.sent_t_s))
    if result == mavlink.MAV_RESULT_ACCEPTED:
        return replace(seq, pending=replace(p, accepted=True))
    if result == mavlink.MAV_RESULT_IN_PROGRESS:
        return replace(seq, pending=replace(p, sent_t_s=t_s))
    if result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED and p.tries < cfg.max_tries:
        return replace(seq, pending=replace(p, accepted=False, retry_at_t_s=t_s + cfg.retry_delay_s))
    name = mavlink.enums["MAV_CMD"][command].name if command in mavlink.enums["MAV_CMD"] else str(command)
    verdict = (
        mavlink.enums["MAV_RESULT"][result].name if result in mavlink.enums["MAV_RESULT"] else str(result)
    )
    if not p.cmd.essential:
        return replace(seq, pending=None, log=(*seq.log, f"{name} refused ({verdict}); going on without it"))
    return _fail(seq, t_s, f"{name} refused by the autopilot: {verdict} after {p.tries} tries")


def _mode_shown(cmd: Command, inputs: InputState) -> bool:
    if cmd.command != mavlink.MAV_CMD_DO_SET_MODE:
        return True
    main, sub = int(cmd.params[1]), int(cmd.params[2])
    return ((inputs.custom_mode >> 16) & 0xFF) == main and (
        main != 4 or ((inputs.custom_mode >> 24) & 0xFF) == sub
    )


def _command_done(cmd: Command, inputs: InputState) -> bool:
    """A command counts as done once the autopilot shows its effect (where it has one)."""
    if cmd.command == mavlink.MAV_CMD_DO_SET_MODE:
        return _mode_shown(cmd, inputs)
    if cmd.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
        return inputs.armed == (cmd.params[0] == 1.0)
    return True


def _service(
    cfg: SequencerConfig, seq: SequencerState, inputs: InputState
) -> tuple[SequencerState, list[tuple[Command, int]]]:
    """Send, resend or complete the pending command and pull the next one from the queue."""
    t = inputs.t_s
    out: list[tuple[Command, int]] = []
    p = seq.pending
    if p is not None:
        if p.accepted and _command_done(p.cmd, inputs):
            seq = replace(seq, pending=None)
            p = None
        elif p.accepted and t - p.sent_t_s > cfg.mode_confirm_timeout_s:
            p = replace(p, accepted=False, retry_at_t_s=t)
        if p is not None:
            due = p.retry_at_t_s if p.retry_at_t_s is not None else p.sent_t_s + cfg.ack_timeout_s
            if not p.accepted and t >= due:
                if p.tries >= cfg.max_tries:
                    if not p.cmd.essential:
                        seq = replace(
                            seq, pending=None, log=(*seq.log, f"command {p.cmd.command} unanswered; skipped")
                        )
                        p = None
                    else:
                        return _fail(seq, t, f"command {p.cmd.command} unanswered after {p.tries} tries"), out
                else:
                    p = Pending(p.cmd, t, p.tries + 1)
                    out.append((p.cmd, p.tries - 1))
            if p is not None:
                seq = replace(seq, pending=p)
    if seq.pending is None and seq.queue:
        cmd, rest = seq.queue[0], seq.queue[1:]
        seq = replace(seq, queue=rest, pending=Pending(cmd, t, 1))
        out.append((cmd, 0))
    return seq, out


AIRBORNE = (
    mavlink.MAV_LANDED_STATE_IN_AIR,
    mavlink.MAV_LANDED_STATE_TAKEOFF,
    mavlink.MAV_LANDED_STATE_LANDING,
)


def missing_for_arming(
    cfg: SequencerConfig, inputs: InputState, platform_alt_amsl_m: float | None
) -> list[str]:
    """What is still missing before arming, each named (empty: ready)."""
    missing = []
    if not inputs.prearm_ok:
        missing.append("the autopilot's pre-arm checks (SYS_STATUS)")
    if inputs.vehicle_fix is None:
        missing.append("vehicle GPS (GLOBAL_POSITION_INT from 1/1)")
    if not cfg.bringup and platform_alt_amsl_m is None:
        missing.append("platform GPS (GLOBAL_POSITION_INT from system 2)")
    return missing


def idle(seq: SequencerState) -> bool:
    return seq.pending is None and not seq.queue


def advance(  # noqa: C901 (complexity 29: to be split, issue 13)
    cfg: SequencerConfig,
    seq: SequencerState,
    inputs: InputState,
    platform_alt_amsl_m: float | None,
    flight_done: bool,
    flight_aborted: bool,
    abort_mode: str = "LOITER",
) -> tuple[SequencerState, list[tuple[Command, int]]]:
    """One step of the sequence at autopilot time ``inputs.t_s``.

    Returns the new state and the commands to send now, each with its confirmation count.
    """
    t = inputs.t_s
    st = seq.stage
    if st is Stage.TAKEOFF and inputs.mode == "TAKEOFF" and not seq.takeoff_seen:
        seq = replace(seq, takeoff_seen=True)
    if st is Stage.WAIT_AUTOPILOT and inputs.heartbeat_t_s is not None:
        queue = tuple(set_interval(mid, hz) for mid, hz in cfg.message_rates_hz)
        seq = replace(_to(seq, Stage.CONFIGURE, t, "autopilot found"), queue=queue)
    elif st is Stage.CONFIGURE and idle(seq):
        seq = _to(seq, Stage.WAIT_READY, t, "message rates set")
    elif st is Stage.WAIT_READY:
        airborne = inputs.armed and inputs.landed_state in AIRBORNE
        if inputs.armed and inputs.mode == "OFFBOARD":
            seq = replace(_to(seq, Stage.FLIGHT, t, "already flying offboard"), flight_started=True)
        elif airborne:
            # a restarted companion takes over a flying vehicle, whatever mode it is in
            seq = replace(
                _to(seq, Stage.OFFBOARD, t, f"taking over a vehicle in the air ({inputs.mode})"),
                queue=(set_mode("OFFBOARD", True),),
                flight_started=True,
            )
        elif not missing_for_arming(cfg, inputs, platform_alt_amsl_m):
            assert inputs.vehicle_fix is not None
            base = inputs.vehicle_fix.alt_amsl_m if cfg.bringup else platform_alt_amsl_m
            assert base is not None
            alt = base + cfg.search_altitude_m
            if inputs.armed:
                seq = replace(
                    _to(seq, Stage.TAKEOFF, t, "already armed"), takeoff_alt_amsl_m=alt, queue=(takeoff(alt),)
                )
            else:
                seq = replace(
                    _to(seq, Stage.ARM, t, "ready to arm"), takeoff_alt_amsl_m=alt, queue=(arm(True),)
                )
        elif t - seq.stage_t_s > cfg.ready_timeout_s:
            what = ", ".join(missing_for_arming(cfg, inputs, platform_alt_amsl_m))
            seq = _fail(seq, t, f"not ready after {cfg.ready_timeout_s:.0f} s: waiting for {what}")
    elif st is Stage.ARM and idle(seq):
        seq = replace(_to(seq, Stage.TAKEOFF, t, "armed"), queue=(takeoff(seq.takeoff_alt_amsl_m or 0.0),))
    elif st is Stage.TAKEOFF and idle(seq):
        fix = inputs.vehicle_fix
        target = seq.takeoff_alt_amsl_m
        reached = (
            fix is not None and target is not None and abs(fix.alt_amsl_m - target) < cfg.takeoff_tolerance_m
        )
        # PX4 ends AUTO.TAKEOFF in Hold once it is at the altitude: that counts as reached too
        finished = seq.takeoff_seen and inputs.mode == "LOITER" and inputs.landed_state == LANDED_IN_AIR
        slow = abs(inputs.v_ned_m_s[2]) < cfg.handover_climb_rate_m_s and inputs.landed_state == LANDED_IN_AIR
        since = seq.settled_since_t_s if slow else None
        if slow and since is None:
            since = t
        if since != seq.settled_since_t_s:
            seq = replace(seq, settled_since_t_s=since)
        settled = since is not None and t - since >= cfg.handover_settle_s
        if ((reached and inputs.mode in ("TAKEOFF", "LOITER")) or finished) and settled:
            where = f"{fix.alt_amsl_m:.1f} m AMSL" if fix is not None else "take-off done"
            seq = replace(
                _to(seq, Stage.OFFBOARD, t, f"at {where}, climb settled"),
                queue=(set_mode("OFFBOARD", True),),
                flight_started=True,
            )
        elif t - seq.stage_t_s > cfg.takeoff_timeout_s:
            seq = _fail(seq, t, "take-off did not reach the search altitude")
    elif st is Stage.OFFBOARD and idle(seq):
        seq = _to(seq, Stage.FLIGHT, t, "OFFBOARD shown by the heartbeat")
    elif (
        st is Stage.FLIGHT
        and cfg.bringup
        and inputs.mode == "OFFBOARD"
        and t - seq.stage_t_s >= cfg.bringup_hold_s
    ):
        seq = replace(
            _to(seq, Stage.LAND_BACK, t, f"held {cfg.bringup_hold_s:g} s in OFFBOARD: landing back"),
            queue=(set_mode("LAND", True),),
        )
    elif st is Stage.LAND_BACK:
        if not inputs.armed:
            seq = replace(_to(seq, Stage.DONE, t, "landed back and disarmed"), outcome=Outcome.LANDED)
        elif t - seq.stage_t_s > cfg.land_back_timeout_s:
            seq = _fail(seq, t, f"not disarmed {cfg.land_back_timeout_s:g} s after AUTO.LAND")
    elif st is Stage.FLIGHT:
        if flight_done:
            if inputs.armed:
                seq = replace(_to(seq, Stage.DISARM, t, "touchdown complete"), queue=(arm(False),))
            else:
                seq = replace(_to(seq, Stage.DONE, t, "autopilot disarmed"), outcome=Outcome.LANDED)
        elif flight_aborted:
            seq = replace(
                _to(seq, Stage.HOLD, t, f"landing aborted: {abort_mode}"), queue=(set_mode(abort_mode, True),)
            )
        elif inputs.mode != "OFFBOARD":
            seq = replace(
                _to(seq, Stage.HOLD, t, f"autopilot left OFFBOARD ({inputs.mode})"), outcome=Outcome.ABORTED
            )
    elif st is Stage.DISARM and (idle(seq) or not inputs.armed):
        seq = replace(
            _to(seq, Stage.DONE, t, "disarmed on the deck"), outcome=Outcome.LANDED, queue=(), pending=None
        )
    elif st is Stage.HOLD and idle(seq) and seq.outcome is None:
        seq = replace(seq, outcome=Outcome.ABORTED, reason="landing aborted; vehicle in Hold")
    if st is Stage.DISARM and not inputs.armed:
        return seq, []
    return _service(cfg, seq, inputs)


def command_long(cmd: Command, confirmation: int) -> mavlink.MAVLink_command_long_message:
    """The COMMAND_LONG message for ``cmd``."""
    p = cmd.params
    return mavlink.MAVLink_command_long_message(
        cmd.target[0], cmd.target[1], cmd.command, min(confirmation, 255), *p
    )
