"""The PX4-like commander: modes, arming, commands, offboard gating and failsafes (pure).

An :class:`AutopilotState` changes only through three pure functions, each returning the new
state and its :class:`Effects` (COMMAND_ACK results, STATUSTEXT announcements, log events):

- :func:`handle_command` for COMMAND_LONG / COMMAND_INT addressed to the autopilot
  (arm/disarm 400, DO_SET_MODE 176, NAV_TAKEOFF 22, NAV_LAND 21; other commands are answered
  by the shell: message intervals and requests, or UNSUPPORTED);
- :func:`handle_setpoint` for SET_ATTITUDE_TARGET (body rates FRD rad/s + normalised thrust);
- :func:`tick` once per control tick (arming delay, offboard-loss failsafe, takeoff done,
  auto-disarm).

:func:`control_demand` says what the vehicle's controllers must do now (motors off, idle,
offboard rates, or internal position control: takeoff, hold, land).

The behaviour mirrors PX4 1.16 as measured (docs/PX4-COMMANDER.md): DO_SET_MODE is ACKed
twice (ACCEPTED at once, then the commander's verdict); OFFBOARD is accepted as soon as one
setpoint younger than COM_OF_LOSS_T has arrived (PX4's offboard check asks nothing more; armed
without one: TEMPORARILY_REJECTED, mode unchanged); while disarmed every flyable mode is
accepted; the commander's health checks run at 10 Hz (:data:`HEALTH_CHECK_PERIOD_S`), so
OFFBOARD without a setpoint for COM_OF_LOSS_T is noticed at the next check, 1.0-1.1 s after the
last setpoint (recorded on PX4: 1.08 s), and the COM_OBL_RC_ACT failsafe is announced at once by
STATUSTEXT CRITICAL "Failsafe activated"; after disarming the vehicle returns to the last
user-selected mode; arming is ACKed at once and takes effect ``arm_delay_s`` later.
Positions are local NED (origin = home = boot position), metres.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

from sitl.autopilot_config import AutopilotConfig, OffboardLossAction
from sitl.effects import Announcement, Event
from sitl.effects import event as _event
from sitl.mav import mavlink
from sitl.modes import FlightMode, mode_from_main_sub
from sitl.params import ParamStore

Vec3 = tuple[float, float, float]

#: MAV_CMD_COMPONENT_ARM_DISARM param2 magic that forces (dis)arming.
FORCE_MAGIC = 21196
#: Body rates beyond this are refused as nonsense (PX4's acro maximum is 12.6 rad/s).
MAX_RATE_RAD_S = 20.0
#: Altitude error at which AUTO.TAKEOFF is complete and the vehicle switches to Hold (PX4's
#: NAV_MC_ALT_RAD, 0.8 m: PX4 hands over while still climbing, and Hold finishes the climb).
TAKEOFF_ACCEPT_M = 0.8
#: PX4's commander runs its health and arming checks (the offboard signal among them) at 10 Hz.
HEALTH_CHECK_PERIOD_S = 0.1
#: What PX4 1.16 tells a ground station when a failsafe acts (STATUSTEXT, severity CRITICAL).
FAILSAFE_TEXT = "Failsafe activated"
#: Modes this SITL can fly; others are DENIED.
FLYABLE_MODES = frozenset(
    {
        FlightMode.POSCTL,
        FlightMode.OFFBOARD,
        FlightMode.AUTO_TAKEOFF,
        FlightMode.AUTO_LOITER,
        FlightMode.AUTO_LAND,
        FlightMode.AUTO_RTL,
    }
)
#: AUTO.RTL: horizontal / vertical acceptance of the climb and return legs, m.
RTL_ACCEPT_XY_M = 0.5
RTL_ACCEPT_Z_M = 0.3
#: Commands the commander itself answers.
COMMANDS = frozenset(
    {
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
        mavlink.MAV_CMD_DO_SET_MODE,
        mavlink.MAV_CMD_NAV_TAKEOFF,
        mavlink.MAV_CMD_NAV_LAND,
        mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    }
)

_LOSS_MODE = {
    OffboardLossAction.RETURN: FlightMode.AUTO_RTL,
    OffboardLossAction.POSITION: FlightMode.POSCTL,
    OffboardLossAction.HOLD: FlightMode.AUTO_LOITER,
    OffboardLossAction.LAND: FlightMode.AUTO_LAND,
}


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE as reported in EXTENDED_SYS_STATE."""

    UNDEFINED = mavlink.MAV_LANDED_STATE_UNDEFINED
    ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
    TAKEOFF = mavlink.MAV_LANDED_STATE_TAKEOFF
    LANDING = mavlink.MAV_LANDED_STATE_LANDING


class DemandKind(enum.Enum):
    """What the controllers must do this tick."""

    MOTORS_OFF = "motors_off"  # disarmed
    IDLE = "idle"  # armed on the ground in a mode that does not take off: zero thrust
    RATES = "rates"  # offboard body-rate + thrust setpoint
    TAKEOFF = "takeoff"  # climb to target (internal position control)
    HOLD = "hold"  # hold target (AUTO.LOITER, POSCTL)
    LAND = "land"  # descend at target x, y until landed


@dataclass(frozen=True, slots=True)
class ControlDemand:
    kind: DemandKind
    rate_frd_rad_s: Vec3 = (0.0, 0.0, 0.0)
    thrust_norm: float = 0.0
    target_ned_m: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class Settings:
    """The commander's tunables (from ``[autopilot]`` and the live parameters)."""

    COM_OF_LOSS_T: float = 1.0
    loss_action: OffboardLossAction = OffboardLossAction.POSITION
    COM_DISARM_LAND: float = 2.0
    COM_DISARM_PRFLT: float = 10.0
    MIS_TAKEOFF_ALT: float = 2.5
    RTL_RETURN_ALT: float = 5.0
    arm_delay_s: float = 0.4


def settings_from(cfg: AutopilotConfig, params: ParamStore | None = None) -> Settings:
    """Settings from the config, overridden by the live parameter values where they exist."""

    def p(name: str, default: float) -> float:
        if params is not None and name in params.values:
            return params[name]
        return default

    return Settings(
        COM_OF_LOSS_T=p("COM_OF_LOSS_T", cfg.COM_OF_LOSS_T),
        loss_action=OffboardLossAction(int(p("COM_OBL_RC_ACT", cfg.COM_OBL_RC_ACT))),
        COM_DISARM_LAND=p("COM_DISARM_LAND", cfg.COM_DISARM_LAND),
        COM_DISARM_PRFLT=p("COM_DISARM_PRFLT", cfg.COM_DISARM_PRFLT),
        MIS_TAKEOFF_ALT=p("MIS_TAKEOFF_ALT", cfg.MIS_TAKEOFF_ALT),
        RTL_RETURN_ALT=p("RTL_RETURN_ALT", cfg.RTL_RETURN_ALT),
        arm_delay_s=cfg.arm_delay_s,
    )


@dataclass(frozen=True, slots=True)
class Nav:
    """What the commander knows of the vehicle: its estimate and the land detector."""

    p_ned_m: Vec3
    yaw_rad: float
    landed: bool


@dataclass(frozen=True, slots=True)
class RateSetpoint:
    t_s: float
    rate_frd_rad_s: Vec3
    thrust_norm: float


@dataclass(frozen=True, slots=True)
class Effects:
    acks: tuple[int, ...] = ()  # MAV_RESULT values, in the order to send
    announcements: tuple[Announcement, ...] = ()
    events: tuple[Event, ...] = ()

    def __add__(self, other: Effects) -> Effects:
        return Effects(
            self.acks + other.acks, self.announcements + other.announcements, self.events + other.events
        )


NO_EFFECTS = Effects()


@dataclass(frozen=True, slots=True)
class AutopilotState:
    """The commander's state.  Boot: on the ground, disarmed, in AUTO.LOITER (Hold), as PX4."""

    home_alt_amsl_m: float = 0.0
    mode: FlightMode = FlightMode.AUTO_LOITER
    user_mode: FlightMode = FlightMode.AUTO_LOITER
    armed: bool = False
    arm_at_s: float | None = None  # arming accepted, takes effect at this time
    armed_since_s: float | None = None
    has_taken_off: bool = False  # since arming
    landed: bool = True
    landed_since_s: float | None = 0.0
    setpoint: RateSetpoint | None = None
    checks_due_s: float = 0.0  # the commander's next health check (10 Hz)
    target_ned_m: Vec3 = (0.0, 0.0, 0.0)
    target_yaw_rad: float = 0.0
    failsafe: bool = False
    rtl_leg: int = 0  # AUTO.RTL: 0 climb to RTL_RETURN_ALT, 1 fly home, 2 land

    @property
    def arming(self) -> bool:
        return self.armed or self.arm_at_s is not None


def _info(text: str) -> Announcement:
    return Announcement(mavlink.MAV_SEVERITY_INFO, text)


def _warn(text: str) -> Announcement:
    return Announcement(mavlink.MAV_SEVERITY_WARNING, text)


def offboard_signal(settings: Settings, state: AutopilotState, t_s: float) -> bool:
    """PX4's offboard check: the last setpoint is younger than COM_OF_LOSS_T (one is enough)."""
    sp = state.setpoint
    return sp is not None and t_s - sp.t_s < settings.COM_OF_LOSS_T


def _enter(
    state: AutopilotState, mode: FlightMode, nav: Nav, t_s: float, *, user: bool
) -> tuple[AutopilotState, Effects]:
    """Switch to ``mode`` holding/landing at the current position (targets reset)."""
    new = replace(
        state,
        mode=mode,
        user_mode=mode if user else state.user_mode,
        target_ned_m=nav.p_ned_m,
        target_yaw_rad=nav.yaw_rad,
        failsafe=False if user else state.failsafe,
        rtl_leg=0,
    )
    if mode is state.mode:
        return new, NO_EFFECTS
    return new, Effects(events=(_event("MODE", mode=mode.px4_name, previous=state.mode.px4_name),))


def _enter_rtl(
    settings: Settings, state: AutopilotState, nav: Nav, t_s: float, *, user: bool
) -> tuple[AutopilotState, Effects]:
    """AUTO.RTL as PX4 flies it: climb to RTL_RETURN_ALT above home (or stay higher), fly home, land."""
    new, fx = _enter(state, FlightMode.AUTO_RTL, nav, t_s, user=user)
    z_rtl = min(nav.p_ned_m[2], -settings.RTL_RETURN_ALT)
    return replace(new, target_ned_m=(nav.p_ned_m[0], nav.p_ned_m[1], z_rtl), rtl_leg=0), fx


def _disarm(state: AutopilotState, nav: Nav, t_s: float, reason: str) -> tuple[AutopilotState, Effects]:
    back = state.user_mode
    if back is FlightMode.AUTO_TAKEOFF:
        back = FlightMode.AUTO_LOITER
    new = replace(state, armed=False, arm_at_s=None, armed_since_s=None, has_taken_off=False, failsafe=False)
    effects = Effects(
        announcements=(_info(f"Disarmed by {reason}"),), events=(_event("DISARMED", reason=reason),)
    )
    new, mode_fx = _enter(new, back, nav, t_s, user=False)
    return new, effects + mode_fx


def _finite_int(x: float) -> int | None:
    if not math.isfinite(x):
        return None
    return int(x)


def handle_command(
    settings: Settings,
    state: AutopilotState,
    t_s: float,
    command: int,
    params: tuple[float, float, float, float, float, float, float],
    nav: Nav,
) -> tuple[AutopilotState, Effects]:
    """A COMMAND_LONG/COMMAND_INT for the autopilot; ``params`` are param1..7 (NaN = unused).

    Every call yields at least one ACK result; DO_SET_MODE yields two.
    """
    p1, p2, p3, p4, _p5, _p6, p7 = params
    if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
        return _arm_disarm(settings, state, t_s, p1, p2, nav)
    if command == mavlink.MAV_CMD_DO_SET_MODE:
        state, fx = _set_mode(settings, state, t_s, p1, p2, p3, nav)
        return state, Effects(acks=(mavlink.MAV_RESULT_ACCEPTED,)) + fx
    if command == mavlink.MAV_CMD_NAV_TAKEOFF:
        return _takeoff(settings, state, t_s, p4, p7, nav)
    if command == mavlink.MAV_CMD_NAV_LAND:
        new, fx = _enter(state, FlightMode.AUTO_LAND, nav, t_s, user=True)
        return new, Effects(acks=(mavlink.MAV_RESULT_ACCEPTED,)) + fx
    if command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        new, fx = _enter_rtl(settings, state, nav, t_s, user=True)
        return new, Effects(acks=(mavlink.MAV_RESULT_ACCEPTED,)) + fx
    return state, Effects(acks=(mavlink.MAV_RESULT_UNSUPPORTED,))


def _arm_disarm(
    settings: Settings, state: AutopilotState, t_s: float, p1: float, p2: float, nav: Nav
) -> tuple[AutopilotState, Effects]:
    force = math.isfinite(p2) and int(p2) == FORCE_MAGIC
    if p1 == 1.0:
        if state.arming:
            return state, Effects(acks=(mavlink.MAV_RESULT_ACCEPTED,))
        if state.mode is FlightMode.OFFBOARD and not offboard_signal(settings, state, t_s) and not force:
            return state, Effects(
                acks=(mavlink.MAV_RESULT_DENIED,),
                announcements=(_warn("Arming denied: no offboard signal"),),
            )
        new = replace(state, arm_at_s=t_s + settings.arm_delay_s)
        return new, Effects(acks=(mavlink.MAV_RESULT_ACCEPTED,))
    if p1 == 0.0:
        if not state.arming:
            return state, Effects(acks=(mavlink.MAV_RESULT_ACCEPTED,))
        if not nav.landed and state.armed and not force:
            return state, Effects(
                acks=(mavlink.MAV_RESULT_DENIED,), announcements=(_warn("Disarming denied: not landed"),)
            )
        new, fx = _disarm(state, nav, t_s, "external command")
        return new, Effects(acks=(mavlink.MAV_RESULT_ACCEPTED,)) + fx
    return state, Effects(acks=(mavlink.MAV_RESULT_DENIED,))


def _set_mode(
    settings: Settings, state: AutopilotState, t_s: float, p1: float, p2: float, p3: float, nav: Nav
) -> tuple[AutopilotState, Effects]:
    """The verdict of DO_SET_MODE (the first, immediate ACCEPTED is added by the caller)."""
    base = _finite_int(p1)
    main = _finite_int(p2)
    sub = _finite_int(p3) if math.isfinite(p3) else 0
    if base is None or main is None or sub is None or not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return state, Effects(acks=(mavlink.MAV_RESULT_DENIED,))
    mode = mode_from_main_sub(main, sub)
    if mode is None or mode not in FLYABLE_MODES:
        name = mode.px4_name if mode is not None else f"main {main} sub {sub}"
        return state, Effects(
            acks=(mavlink.MAV_RESULT_DENIED,), announcements=(_warn(f"Mode {name} not available"),)
        )
    if state.arming and mode is FlightMode.OFFBOARD and not offboard_signal(settings, state, t_s):
        return state, Effects(
            acks=(mavlink.MAV_RESULT_TEMPORARILY_REJECTED,),
            announcements=(_warn("Switching to Offboard is currently not available"),),
        )
    if mode is FlightMode.AUTO_TAKEOFF:
        return _takeoff(settings, state, t_s, math.nan, math.nan, nav)
    if mode is FlightMode.AUTO_RTL:
        new, fx = _enter_rtl(settings, state, nav, t_s, user=True)
        return new, Effects(acks=(mavlink.MAV_RESULT_ACCEPTED,)) + fx
    new, fx = _enter(state, mode, nav, t_s, user=True)
    return new, Effects(acks=(mavlink.MAV_RESULT_ACCEPTED,)) + fx


def _takeoff(
    settings: Settings, state: AutopilotState, t_s: float, yaw_deg: float, alt_amsl_m: float, nav: Nav
) -> tuple[AutopilotState, Effects]:
    if math.isfinite(alt_amsl_m):
        z_target = -(alt_amsl_m - state.home_alt_amsl_m)
    else:
        z_target = -settings.MIS_TAKEOFF_ALT
    if not math.isfinite(z_target) or z_target > 0.0 or z_target < -1000.0:
        return state, Effects(
            acks=(mavlink.MAV_RESULT_DENIED,), announcements=(_warn("Takeoff altitude invalid"),)
        )
    yaw = math.radians(yaw_deg) if math.isfinite(yaw_deg) else nav.yaw_rad
    new, fx = _enter(state, FlightMode.AUTO_TAKEOFF, nav, t_s, user=True)
    new = replace(new, target_ned_m=(nav.p_ned_m[0], nav.p_ned_m[1], z_target), target_yaw_rad=yaw)
    return new, Effects(acks=(mavlink.MAV_RESULT_ACCEPTED,)) + fx


class SetpointVerdict(enum.Enum):
    ACCEPTED = "accepted"
    NOT_FINITE = "not_finite"
    THRUST_OUT_OF_RANGE = "thrust_out_of_range"
    RATE_OUT_OF_RANGE = "rate_out_of_range"
    ATTITUDE_UNSUPPORTED = "attitude_unsupported"


def handle_setpoint(
    settings: Settings,
    state: AutopilotState,
    t_s: float,
    type_mask: int,
    rate_frd_rad_s: Vec3,
    thrust_norm: float,
) -> tuple[AutopilotState, SetpointVerdict]:
    """A SET_ATTITUDE_TARGET for this vehicle.  Only the attitude-ignored form is flown.

    Ignored rate axes (type_mask bits 1, 2, 4) mean 0 rad/s; ignored thrust (bit 64) keeps the
    previous thrust.  The quaternion is not looked at.  NaN/inf values, thrust outside [0, 1]
    and rates beyond MAX_RATE_RAD_S are refused: the setpoint is dropped (PX4 ignores them).
    """
    if not type_mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
        return state, SetpointVerdict.ATTITUDE_UNSUPPORTED
    r, p, y = rate_frd_rad_s
    rates = (
        0.0 if type_mask & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE else float(r),
        0.0 if type_mask & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE else float(p),
        0.0 if type_mask & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE else float(y),
    )
    if type_mask & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
        thrust = state.setpoint.thrust_norm if state.setpoint is not None else 0.0
    else:
        thrust = float(thrust_norm)
    isfinite = math.isfinite
    if not (isfinite(rates[0]) and isfinite(rates[1]) and isfinite(rates[2]) and isfinite(thrust)):
        return state, SetpointVerdict.NOT_FINITE
    if not 0.0 <= thrust <= 1.0:
        return state, SetpointVerdict.THRUST_OUT_OF_RANGE
    if abs(rates[0]) > MAX_RATE_RAD_S or abs(rates[1]) > MAX_RATE_RAD_S or abs(rates[2]) > MAX_RATE_RAD_S:
        return state, SetpointVerdict.RATE_OUT_OF_RANGE
    return replace(state, setpoint=RateSetpoint(t_s, rates, thrust)), SetpointVerdict.ACCEPTED


def tick(settings: Settings, state: AutopilotState, t_s: float, nav: Nav) -> tuple[AutopilotState, Effects]:  # noqa: C901 (complexity 17: to be split, issue 13)
    """Time-driven transitions at a control tick (call once per tick, before control_demand)."""
    fx = NO_EFFECTS
    # land detector bookkeeping
    if nav.landed != state.landed:
        state = replace(state, landed=nav.landed, landed_since_s=t_s if nav.landed else None)
    # the commander's health checks run on a 10 Hz grid of autopilot time
    health_check = t_s >= state.checks_due_s - 1e-9
    if health_check:
        due = state.checks_due_s + HEALTH_CHECK_PERIOD_S
        state = replace(state, checks_due_s=due if due > t_s + 1e-9 else t_s + HEALTH_CHECK_PERIOD_S)
    # arming takes effect
    if state.arm_at_s is not None and t_s >= state.arm_at_s - 1e-9:
        if state.mode is FlightMode.AUTO_TAKEOFF:  # climb from here to the commanded altitude
            target = (nav.p_ned_m[0], nav.p_ned_m[1], state.target_ned_m[2])
            yaw = state.target_yaw_rad
        else:  # hold modes hold where the vehicle is when the motors start
            target, yaw = nav.p_ned_m, nav.yaw_rad
        state = replace(
            state,
            armed=True,
            arm_at_s=None,
            armed_since_s=t_s,
            has_taken_off=not nav.landed,
            target_ned_m=target,
            target_yaw_rad=yaw,
        )
        fx = fx + Effects(announcements=(_info("Armed by external command"),), events=(_event("ARMED"),))
    if not state.armed:
        return state, fx
    if not nav.landed and not state.has_taken_off:
        state = replace(state, has_taken_off=True)
    # offboard loss, noticed by the commander's 10 Hz health check
    if health_check and state.mode is FlightMode.OFFBOARD and not offboard_signal(settings, state, t_s):
        target_mode = _LOSS_MODE[settings.loss_action]
        if target_mode is FlightMode.AUTO_RTL:
            state, mode_fx = _enter_rtl(settings, state, nav, t_s, user=False)
        else:
            state, mode_fx = _enter(state, target_mode, nav, t_s, user=False)
        state = replace(state, failsafe=True)
        fx = (
            fx
            + Effects(
                announcements=(Announcement(mavlink.MAV_SEVERITY_CRITICAL, FAILSAFE_TEXT),),
                events=(_event("FAILSAFE", reason="offboard_loss", action=target_mode.px4_name),),
            )
            + mode_fx
        )
    # takeoff complete -> Hold at the takeoff point
    if (
        state.mode is FlightMode.AUTO_TAKEOFF
        and abs(nav.p_ned_m[2] - state.target_ned_m[2]) < TAKEOFF_ACCEPT_M
    ):
        target = state.target_ned_m
        yaw = state.target_yaw_rad
        state, mode_fx = _enter(state, FlightMode.AUTO_LOITER, nav, t_s, user=True)
        state = replace(state, target_ned_m=target, target_yaw_rad=yaw)
        fx = fx + Effects(announcements=(_info("Takeoff detected"),)) + mode_fx
    # AUTO.RTL legs: climb -> home (the local origin) -> land
    if state.mode is FlightMode.AUTO_RTL and state.rtl_leg < 2:
        p, tgt = nav.p_ned_m, state.target_ned_m
        if math.hypot(p[0] - tgt[0], p[1] - tgt[1]) < RTL_ACCEPT_XY_M and abs(p[2] - tgt[2]) < RTL_ACCEPT_Z_M:
            if state.rtl_leg == 0:
                state = replace(state, rtl_leg=1, target_ned_m=(0.0, 0.0, tgt[2]))
            else:
                state = replace(state, rtl_leg=2, target_ned_m=(0.0, 0.0, tgt[2]))
                fx = fx + Effects(announcements=(_info("RTL: landing at home"),))
    # auto-disarm
    if nav.landed and state.landed_since_s is not None:
        if state.has_taken_off:
            if (
                settings.COM_DISARM_LAND > 0.0
                and t_s - state.landed_since_s >= settings.COM_DISARM_LAND - 1e-9
            ):
                state, dfx = _disarm(state, nav, t_s, "landing")
                return state, fx + dfx
        elif (
            settings.COM_DISARM_PRFLT > 0.0
            and state.armed_since_s is not None
            and t_s - state.armed_since_s >= settings.COM_DISARM_PRFLT - 1e-9
        ):
            state, dfx = _disarm(state, nav, t_s, "auto preflight disarming")
            return state, fx + dfx
    return state, fx


def control_demand(state: AutopilotState, nav: Nav) -> ControlDemand:
    """What the controllers must do now, given the mode and the land detector."""
    if not state.armed:
        return ControlDemand(DemandKind.MOTORS_OFF)
    mode = state.mode
    if mode is FlightMode.OFFBOARD:
        sp = state.setpoint
        if sp is None:
            return ControlDemand(
                DemandKind.HOLD, target_ned_m=state.target_ned_m, yaw_rad=state.target_yaw_rad
            )
        return ControlDemand(DemandKind.RATES, rate_frd_rad_s=sp.rate_frd_rad_s, thrust_norm=sp.thrust_norm)
    if mode is FlightMode.AUTO_TAKEOFF:
        return ControlDemand(
            DemandKind.TAKEOFF, target_ned_m=state.target_ned_m, yaw_rad=state.target_yaw_rad
        )
    if nav.landed:
        return ControlDemand(DemandKind.IDLE)
    if mode is FlightMode.AUTO_LAND or (mode is FlightMode.AUTO_RTL and state.rtl_leg == 2):
        return ControlDemand(DemandKind.LAND, target_ned_m=state.target_ned_m, yaw_rad=state.target_yaw_rad)
    return ControlDemand(DemandKind.HOLD, target_ned_m=state.target_ned_m, yaw_rad=state.target_yaw_rad)


def landed_state(state: AutopilotState, nav: Nav) -> LandedState:
    """EXTENDED_SYS_STATE.landed_state (ON_GROUND also when riding on the deck)."""
    if nav.landed:
        return LandedState.ON_GROUND
    if state.mode is FlightMode.AUTO_TAKEOFF:
        return LandedState.TAKEOFF
    if state.mode is FlightMode.AUTO_LAND or (state.mode is FlightMode.AUTO_RTL and state.rtl_leg == 2):
        return LandedState.LANDING
    return LandedState.IN_AIR


def system_status(state: AutopilotState) -> int:
    """HEARTBEAT.system_status: STANDBY disarmed, ACTIVE armed, CRITICAL in a failsafe."""
    if not state.armed:
        return mavlink.MAV_STATE_STANDBY
    return mavlink.MAV_STATE_CRITICAL if state.failsafe else mavlink.MAV_STATE_ACTIVE
