"""The companion's core: messages in, messages out, in autopilot time (the lockstep contract)."""

from __future__ import annotations

import itertools

from pymavlink.dialects.v20 import common as mavlink

from companion.core import CompanionConfig, CompanionCore

PX4_LOITER = (4 << 16) | (3 << 24)


def wire(msg, sysid=1, compid=1):
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(mav)))


def heartbeat():
    return wire(mavlink.MAVLink_heartbeat_message(2, 12, 29, PX4_LOITER, 3, 3))


def attitude(t_ms: int, sysid=1, compid=1):
    return wire(mavlink.MAVLink_attitude_message(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), sysid, compid)


def kinds(msgs) -> list[str]:
    return [m.get_type() for m in msgs]


def test_every_attitude_sample_is_answered_by_one_setpoint_with_its_time_last():
    core = CompanionCore(CompanionConfig())
    core.handle(heartbeat())
    for k in range(1, 50):
        out = core.handle(attitude(10 * k))
        assert kinds(out).count("SET_ATTITUDE_TARGET") == 1
        sp = out[-1]
        assert sp.get_type() == "SET_ATTITUDE_TARGET" and sp.time_boot_ms == 10 * k
        assert sp.type_mask == mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
        assert (sp.target_system, sp.target_component) == (1, 1)
        assert 0.0 <= sp.thrust <= 1.0


def test_other_messages_and_other_systems_do_not_tick():
    core = CompanionCore(CompanionConfig())
    assert core.handle(heartbeat()) == []
    assert core.handle(attitude(10, sysid=2)) == []
    assert core.handle(attitude(10, compid=100)) == []


def test_the_first_tick_introduces_us_and_starts_configuring():
    core = CompanionCore(CompanionConfig())
    core.handle(heartbeat())
    out = core.handle(attitude(10))
    hb = next(m for m in out if m.get_type() == "HEARTBEAT")
    assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    assert "DATA_TRANSMISSION_HANDSHAKE" in kinds(out), "the image stream is requested"
    assert "PARAM_REQUEST_READ" in kinds(out), "MPC_THR_HOVER is asked for"
    commands = [m.command for m in out if m.get_type() == "COMMAND_LONG"]
    assert mavlink.MAV_CMD_SET_MESSAGE_INTERVAL in commands
    assert mavlink.MAV_CMD_REQUEST_MESSAGE in commands, "CAMERA_INFORMATION is asked for"


def test_without_frames_the_image_stream_is_requested_again_every_two_seconds_of_autopilot_time():
    core = CompanionCore(CompanionConfig())
    core.handle(heartbeat())
    requests = []
    for k in range(1, 701):  # 7 s at 100 Hz
        if "DATA_TRANSMISSION_HANDSHAKE" in kinds(core.handle(attitude(10 * k))):
            requests.append(10 * k)
    gaps = [b - a for a, b in itertools.pairwise(requests)]
    assert requests[0] == 10 and len(gaps) == 3
    assert all(2000 <= g <= 2020 for g in gaps), gaps


def test_a_long_decision_goes_out_whole_as_statustext_chunks():
    from companion.core import statustext_chunks

    text = "HOMING: attempt 2: target in steady view for 1.0 s (31 fixes), 183 s of the landing budget left"
    chunks = [wire(m) for m in statustext_chunks(text, 7)]
    assert len(chunks) == 2 and {c.id for c in chunks} == {7}
    assert [c.chunk_seq for c in chunks] == [0, 1]
    assert "".join(c.text for c in chunks) == text
    exact = [wire(m) for m in statustext_chunks("x" * 100, 8)]
    assert [len(c.text) for c in exact] == [50, 50, 0]  # an empty chunk ends a text of whole chunks
    short = statustext_chunks("LANDED: disarm", 9)
    assert len(short) == 1 and short[0].id == 0
