"""The commander as PX4 1.16 behaves (docs/PX4-COMMANDER.md): modes, arming, offboard, failsafe, disarm."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from sitl import autopilot as ap
from sitl.autopilot_config import OffboardLossAction
from sitl.modes import FlightMode

NAN = math.nan
S = ap.Settings()
GROUND = ap.Nav((0.0, 0.0, 0.0), 0.3, landed=True)
AIR = ap.Nav((1.0, 2.0, -3.0), 0.3, landed=False)
ACC = mavlink.MAV_RESULT_ACCEPTED
FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "px4-sih"


def cmd(state, t, command, *params, nav=GROUND, settings=S):
    p = list(params) + [NAN] * (7 - len(params))
    return ap.handle_command(settings, state, t, command, tuple(p), nav)


def set_mode(state, t, mode: FlightMode, nav=GROUND, settings=S):
    base, main, sub = mavutil.px4_map[mode.value]
    return cmd(state, t, mavlink.MAV_CMD_DO_SET_MODE, base, main, sub, nav=nav, settings=settings)


def arm(state, t, nav=GROUND):
    state, fx = cmd(state, t, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, nav=nav)
    assert fx.acks == (ACC,)
    state, _ = ap.tick(S, state, t + S.arm_delay_s, nav)
    assert state.armed
    return state


def stream(state, t0, t1, rate_hz=50.0, thrust=0.5):
    t = t0
    while t <= t1 + 1e-9:
        state, verdict = ap.handle_setpoint(S, state, t, 128, (0.0, 0.0, 0.0), thrust)
        assert verdict is ap.SetpointVerdict.ACCEPTED
        t += 1.0 / rate_hz
    return state


def test_boots_disarmed_in_hold_on_the_ground() -> None:
    s = ap.AutopilotState()
    assert s.mode is FlightMode.AUTO_LOITER and not s.armed
    assert ap.control_demand(s, GROUND).kind is ap.DemandKind.MOTORS_OFF
    assert ap.landed_state(s, GROUND) is ap.LandedState.ON_GROUND
    assert ap.system_status(s) == mavlink.MAV_STATE_STANDBY


def test_arm_is_acked_at_once_and_takes_effect_later() -> None:
    s, fx = cmd(ap.AutopilotState(), 1.0, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert fx.acks == (ACC,) and not s.armed and s.arming
    s, fx = ap.tick(S, s, 1.0 + S.arm_delay_s / 2, GROUND)
    assert not s.armed
    s, fx = ap.tick(S, s, 1.0 + S.arm_delay_s, GROUND)
    assert s.armed and [e.kind for e in fx.events] == ["ARMED"]
    assert ap.system_status(s) == mavlink.MAV_STATE_ACTIVE
    assert ap.control_demand(s, GROUND).kind is ap.DemandKind.IDLE  # Hold on the ground does not take off


def test_do_set_mode_is_acked_twice_accepted_then_the_verdict() -> None:
    s, fx = set_mode(ap.AutopilotState(), 0.0, FlightMode.POSCTL)
    assert fx.acks == (ACC, ACC) and s.mode is FlightMode.POSCTL
    s = arm(ap.AutopilotState(), 0.0)
    s2, fx = set_mode(s, 1.0, FlightMode.OFFBOARD)  # armed, no setpoints
    assert fx.acks == (ACC, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
    assert s2.mode is FlightMode.AUTO_LOITER
    assert fx.announcements


def test_while_disarmed_any_flyable_mode_is_accepted_even_offboard_without_setpoints() -> None:
    for mode in ap.FLYABLE_MODES:
        s, fx = set_mode(ap.AutopilotState(), 0.0, mode)
        assert fx.acks == (ACC, ACC) and s.mode is mode


@pytest.mark.parametrize("mode", [FlightMode.MANUAL, FlightMode.ALTCTL])
def test_modes_not_flown_here_are_denied(mode: FlightMode) -> None:
    s, fx = set_mode(ap.AutopilotState(), 0.0, mode)
    assert fx.acks == (ACC, mavlink.MAV_RESULT_DENIED) and s.mode is FlightMode.AUTO_LOITER


def test_do_set_mode_with_nan_or_without_custom_flag_is_denied() -> None:
    s0 = ap.AutopilotState()
    _, fx = cmd(s0, 0.0, mavlink.MAV_CMD_DO_SET_MODE, 1.0, NAN, NAN)
    assert fx.acks == (ACC, mavlink.MAV_RESULT_DENIED)
    _, fx = cmd(s0, 0.0, mavlink.MAV_CMD_DO_SET_MODE, 0.0, 6.0, 0.0)
    assert fx.acks == (ACC, mavlink.MAV_RESULT_DENIED)


def test_one_recent_setpoint_is_enough_for_offboard_as_on_px4() -> None:
    """Recorded on PX4 1.16 (docs/PX4-COMMANDER.md): one SET_ATTITUDE_TARGET, DO_SET_MODE in the
    same millisecond -> ACCEPTED, ACCEPTED; no setpoint ever -> ACCEPTED, TEMPORARILY_REJECTED."""
    s = arm(ap.AutopilotState(), 0.0)
    s2, fx = set_mode(s, 1.0, FlightMode.OFFBOARD)
    assert fx.acks == (ACC, mavlink.MAV_RESULT_TEMPORARILY_REJECTED) and s2.mode is FlightMode.AUTO_LOITER
    s, verdict = ap.handle_setpoint(S, s, 1.5, 128, (0.0, 0.0, 0.0), 0.5)
    assert verdict is ap.SetpointVerdict.ACCEPTED
    s, fx = set_mode(s, 1.5, FlightMode.OFFBOARD)
    assert fx.acks == (ACC, ACC) and s.mode is FlightMode.OFFBOARD
    d = ap.control_demand(s, GROUND)
    assert d.kind is ap.DemandKind.RATES and d.thrust_norm == 0.5


def test_a_setpoint_older_than_com_of_loss_t_does_not_count() -> None:
    s = arm(ap.AutopilotState(), 0.0)
    s = stream(s, 1.0, 1.2)
    _, fx = set_mode(s, 1.2 + S.COM_OF_LOSS_T - 0.01, FlightMode.OFFBOARD)
    assert fx.acks == (ACC, ACC)
    _, fx = set_mode(s, 1.2 + S.COM_OF_LOSS_T + 0.01, FlightMode.OFFBOARD)
    assert fx.acks == (ACC, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)


@pytest.mark.parametrize(
    ("action", "mode"),
    [
        (OffboardLossAction.POSITION, FlightMode.POSCTL),
        (OffboardLossAction.HOLD, FlightMode.AUTO_LOITER),
        (OffboardLossAction.LAND, FlightMode.AUTO_LAND),
    ],
)
def test_offboard_loss_failsafe_after_com_of_loss_t(action, mode) -> None:
    settings = ap.Settings(loss_action=action)
    s = arm(ap.AutopilotState(), 0.0)
    s = stream(s, 1.0, 2.2)
    s, _ = set_mode(s, 2.2, FlightMode.OFFBOARD, settings=settings)
    last = s.setpoint.t_s
    s, fx = ap.tick(settings, s, last + settings.COM_OF_LOSS_T - 0.01, AIR)
    assert s.mode is FlightMode.OFFBOARD and not fx.events
    s, fx = fly_until_failsafe(settings, s, last + settings.COM_OF_LOSS_T, AIR)
    assert s.mode is mode and s.armed and s.failsafe
    assert "FAILSAFE" in [e.kind for e in fx.events]
    assert fx.announcements == (ap.Announcement(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe activated"),)
    assert s.target_ned_m == AIR.p_ned_m  # holds (or lands) where it was
    assert ap.system_status(s) == mavlink.MAV_STATE_CRITICAL
    kind = ap.control_demand(s, AIR).kind
    assert kind is (ap.DemandKind.LAND if mode is FlightMode.AUTO_LAND else ap.DemandKind.HOLD)


def fly_until_failsafe(settings, s, t0, nav, tick_s=0.01, limit_s=0.5):
    """Tick at 100 Hz from ``t0`` until the failsafe acts; returns the state and that tick's effects."""
    t = t0
    while t < t0 + limit_s:
        s, fx = ap.tick(settings, s, t, nav)
        if s.failsafe:
            return s, fx
        t = round(t + tick_s, 6)
    raise AssertionError("no failsafe")


def recorded_failsafe_delay_s() -> tuple[float, float]:
    """(last setpoint -> STATUSTEXT 'Failsafe activated', the last setpoint's boot time) from the
    PX4 1.16 SIH recording (tests/fixtures/px4-sih/offboard-loss-events.tsv)."""
    rows = [
        line.split("\t") for line in FIXTURES.joinpath("offboard-loss-events.tsv").read_text().splitlines()
    ]
    rows = [r for r in rows if len(r) == 4 and not r[0].startswith("#") and r[0] != "boot_s"]
    last = next(float(r[0]) for r in rows if r[3].startswith("last SET_ATTITUDE_TARGET sent"))
    text = next(
        float(r[0]) for r in rows if r[2] == "gcs" and "STATUSTEXT severity=2 'Failsafe activated'" in r[3]
    )
    return text - last, last


def test_offboard_loss_is_noticed_within_a_health_check_period_as_recorded() -> None:
    """PX4 checks the offboard signal at 10 Hz: the failsafe acts in [COM_OF_LOSS_T,
    COM_OF_LOSS_T + 0.1 s] after the last setpoint.  The recording's 1.096 s falls in that window,
    and with the last setpoint at the recording's phase the model acts within 25 ms of it."""
    recorded_s, last_boot_s = recorded_failsafe_delay_s()
    assert S.COM_OF_LOSS_T < recorded_s <= S.COM_OF_LOSS_T + ap.HEALTH_CHECK_PERIOD_S
    delays = []
    for phase in [i / 20 * ap.HEALTH_CHECK_PERIOD_S for i in range(20)] + [last_boot_s % 0.1]:
        last_ms = 2000 + round(phase * 1000)
        s = arm(ap.AutopilotState(), 0.0)
        t_fs = None
        for ms in range(round(S.arm_delay_s * 1000), last_ms + 1500):  # the commander ticks at 1 kHz
            t = ms / 1000
            if 1800 <= ms <= last_ms and (last_ms - ms) % 20 == 0:  # setpoints at 50 Hz up to `last`
                s, _ = ap.handle_setpoint(S, s, t, 128, (0.0, 0.0, 0.0), 0.5)
                if s.mode is not FlightMode.OFFBOARD:
                    s, _ = set_mode(s, t, FlightMode.OFFBOARD)
            s, _ = ap.tick(S, s, t, AIR)
            if s.failsafe:
                t_fs = t
                break
        assert s.mode is FlightMode.POSCTL and t_fs is not None
        delays.append(t_fs - last_ms / 1000)
    assert all(
        S.COM_OF_LOSS_T - 1e-6 <= d <= S.COM_OF_LOSS_T + ap.HEALTH_CHECK_PERIOD_S + 1e-6 for d in delays
    )
    assert max(delays) - min(delays) > 0.09, "the phase of the last setpoint on the check grid matters"
    assert delays[-1] == pytest.approx(recorded_s, abs=0.025), (delays[-1], recorded_s)


def test_setpoints_outside_offboard_keep_the_stream_but_do_not_fly() -> None:
    s = arm(ap.AutopilotState(), 0.0)
    s = stream(s, 1.0, 2.0)
    assert ap.control_demand(s, AIR).kind is ap.DemandKind.HOLD


@pytest.mark.parametrize(
    ("rates", "thrust", "verdict"),
    [
        ((NAN, 0.0, 0.0), 0.5, ap.SetpointVerdict.NOT_FINITE),
        ((0.0, math.inf, 0.0), 0.5, ap.SetpointVerdict.NOT_FINITE),
        ((0.0, 0.0, 0.0), NAN, ap.SetpointVerdict.NOT_FINITE),
        ((0.0, 0.0, 0.0), 5.0, ap.SetpointVerdict.THRUST_OUT_OF_RANGE),
        ((0.0, 0.0, 0.0), -1.0, ap.SetpointVerdict.THRUST_OUT_OF_RANGE),
        ((50.0, 0.0, 0.0), 0.5, ap.SetpointVerdict.RATE_OUT_OF_RANGE),
    ],
)
def test_bad_setpoints_are_refused_and_leave_the_state(rates, thrust, verdict) -> None:
    s0 = stream(ap.AutopilotState(), 0.0, 0.5)
    s, got = ap.handle_setpoint(S, s0, 0.6, 128, rates, thrust)
    assert got is verdict and s is s0


def test_quaternion_is_not_validated_and_ignored_axes_mean_zero() -> None:
    s, v = ap.handle_setpoint(S, ap.AutopilotState(), 0.0, 128 | 4, (0.1, 0.2, 9.0), 0.6)
    assert v is ap.SetpointVerdict.ACCEPTED
    assert s.setpoint.rate_frd_rad_s == (0.1, 0.2, 0.0)
    s, v = ap.handle_setpoint(S, s, 0.02, 128 | 64, (0.0, 0.0, 0.0), 0.0)
    assert s.setpoint.thrust_norm == 0.6  # thrust ignored: keeps the previous
    _, v = ap.handle_setpoint(S, s, 0.04, 0, (0.0, 0.0, 0.0), 0.5)
    assert v is ap.SetpointVerdict.ATTITUDE_UNSUPPORTED


def test_takeoff_to_mis_takeoff_alt_then_hold() -> None:
    s = arm(ap.AutopilotState(home_alt_amsl_m=488.0), 0.0)
    s, fx = cmd(s, 1.0, mavlink.MAV_CMD_NAV_TAKEOFF)  # all NaN: MIS_TAKEOFF_ALT above home
    assert fx.acks == (ACC,) and s.mode is FlightMode.AUTO_TAKEOFF
    assert s.target_ned_m == (0.0, 0.0, -2.5)
    assert ap.control_demand(s, GROUND).kind is ap.DemandKind.TAKEOFF
    assert ap.landed_state(s, ap.Nav((0.0, 0.0, -1.0), 0.0, False)) is ap.LandedState.TAKEOFF
    s, fx = ap.tick(S, s, 3.0, ap.Nav((0.0, 0.0, -2.45), 0.3, False))
    assert s.mode is FlightMode.AUTO_LOITER and s.target_ned_m == (0.0, 0.0, -2.5)


def test_takeoff_altitude_is_amsl() -> None:
    s = arm(ap.AutopilotState(home_alt_amsl_m=488.0), 0.0)
    s, fx = cmd(s, 1.0, mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, 492.0)
    assert s.target_ned_m[2] == pytest.approx(-4.0)
    _, fx = cmd(s, 1.0, mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, 480.0)
    assert fx.acks == (mavlink.MAV_RESULT_DENIED,)  # below home


def test_land_then_auto_disarm_and_return_to_the_user_mode() -> None:
    s = arm(ap.AutopilotState(), 0.0)
    s, _ = ap.tick(S, s, 1.0, AIR)  # in the air
    s, fx = cmd(s, 2.0, mavlink.MAV_CMD_NAV_LAND, nav=AIR)
    assert fx.acks == (ACC,) and s.mode is FlightMode.AUTO_LAND
    assert ap.landed_state(s, AIR) is ap.LandedState.LANDING
    assert ap.control_demand(s, AIR).kind is ap.DemandKind.LAND
    s, _ = ap.tick(S, s, 5.0, GROUND)  # touchdown
    assert s.armed
    s, fx = ap.tick(S, s, 5.0 + S.COM_DISARM_LAND, GROUND)
    assert not s.armed and "DISARMED" in [e.kind for e in fx.events]
    assert s.mode is FlightMode.AUTO_LAND  # the last user-selected mode


def test_preflight_auto_disarm_when_never_taking_off() -> None:
    s = arm(ap.AutopilotState(), 0.0)
    s, _ = ap.tick(S, s, S.arm_delay_s + S.COM_DISARM_PRFLT - 0.1, GROUND)
    assert s.armed
    s, _ = ap.tick(S, s, S.arm_delay_s + S.COM_DISARM_PRFLT, GROUND)
    assert not s.armed


def test_disarm_in_the_air_needs_force() -> None:
    s = arm(ap.AutopilotState(), 0.0)
    s, _ = ap.tick(S, s, 1.0, AIR)
    s2, fx = cmd(s, 1.1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, nav=AIR)
    assert fx.acks == (mavlink.MAV_RESULT_DENIED,) and s2.armed
    s3, fx = cmd(s, 1.1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, float(ap.FORCE_MAGIC), nav=AIR)
    assert fx.acks == (ACC,) and not s3.armed


def test_arming_in_offboard_without_a_stream_is_denied() -> None:
    s, _ = set_mode(ap.AutopilotState(), 0.0, FlightMode.OFFBOARD)
    s2, fx = cmd(s, 0.1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert fx.acks == (mavlink.MAV_RESULT_DENIED,) and not s2.arming


def test_unknown_commands_are_unsupported() -> None:
    _, fx = cmd(ap.AutopilotState(), 0.0, 31337)
    assert fx.acks == (mavlink.MAV_RESULT_UNSUPPORTED,)


def test_landed_on_the_deck_reports_on_ground_in_offboard() -> None:
    s = arm(ap.AutopilotState(), 0.0)
    s = stream(s, 1.0, 2.2)
    s, _ = set_mode(s, 2.2, FlightMode.OFFBOARD)
    deck = ap.Nav((4.0, 2.0, 0.0), 0.0, landed=True)
    assert ap.landed_state(s, deck) is ap.LandedState.ON_GROUND
    assert ap.control_demand(s, deck).kind is ap.DemandKind.RATES  # offboard keeps control


def test_rtl_climbs_flies_home_and_lands() -> None:
    settings = ap.Settings(RTL_RETURN_ALT=5.0)
    s = arm(ap.AutopilotState(), 0.0)
    away = ap.Nav((8.0, -6.0, -3.0), 0.0, landed=False)
    s, _ = ap.tick(settings, s, 1.0, away)
    s, fx = cmd(s, 2.0, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, nav=away, settings=settings)
    assert fx.acks == (ACC,) and s.mode is FlightMode.AUTO_RTL
    d = ap.control_demand(s, away)
    assert d.kind is ap.DemandKind.HOLD and d.target_ned_m == (8.0, -6.0, -5.0)  # climb first
    up = ap.Nav((8.0, -6.0, -4.9), 0.0, landed=False)
    s, _ = ap.tick(settings, s, 4.0, up)
    assert ap.control_demand(s, up).target_ned_m == (0.0, 0.0, -5.0)  # then home
    home = ap.Nav((0.1, 0.1, -5.0), 0.0, landed=False)
    s, fx = ap.tick(settings, s, 9.0, home)
    d = ap.control_demand(s, home)
    assert d.kind is ap.DemandKind.LAND and d.target_ned_m[:2] == (0.0, 0.0)
    assert ap.landed_state(s, home) is ap.LandedState.LANDING
    high = ap.Nav((8.0, -6.0, -12.0), 0.0, landed=False)  # above RTL_RETURN_ALT: keeps its altitude
    s2, _ = cmd(
        arm(ap.AutopilotState(), 0.0), 1.0, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, nav=high, settings=settings
    )
    assert s2.target_ned_m[2] == -12.0


def test_offboard_loss_can_return_home() -> None:
    settings = ap.Settings(loss_action=OffboardLossAction.RETURN)
    s = arm(ap.AutopilotState(), 0.0)
    s = stream(s, 1.0, 2.2)
    s, _ = set_mode(s, 2.2, FlightMode.OFFBOARD, settings=settings)
    s, fx = fly_until_failsafe(settings, s, s.setpoint.t_s + 1.0, AIR)
    assert "FAILSAFE" in [e.kind for e in fx.events]
    assert s.mode is FlightMode.AUTO_RTL and s.failsafe
