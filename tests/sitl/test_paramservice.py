"""The parameter protocol as a specification: sitl.paramservice.handle, no sockets."""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl import paramservice
from sitl.autopilot_config import AutopilotConfig
from sitl.config import PhysicsConfig
from sitl.effects import Announcement, bad_input, event
from sitl.params import ParamStore, make_store, sitl_param_specs
from tests.sitl.wire import received

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32
NO_GCS: frozenset[int] = frozenset()


def store() -> ParamStore:
    return make_store(sitl_param_specs(AutopilotConfig(), PhysicsConfig()))


def param_set(name: bytes, value: float, ptype: int = REAL32, sysid: int = 255, compid: int = 190):
    return received(mavlink.MAVLink_param_set_message(1, 1, name, value, ptype), sysid, compid)


def test_request_list_answers_every_parameter_in_index_order() -> None:
    s = store()
    out, replies, effects = paramservice.handle(
        s, received(mavlink.MAVLink_param_request_list_message(1, 1)), NO_GCS
    )
    assert out is s and effects == ()
    assert [r.param_index for r in replies] == list(range(len(s)))
    assert [r.param_id for r in replies] == [spec.name for spec in s.specs]
    assert {r.param_count for r in replies} == {len(s)}


def test_request_read_by_index_and_by_name() -> None:
    s = store()
    i = s.index_of("MIS_TAKEOFF_ALT")
    assert i is not None
    _, by_index, _ = paramservice.handle(
        s, received(mavlink.MAVLink_param_request_read_message(1, 1, b"", i)), NO_GCS
    )
    _, by_name, _ = paramservice.handle(
        s, received(mavlink.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1)), NO_GCS
    )
    assert [(r.param_id, r.param_index, r.param_value) for r in by_index] == [("MIS_TAKEOFF_ALT", i, 2.5)]
    assert [(r.param_id, r.param_index) for r in by_name] == [("MIS_TAKEOFF_ALT", i)]


@pytest.mark.parametrize(("name", "index"), [(b"NO_SUCH_PARAM", -1), (b"", 10_000)])
def test_request_read_of_nothing_gets_no_answer(name: bytes, index: int) -> None:
    s = store()
    out, replies, effects = paramservice.handle(
        s, received(mavlink.MAVLink_param_request_read_message(1, 1, name, index)), NO_GCS
    )
    assert (out, replies, effects) == (s, (), ())


def test_accepted_set_returns_the_new_store_the_new_value_and_a_param_event() -> None:
    s = store()
    out, replies, effects = paramservice.handle(s, param_set(b"MIS_TAKEOFF_ALT", 4.0), NO_GCS)
    assert out["MIS_TAKEOFF_ALT"] == 4.0 and s["MIS_TAKEOFF_ALT"] == 2.5  # the old store is untouched
    assert [(r.param_id, r.param_value) for r in replies] == [("MIS_TAKEOFF_ALT", 4.0)]
    assert effects == (event("PARAM", name="MIS_TAKEOFF_ALT", value=4.0),)


def test_int32_set_is_decoded_bytewise_as_px4_sends_it() -> None:
    bytewise = struct.unpack("<f", struct.pack("<i", 5))[0]  # Land mode
    out, replies, _ = paramservice.handle(store(), param_set(b"COM_OBL_RC_ACT", bytewise, INT32), NO_GCS)
    assert out["COM_OBL_RC_ACT"] == 5
    assert replies[0].param_type == INT32 and replies[0].param_value == bytewise


@pytest.mark.parametrize(
    ("name", "value", "why"),
    [
        (b"SIH_MASS", 2.0, "read_only"),
        (b"MPC_THR_HOVER", 7.0, "out_of_range"),
        (b"MIS_TAKEOFF_ALT", math.inf, "not_finite"),
    ],
)
def test_refused_set_answers_the_unchanged_value_and_records_why(name: bytes, value: float, why: str) -> None:
    s = store()
    out, replies, effects = paramservice.handle(s, param_set(name, value), NO_GCS)
    text = name.decode()
    assert out is s
    assert [(r.param_id, r.param_value) for r in replies] == [(text, pytest.approx(s[text]))]
    assert effects == (bad_input(f"PARAM_SET refused: {why}", name=text),)


def test_unknown_parameter_gets_no_answer_only_a_bad_input() -> None:
    s = store()
    out, replies, effects = paramservice.handle(s, param_set(b"NO_SUCH_PARAM", 1.0), NO_GCS)
    assert (out, replies) == (s, ())
    assert effects == (bad_input("PARAM_SET for an unknown parameter", name="NO_SUCH_PARAM"),)


def test_a_stranger_may_not_set_and_the_ground_station_hears_of_it() -> None:
    s = store()
    out, replies, effects = paramservice.handle(
        s, param_set(b"MIS_TAKEOFF_ALT", 4.0, sysid=42, compid=1), NO_GCS
    )
    assert out is s
    assert [(r.param_id, r.param_value) for r in replies] == [("MIS_TAKEOFF_ALT", 2.5)]
    assert effects == (
        bad_input(
            "PARAM_SET refused: not from a GCS or the companion", name="MIS_TAKEOFF_ALT", source=[42, 1]
        ),
        Announcement(mavlink.MAV_SEVERITY_WARNING, "Param MIS_TAKEOFF_ALT not set: 42/1 not a GCS"),
    )


@pytest.mark.parametrize(
    ("sysid", "compid", "gcs"), [(1, 191, NO_GCS), (42, 1, frozenset({42})), (255, 1, NO_GCS)]
)
def test_the_companion_and_ground_stations_may_set(sysid: int, compid: int, gcs: frozenset[int]) -> None:
    out, _, effects = paramservice.handle(
        store(), param_set(b"MIS_TAKEOFF_ALT", 4.0, sysid=sysid, compid=compid), gcs
    )
    assert out["MIS_TAKEOFF_ALT"] == 4.0
    assert [e.kind for e in effects] == ["PARAM"]  # type: ignore[union-attr]


def test_other_messages_are_not_its_business() -> None:
    with pytest.raises(ValueError, match="not a parameter request"):
        paramservice.handle(store(), received(mavlink.MAVLink_timesync_message(0, 1)), NO_GCS)
