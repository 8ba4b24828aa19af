"""The commands the SITL's shell answers, as a specification: sitl.commandservice, no sockets."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl import commandservice as cs
from sitl import telemetry as tm
from sitl.authority import STOPS_PEER_STREAM, STRANGER_INTERVAL
from sitl.effects import bad_input
from tests.sitl.test_telemetry import frame
from tests.sitl.wire import received

NAN = math.nan
ONBOARD = tm.default_schedule(tm.LinkKind.ONBOARD)
COMPANION = (1, 191)
GCS = (255, 190)


def command(cmd: int, *params: float, src: tuple[int, int] = GCS) -> mavlink.MAVLink_message:
    p = (*params, *([NAN] * (7 - len(params))))
    return received(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p), *src)


def answer(msg: mavlink.MAVLink_message, schedule: tm.StreamSchedule = ONBOARD, **kw):
    kw.setdefault("offboard_link", True)
    kw.setdefault("gps_fix", True)
    return cs.handle(schedule, msg, frame(), **kw)


def acked(replies) -> tuple[int, int, tuple[int, int]]:
    a = replies[0]
    assert a.get_type() == "COMMAND_ACK"
    return a.command, a.result, (a.target_system, a.target_component)


def test_command_int_in_a_global_frame_carries_degrees_e7() -> None:
    msg = received(
        mavlink.MAVLink_command_int_message(
            1, 1, mavlink.MAV_FRAME_GLOBAL_INT, 22, 0, 0, 1, 2, 3, 4, 473977420, 85455940, 10.0
        )
    )
    assert cs.command_params(msg) == pytest.approx((1, 2, 3, 4, 47.397742, 8.545594, 10.0))
    local = received(
        mavlink.MAVLink_command_int_message(
            1, 1, mavlink.MAV_FRAME_LOCAL_NED, 22, 0, 0, 1, 2, 3, 4, 5, 6, 7.0
        )
    )
    assert cs.command_params(local) == (1, 2, 3, 4, 5.0, 6.0, 7.0)


def test_set_message_interval_changes_only_this_links_schedule() -> None:
    cmd = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    schedule, replies, effects = answer(command(cmd, tm.ID_ATTITUDE, 20_000, src=COMPANION))
    assert acked(replies) == (cmd, mavlink.MAV_RESULT_ACCEPTED, COMPANION) and len(replies) == 1
    assert schedule.interval_us[tm.ID_ATTITUDE] == 20_000 and ONBOARD.interval_us[tm.ID_ATTITUDE] != 20_000
    assert schedule.next_us[tm.ID_ATTITUDE] == frame().t_us  # restarts now
    assert effects == ()


def test_a_stranger_may_not_stop_the_control_stream() -> None:
    cmd = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    schedule, replies, effects = answer(command(cmd, tm.ID_ATTITUDE, -1, src=(42, 1)))
    assert schedule is ONBOARD
    assert acked(replies) == (cmd, mavlink.MAV_RESULT_DENIED, (42, 1))
    assert effects == (
        bad_input(
            STRANGER_INTERVAL,
            msg_id=tm.ID_ATTITUDE,
            source=[42, 1],
        ),
    )
    # nor may a ground station stop it on the offboard link: it is the companion's
    schedule, replies, effects = answer(command(cmd, tm.ID_ATTITUDE, -1, src=GCS))
    assert schedule is ONBOARD and acked(replies)[1] == mavlink.MAV_RESULT_DENIED
    assert effects == (bad_input(STOPS_PEER_STREAM, msg_id=tm.ID_ATTITUDE, source=list(GCS)),)
    # on the GCS link ATTITUDE is no one's control stream: a ground station may stop it there
    schedule, replies, _ = answer(command(cmd, tm.ID_ATTITUDE, -1, src=(255, 190)), offboard_link=False)
    assert acked(replies)[1] == mavlink.MAV_RESULT_ACCEPTED and tm.ID_ATTITUDE not in schedule.interval_us


def test_a_stranger_may_change_no_stream_but_restore_a_default() -> None:
    """Unsigned, anyone on loopback can send: a system that is neither a ground station (255, or
    one that sent a GCS HEARTBEAT) nor the companion may not stop or retime any stream, on any
    link; a ground station and the companion may."""
    cmd = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    gpi = tm.ID_GLOBAL_POSITION_INT
    for offboard_link in (True, False):
        for interval_us in (-1, 1e6, 1000):
            schedule, replies, effects = answer(
                command(cmd, gpi, interval_us, src=(42, 1)), offboard_link=offboard_link
            )
            assert schedule is ONBOARD and acked(replies)[1] == mavlink.MAV_RESULT_DENIED
            assert effects == (bad_input(STRANGER_INTERVAL, msg_id=gpi, source=[42, 1]),)
    assert acked(answer(command(cmd, gpi, 0, src=(42, 1)))[1])[1] == mavlink.MAV_RESULT_ACCEPTED
    for src in (COMPANION, (255, 190)):
        schedule, replies, _ = answer(command(cmd, gpi, -1, src=src))
        assert acked(replies)[1] == mavlink.MAV_RESULT_ACCEPTED and gpi not in schedule.interval_us
    # a system that announced itself as a ground station
    ok = cs.handle(ONBOARD, command(cmd, gpi, -1, src=(42, 1)), frame(), offboard_link=True,
                               gps_fix=True, gcs_sysids=frozenset({42}))  # fmt: skip
    assert acked(ok[1])[1] == mavlink.MAV_RESULT_ACCEPTED


def test_heartbeat_interval_fails_as_on_px4_and_nan_is_denied() -> None:
    cmd = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    schedule, replies, effects = answer(command(cmd, mavlink.MAVLINK_MSG_ID_HEARTBEAT, 100_000))
    assert (schedule, acked(replies)[1], effects) == (ONBOARD, mavlink.MAV_RESULT_FAILED, ())
    schedule, replies, _ = answer(command(cmd, NAN, 100_000))
    assert (schedule, acked(replies)[1]) == (ONBOARD, mavlink.MAV_RESULT_DENIED)


def test_request_message_sends_it_once_after_the_ack() -> None:
    cmd = mavlink.MAV_CMD_REQUEST_MESSAGE
    _, replies, _ = answer(command(cmd, tm.ID_HOME_POSITION))
    assert acked(replies)[1] == mavlink.MAV_RESULT_ACCEPTED
    assert [r.get_type() for r in replies] == ["COMMAND_ACK", "HOME_POSITION"]
    _, replies, _ = answer(command(cmd, 9999))  # not a message it sends
    assert acked(replies)[1] == mavlink.MAV_RESULT_DENIED and len(replies) == 1


def test_no_global_position_without_a_gps_fix() -> None:
    cmd = command(mavlink.MAV_CMD_REQUEST_MESSAGE, tm.ID_GLOBAL_POSITION_INT)
    assert [r.get_type() for r in answer(cmd)[1]] == ["COMMAND_ACK", "GLOBAL_POSITION_INT"]
    _, replies, _ = answer(cmd, gps_fix=False)
    assert acked(replies)[1] == mavlink.MAV_RESULT_DENIED and len(replies) == 1


@pytest.mark.parametrize(
    ("cmd", "sent"),
    [
        (mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, "AUTOPILOT_VERSION"),
        (mavlink.MAV_CMD_GET_HOME_POSITION, "HOME_POSITION"),
    ],
)
def test_one_shot_requests(cmd: int, sent: str) -> None:
    _, replies, _ = answer(command(cmd, 1))
    assert acked(replies)[1] == mavlink.MAV_RESULT_ACCEPTED
    assert [r.get_type() for r in replies] == ["COMMAND_ACK", sent]


def test_anything_else_is_unsupported() -> None:
    schedule, replies, effects = answer(command(mavlink.MAV_CMD_DO_SET_SERVO, 1, 1500))
    assert (schedule, effects) == (ONBOARD, ())
    assert acked(replies) == (mavlink.MAV_CMD_DO_SET_SERVO, mavlink.MAV_RESULT_UNSUPPORTED, GCS)
