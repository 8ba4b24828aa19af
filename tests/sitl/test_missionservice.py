"""The mission protocol as a specification: sitl.missionservice.handle, no sockets."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl import missionservice
from tests.sitl.wire import received


@pytest.mark.parametrize("mission_type", [0, 1, 2])  # mission, fence, rally
def test_every_plan_is_empty(mission_type: int) -> None:
    (count,) = missionservice.handle(
        received(mavlink.MAVLink_mission_request_list_message(1, 1, mission_type))
    )
    assert count.get_type() == "MISSION_COUNT"
    assert (count.count, count.mission_type) == (0, mission_type)
    assert (count.target_system, count.target_component) == (255, 190)  # back to the requester


def test_clear_all_is_accepted_and_an_upload_is_refused() -> None:
    (cleared,) = missionservice.handle(received(mavlink.MAVLink_mission_clear_all_message(1, 1, 1), 42, 7))
    (upload,) = missionservice.handle(received(mavlink.MAVLink_mission_count_message(1, 1, 3, 0), 42, 7))
    assert (cleared.type, cleared.mission_type) == (mavlink.MAV_MISSION_ACCEPTED, 1)
    assert upload.type == mavlink.MAV_MISSION_UNSUPPORTED
    assert {(m.target_system, m.target_component) for m in (cleared, upload)} == {(42, 7)}


def test_other_messages_are_not_its_business() -> None:
    with pytest.raises(ValueError, match="not a mission request"):
        missionservice.handle(
            received(mavlink.MAVLink_mission_item_int_message(1, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0))
        )
