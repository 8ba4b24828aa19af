"""TIMESYNC as a specification: sitl.timesync.handle, no sockets."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from sitl import timesync
from tests.sitl.wire import received


def test_a_request_is_answered_with_sim_time_in_ns_and_the_peer_time_echoed() -> None:
    (answer,) = timesync.handle(received(mavlink.MAVLink_timesync_message(0, 123456789)), t_us=2_500_000)
    assert (answer.tc1, answer.ts1) == (2_500_000_000, 123456789)


def test_at_boot_the_answer_is_not_zero_which_would_read_as_a_request() -> None:
    (answer,) = timesync.handle(received(mavlink.MAVLink_timesync_message(0, 5)), t_us=0)
    assert answer.tc1 == 1


def test_an_answer_gets_no_reply() -> None:
    assert timesync.handle(received(mavlink.MAVLink_timesync_message(7, 5)), t_us=10) == ()
