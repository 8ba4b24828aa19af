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


def camera_heartbeat():
    return wire(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_CAMERA, 8, 0, 0, 4, 3), 1, 100)


def camera_information():
    from sitl.camera_config import CameraConfig
    from sitl.imagestream import camera_information as info

    return wire(info(CameraConfig(), 0.0), 1, 100)


def camera_requests(out) -> list[str]:
    got = [m.get_type() for m in out if m.get_type() == "DATA_TRANSMISSION_HANDSHAKE"]
    got += [
        "REQUEST_CAMERA_INFORMATION"
        for m in out
        if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_REQUEST_MESSAGE
    ]
    return got


def test_the_first_tick_introduces_us_and_starts_configuring():
    core = CompanionCore(CompanionConfig())
    core.handle(heartbeat())
    out = core.handle(attitude(10))
    hb = next(m for m in out if m.get_type() == "HEARTBEAT")
    assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    assert "PARAM_REQUEST_READ" in kinds(out), "MPC_THR_HOVER is asked for"
    commands = [m.command for m in out if m.get_type() == "COMMAND_LONG"]
    assert mavlink.MAV_CMD_SET_MESSAGE_INTERVAL in commands


def test_no_camera_request_before_the_camera_has_sent_a_heartbeat():
    """PX4 logs "Ignore command 512" for a CAMERA_INFORMATION request to a camera that is not there."""
    core = CompanionCore(CompanionConfig())
    core.handle(heartbeat())
    for k in range(1, 501):  # 5 s
        assert camera_requests(core.handle(attitude(10 * k))) == []
    core.handle(camera_heartbeat())
    out = core.handle(attitude(5010))
    assert camera_requests(out) == ["DATA_TRANSMISSION_HANDSHAKE", "REQUEST_CAMERA_INFORMATION"]


def test_the_calibration_is_asked_for_every_second_until_it_comes_even_while_frames_flow():
    core = CompanionCore(CompanionConfig())
    core.handle(heartbeat())
    core.handle(camera_heartbeat())
    asked = []
    for k in range(1, 351):
        if "REQUEST_CAMERA_INFORMATION" in camera_requests(core.handle(attitude(10 * k))):
            asked.append(10 * k)
    assert asked == [10, 1010, 2010, 3010]
    core.handle(camera_information())
    assert core.vision.intrinsics is not None
    for k in range(351, 700):
        assert "REQUEST_CAMERA_INFORMATION" not in camera_requests(core.handle(attitude(10 * k)))


def test_without_frames_the_image_stream_is_requested_again_every_two_seconds_of_autopilot_time():
    core = CompanionCore(CompanionConfig())
    core.handle(heartbeat())
    core.handle(camera_heartbeat())
    core.handle(camera_information())
    requests = []
    for k in range(1, 701):  # 7 s at 100 Hz
        if "DATA_TRANSMISSION_HANDSHAKE" in kinds(core.handle(attitude(10 * k))):
            requests.append(10 * k)
    gaps = [b - a for a, b in itertools.pairwise(requests)]
    assert requests[0] == 10 and len(gaps) == 3
    assert all(2000 <= g <= 2020 for g in gaps), gaps


def test_idle_setpoints_carry_zero_thrust_until_the_autopilot_says_it_is_in_the_air():
    core = CompanionCore(CompanionConfig())
    core.handle(heartbeat())
    thrusts = [core.handle(attitude(10 * k))[-1].thrust for k in range(1, 20)]
    assert thrusts == [0.0] * 19, "landed state unknown: zero thrust"
    ext = mavlink.MAVLink_extended_sys_state_message(0, mavlink.MAV_LANDED_STATE_ON_GROUND)
    core.handle(wire(ext))
    assert core.handle(attitude(300))[-1].thrust == 0.0
    core.handle(wire(mavlink.MAVLink_extended_sys_state_message(0, mavlink.MAV_LANDED_STATE_IN_AIR)))
    assert core.handle(attitude(310))[-1].thrust == CompanionConfig().table.hover_thrust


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


def test_every_companion_sub_table_the_flight_core_binds_is_accepted_by_the_daemons_binder():
    """[companion.intercept], [companion.guards], [companion.turn], ...: each sub-table the flight
    core binds is read by the whole companion, with its values (none is refused as unknown)."""
    from companion.core import load_companion_config
    from companion.flight import FLIGHT_KEYS
    from missionfile import loads

    tables = sorted(FLIGHT_KEYS - {"controller", "mass_kg"})
    assert {"intercept", "guards", "turn", "entry"} <= set(tables)
    body = {name: "" for name in tables} | {"intercept": "cruise_height_m = 3.0\n"}
    text = "[companion]\nmass_kg = 1.0\n" + "".join(f"[companion.{n}]\n{b}" for n, b in body.items())
    cfg = load_companion_config(loads(text, "m.toml"))
    assert cfg.flight.airframe.mass_kg == 1.0
    assert cfg.flight.intercept.cruise_height_m == 3.0
