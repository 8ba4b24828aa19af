"""The flight sequence: every command ACK-checked and retried; a mode counts only when the heartbeat shows it."""

from dataclasses import replace

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from companion import sequencer as sq
from companion.inputs import Fix, InputState

CFG = sq.SequencerConfig()
ACC = mavlink.MAV_RESULT_ACCEPTED


def px4_custom_mode(name: str) -> int:
    _, main, sub = mavutil.px4_map[name]
    return (main << 16) | (sub << 24)


def ready_inputs(t: float) -> InputState:
    return InputState(
        t_s=t,
        heartbeat_t_s=t,
        mode="LOITER",
        custom_mode=px4_custom_mode("LOITER"),
        prearm_ok=True,
        vehicle_fix=Fix(t, 47.0, 8.0, 486.5, (0.0, 0.0, 0.0)),
        landed_state=mavlink.MAV_LANDED_STATE_ON_GROUND,
    )


def step(seq, inputs, platform_alt=488.0, done=False, aborted=False):
    return sq.advance(CFG, seq, inputs, platform_alt, done, aborted)


def drain_configure(seq, t):
    """Answer every SET_MESSAGE_INTERVAL with ACCEPTED until the sequencer leaves CONFIGURE."""
    inputs = ready_inputs(t)
    for _ in range(50):
        seq, cmds = step(seq, inputs)
        for c, _n in cmds:
            seq = sq.on_ack(CFG, seq, inputs.t_s, c.command, ACC)
        if seq.stage is not sq.Stage.CONFIGURE and seq.stage is not sq.Stage.WAIT_AUTOPILOT:
            return seq, inputs
        inputs = replace(inputs, t_s=inputs.t_s + 0.01)
    raise AssertionError(f"stuck in {seq.stage}")


def test_waits_for_the_autopilot_then_sets_message_rates_one_at_a_time():
    seq, cmds = step(sq.SequencerState(), InputState(t_s=0.0))
    assert seq.stage is sq.Stage.WAIT_AUTOPILOT and cmds == []
    seq, cmds = step(seq, ready_inputs(0.1))
    assert seq.stage is sq.Stage.CONFIGURE
    assert [c.command for c, _ in cmds] == [mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]
    first = cmds[0][0]
    assert first.params[0] == mavlink.MAVLINK_MSG_ID_ATTITUDE and first.params[1] == 10_000.0


def test_unanswered_command_is_resent_with_rising_confirmation():
    seq, cmds = step(sq.SequencerState(), ready_inputs(0.0))
    sent = [(c.command, n) for c, n in cmds]
    t = 0.0
    for _ in range(3):
        t += CFG.ack_timeout_s + 0.01
        seq, cmds = step(seq, ready_inputs(t))
        sent += [(c.command, n) for c, n in cmds]
    assert [n for _, n in sent] == [0, 1, 2, 3]
    assert {c for c, _ in sent} == {mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}


def test_optional_command_refused_is_skipped_but_essential_refusal_fails_with_a_reason():
    seq, cmds = step(sq.SequencerState(), ready_inputs(0.0))
    seq = sq.on_ack(CFG, seq, 0.0, cmds[0][0].command, mavlink.MAV_RESULT_UNSUPPORTED)
    assert seq.stage is sq.Stage.CONFIGURE and seq.pending is None
    seq, inputs = drain_configure(seq, 0.1)
    seq, cmds = step(seq, inputs)
    assert seq.stage is sq.Stage.ARM
    assert cmds[0][0].command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and cmds[0][0].params[0] == 1.0
    seq = sq.on_ack(CFG, seq, inputs.t_s, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED)
    assert seq.stage is sq.Stage.FAILED and seq.outcome is sq.Outcome.FAILED
    assert "COMPONENT_ARM_DISARM refused" in seq.reason and "DENIED" in seq.reason


def test_takeoff_altitude_is_the_search_height_above_the_deck_in_amsl():
    seq, inputs = drain_configure(sq.SequencerState(), 0.0)
    seq, _ = step(seq, inputs, platform_alt=488.0)
    seq = sq.on_ack(CFG, seq, inputs.t_s, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, ACC)
    armed = replace(inputs, armed=True, t_s=inputs.t_s + 0.5)
    seq, _ = step(seq, armed)  # arm shown -> pending done
    seq, cmds = step(seq, replace(armed, t_s=armed.t_s + 0.01))
    assert seq.stage is sq.Stage.TAKEOFF
    ((takeoff, _n),) = cmds
    assert takeoff.command == mavlink.MAV_CMD_NAV_TAKEOFF
    assert takeoff.params[6] == 488.0 + CFG.search_altitude_m


def _taking_off():
    """Configured, armed, NAV_TAKEOFF accepted: the sequencer waits for the altitude."""
    seq, inputs = drain_configure(sq.SequencerState(), 0.0)
    seq, _ = step(seq, inputs)
    seq = sq.on_ack(CFG, seq, inputs.t_s, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, ACC)
    s = replace(inputs, armed=True, t_s=inputs.t_s + 0.5)
    seq, _ = step(seq, s)
    seq, _ = step(seq, s)
    seq = sq.on_ack(CFG, seq, s.t_s, mavlink.MAV_CMD_NAV_TAKEOFF, ACC)
    return seq, s


def _flying_to_offboard():
    seq, s = _taking_off()
    alt = seq.takeoff_alt_amsl_m
    s = replace(
        s, t_s=s.t_s + 4.0, mode="LOITER", custom_mode=px4_custom_mode("LOITER"),
        vehicle_fix=Fix(s.t_s + 4.0, 47.0, 8.0, alt - 0.1, (0.0, 0.0, 0.0)),
        landed_state=mavlink.MAV_LANDED_STATE_IN_AIR,
    )  # fmt: skip
    seq, _ = step(seq, s)
    seq, _ = step(seq, s)
    s = replace(s, t_s=s.t_s + CFG.handover_settle_s)
    seq, cmds = step(seq, s)
    assert seq.stage is sq.Stage.OFFBOARD and seq.flight_started
    return seq, s, cmds


def test_hand_over_waits_until_the_climb_has_settled():
    """PX4 ends AUTO.TAKEOFF 0.65-0.8 m below the target still climbing at ~0.6 m/s, in LOITER:
    OFFBOARD is asked for only after |v_z| has stayed below handover_climb_rate_m_s for
    handover_settle_s."""
    seq, s = _taking_off()
    alt = seq.takeoff_alt_amsl_m
    s = replace(
        s, t_s=s.t_s + 0.5, mode="TAKEOFF", custom_mode=px4_custom_mode("TAKEOFF"),
        landed_state=mavlink.MAV_LANDED_STATE_TAKEOFF,
    )  # fmt: skip
    seq, _ = step(seq, s)
    t = s.t_s
    climbing = replace(
        s, mode="LOITER", custom_mode=px4_custom_mode("LOITER"),
        landed_state=mavlink.MAV_LANDED_STATE_IN_AIR, v_ned_m_s=(0.0, 0.0, -0.6),
        vehicle_fix=Fix(t, 47.0, 8.0, alt - 0.7, (0.0, 0.0, -0.6)),
    )  # fmt: skip
    for i in range(100):  # 1 s of LOITER while still climbing
        seq, cmds = step(seq, replace(climbing, t_s=t + 0.01 * i))
        assert seq.stage is sq.Stage.TAKEOFF and not cmds
    t += 1.0
    slow = replace(climbing, v_ned_m_s=(0.0, 0.0, -0.1))
    for i in range(int(CFG.handover_settle_s / 0.01)):
        seq, cmds = step(seq, replace(slow, t_s=t + 0.01 * i))
        assert seq.stage is sq.Stage.TAKEOFF, f"handed over after {0.01 * i:.2f} s of settling"
    seq, cmds = step(seq, replace(slow, t_s=t + CFG.handover_settle_s + 0.01))
    assert seq.stage is sq.Stage.OFFBOARD and cmds[0][0].command == mavlink.MAV_CMD_DO_SET_MODE


def test_command_round_trips_are_recorded_in_autopilot_time():
    seq, cmds = step(sq.SequencerState(), ready_inputs(1.0))
    seq = sq.on_ack(CFG, seq, 1.11, cmds[0][0].command, ACC)
    seq = sq.on_ack(
        CFG, seq, 1.30, cmds[0][0].command, ACC
    )  # a second ACK (PX4 sends two) is not a round trip
    assert seq.round_trips_s == (pytest.approx(0.11),)


def test_offboard_counts_only_when_the_heartbeat_shows_it_and_temporary_rejection_is_retried():
    seq, s, cmds = _flying_to_offboard()
    ((mode_cmd, _),) = cmds
    assert mode_cmd.command == mavlink.MAV_CMD_DO_SET_MODE
    assert mode_cmd.params[1] == mavutil.PX4_CUSTOM_MAIN_MODE_OFFBOARD
    # PX4 1.16: ACCEPTED at once, then the commander's verdict
    seq = sq.on_ack(CFG, seq, s.t_s, mavlink.MAV_CMD_DO_SET_MODE, ACC)
    seq, _ = step(seq, s)
    assert seq.stage is sq.Stage.OFFBOARD, "an ACK alone is not a mode change"
    seq = sq.on_ack(CFG, seq, s.t_s, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
    seq, cmds = step(seq, replace(s, t_s=s.t_s + 0.1))
    assert cmds == []
    seq, cmds = step(seq, replace(s, t_s=s.t_s + CFG.retry_delay_s + 0.01))
    assert [c.command for c, _ in cmds] == [mavlink.MAV_CMD_DO_SET_MODE]
    seq = sq.on_ack(CFG, seq, s.t_s, mavlink.MAV_CMD_DO_SET_MODE, ACC)
    shown = replace(s, t_s=s.t_s + 1.0, mode="OFFBOARD", custom_mode=px4_custom_mode("OFFBOARD"))
    seq, _ = step(seq, shown)
    seq, _ = step(seq, shown)
    assert seq.stage is sq.Stage.FLIGHT


def test_leaving_offboard_during_the_flight_is_an_abort_and_touchdown_disarms():
    seq, s, _ = _flying_to_offboard()
    seq = sq.on_ack(CFG, seq, s.t_s, mavlink.MAV_CMD_DO_SET_MODE, ACC)
    s = replace(s, mode="OFFBOARD", custom_mode=px4_custom_mode("OFFBOARD"))
    seq, _ = step(seq, s)
    seq, _ = step(seq, s)
    assert seq.stage is sq.Stage.FLIGHT
    landed, cmds = step(seq, s, done=True)
    assert landed.stage is sq.Stage.DISARM
    assert cmds[0][0].command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and cmds[0][0].params[0] == 0.0
    landed = sq.on_ack(CFG, landed, s.t_s, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, ACC)
    landed, _ = step(landed, replace(s, armed=False))
    assert landed.stage is sq.Stage.DONE and landed.outcome is sq.Outcome.LANDED
    failsafe, _ = step(seq, replace(s, mode="POSCTL", custom_mode=px4_custom_mode("POSCTL")))
    assert failsafe.stage is sq.Stage.HOLD and failsafe.outcome is sq.Outcome.ABORTED


def test_an_aborted_landing_hands_over_to_the_configured_autopilot_mode():
    seq, s, _ = _flying_to_offboard()
    seq = sq.on_ack(CFG, seq, s.t_s, mavlink.MAV_CMD_DO_SET_MODE, ACC)
    s = replace(s, mode="OFFBOARD", custom_mode=px4_custom_mode("OFFBOARD"))
    seq, _ = step(seq, s)
    seq, _ = step(seq, s)
    aborted, cmds = sq.advance(CFG, seq, s, 488.0, False, True, "LAND")
    assert aborted.stage is sq.Stage.HOLD
    ((cmd, _n),) = cmds
    _, main, sub = mavutil.px4_map["LAND"]
    assert cmd.command == mavlink.MAV_CMD_DO_SET_MODE and cmd.params[1:3] == (main, sub)


def test_take_off_ends_when_px4_shows_hold_in_the_air_even_short_of_the_altitude():
    seq, s = _taking_off()
    low = Fix(s.t_s, 47.0, 8.0, seq.takeoff_alt_amsl_m - 1.0, (0.0, 0.0, 0.0))
    climbing = replace(s, t_s=s.t_s + 1.0, mode="TAKEOFF", custom_mode=px4_custom_mode("TAKEOFF"), vehicle_fix=low,
                       landed_state=mavlink.MAV_LANDED_STATE_IN_AIR)  # fmt: skip
    seq, _ = step(seq, climbing)
    assert seq.stage is sq.Stage.TAKEOFF
    hold = replace(climbing, t_s=climbing.t_s + 3.0, mode="LOITER", custom_mode=px4_custom_mode("LOITER"))
    seq, cmds = step(seq, hold)
    assert seq.stage is sq.Stage.TAKEOFF, "the climb has not been seen settled yet"
    seq, cmds = step(seq, replace(hold, t_s=hold.t_s + CFG.handover_settle_s))
    assert seq.stage is sq.Stage.OFFBOARD
    assert cmds[0][0].command == mavlink.MAV_CMD_DO_SET_MODE


def test_not_ready_names_exactly_what_is_missing():
    seq, inputs = drain_configure(sq.SequencerState(), 0.0)
    no_platform = replace(inputs, t_s=inputs.t_s + CFG.ready_timeout_s + 1.0)
    seq1, _ = step(seq, no_platform, platform_alt=None)
    assert seq1.stage is sq.Stage.FAILED
    assert "platform GPS" in seq1.reason and "vehicle GPS" not in seq1.reason and "pre-arm" not in seq1.reason
    no_vehicle = replace(no_platform, vehicle_fix=None)
    seq2, _ = step(seq, no_vehicle, platform_alt=488.0)
    assert "vehicle GPS" in seq2.reason and "platform" not in seq2.reason
    nothing = replace(no_vehicle, prearm_ok=False)
    seq3, _ = step(seq, nothing, platform_alt=None)
    assert all(w in seq3.reason for w in ("pre-arm", "vehicle GPS", "platform GPS"))


BRINGUP = replace(CFG, bringup=True, bringup_hold_s=5.0)


def test_bringup_arms_without_a_platform_takes_off_above_the_take_off_point_holds_and_lands_back():
    seq, inputs = drain_configure(sq.SequencerState(), 0.0)
    seq, cmds = sq.advance(BRINGUP, seq, inputs, None, False, False)
    assert seq.stage is sq.Stage.ARM, "no platform needed"
    assert seq.takeoff_alt_amsl_m == inputs.vehicle_fix.alt_amsl_m + BRINGUP.search_altitude_m
    flying = replace(
        inputs, armed=True, mode="OFFBOARD", custom_mode=px4_custom_mode("OFFBOARD"),
        landed_state=mavlink.MAV_LANDED_STATE_IN_AIR,
    )  # fmt: skip
    seq = replace(seq, stage=sq.Stage.FLIGHT, stage_t_s=10.0, queue=(), pending=None, flight_started=True)
    seq, cmds = sq.advance(BRINGUP, seq, replace(flying, t_s=14.9), None, False, False)
    assert seq.stage is sq.Stage.FLIGHT and not cmds
    seq, cmds = sq.advance(BRINGUP, seq, replace(flying, t_s=15.0), None, False, False)
    assert seq.stage is sq.Stage.LAND_BACK
    ((land, _),) = cmds
    assert (
        land.command == mavlink.MAV_CMD_DO_SET_MODE
        and land.params[2] == mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LAND
    )
    on_ground = replace(
        flying, t_s=30.0, armed=False, mode="LAND", landed_state=mavlink.MAV_LANDED_STATE_ON_GROUND
    )
    seq, _ = sq.advance(BRINGUP, seq, on_ground, None, False, False)
    assert seq.outcome is sq.Outcome.LANDED


def test_a_restarted_companion_takes_over_a_vehicle_flying_in_any_mode():
    for mode in ("POSCTL", "LOITER", "LAND", "RTL"):
        seq, inputs = drain_configure(sq.SequencerState(), 0.0)
        flying = replace(
            inputs, armed=True, mode=mode, landed_state=mavlink.MAV_LANDED_STATE_IN_AIR, prearm_ok=False
        )
        seq, cmds = step(seq, flying, platform_alt=None)
        assert seq.stage is sq.Stage.OFFBOARD and seq.flight_started, mode
        ((cmd, _),) = cmds
        assert (
            cmd.command == mavlink.MAV_CMD_DO_SET_MODE
            and cmd.params[1] == mavutil.PX4_CUSTOM_MAIN_MODE_OFFBOARD
        )
