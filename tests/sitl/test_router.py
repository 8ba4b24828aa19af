"""Routing of the SITL's frames (sitl/router.py): pure decisions, and the impairment on real UDP."""

from __future__ import annotations

import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl import router
from sitl.effects import bad_input
from sitl.link import LinkName, Received, UdpLink
from sitl.netem import NetemConfig
from tests.sitl.wire import received

CAMERA = (1, 100)
PLATFORM = (2, 1)
GIMBAL = (1, 154)
PARTICIPANTS = (PLATFORM, CAMERA, GIMBAL)


def test_whose_messages_each_link_carries() -> None:
    def carried(link: LinkName, own_platform_link: bool) -> list[tuple[int, bool]]:
        return [
            (sysid, gcs)
            for sysid in (1, 2)
            for gcs in (False, True)
            if router.carries(link, sysid, gcs=gcs, own_platform_link=own_platform_link)
        ]

    assert carried(LinkName.OFFBOARD, own_platform_link=False) == [
        (1, False),
        (1, True),
        (2, False),
        (2, True),
    ]
    assert carried(LinkName.OFFBOARD, own_platform_link=True) == [(1, False), (1, True)]
    assert carried(LinkName.PLATFORM, own_platform_link=True) == [(2, False), (2, True)]
    assert carried(LinkName.GCS, own_platform_link=True) == [(1, True), (2, True)]
    assert [router.carries_telemetry(name) for name in LinkName] == [True, True, False]


def test_the_platform_link_goes_to_the_platform_system_only() -> None:
    cmd = received(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    assert router.route(LinkName.PLATFORM, cmd, PARTICIPANTS) == router.Route(participants=(0,))


def test_a_heartbeat_is_the_shells() -> None:
    hb = received(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    assert router.route(LinkName.GCS, hb, PARTICIPANTS) == router.Route(heartbeat=True)


def test_the_autopilots_own_messages() -> None:
    for msg in (
        mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5),
        mavlink.MAVLink_timesync_message(0, 1),  # no target fields
    ):
        assert router.route(LinkName.OFFBOARD, received(msg), PARTICIPANTS) == router.Route(autopilot=True)


def test_another_systems_message_goes_to_that_participant_or_is_refused() -> None:
    to_platform = received(mavlink.MAVLink_command_long_message(2, 1, 512, 0, 33, 0, 0, 0, 0, 0, 0))
    assert router.route(LinkName.OFFBOARD, to_platform, PARTICIPANTS) == router.Route(participants=(0,))
    stranger = received(mavlink.MAVLink_param_request_list_message(9, 1))
    assert router.route(LinkName.OFFBOARD, stranger, PARTICIPANTS) == router.Route(
        refused=bad_input("message for another system", msg="PARAM_REQUEST_LIST", target_system=9)
    )


def test_another_component_gets_it_alone_and_an_absent_one_silence() -> None:
    to_camera = received(mavlink.MAVLink_command_long_message(1, 100, 2000, 0, 0, 0, 0, 0, 0, 0, 0))
    assert router.route(LinkName.OFFBOARD, to_camera, PARTICIPANTS) == router.Route(participants=(1,))
    to_nobody = received(mavlink.MAVLink_command_long_message(1, 42, 2000, 0, 0, 0, 0, 0, 0, 0, 0))
    assert router.route(LinkName.OFFBOARD, to_nobody, PARTICIPANTS) == router.Route()


def test_broadcasts_and_the_image_request_go_to_this_systems_components_then_the_autopilot() -> None:
    bcast = received(mavlink.MAVLink_command_long_message(0, 0, 512, 0, 33, 0, 0, 0, 0, 0, 0))
    assert router.route(LinkName.OFFBOARD, bcast, PARTICIPANTS) == router.Route(
        participants=(1, 2), autopilot=True
    )
    handshake = received(mavlink.MAVLink_data_transmission_handshake_message(0, 0, 640, 480, 0, 253, 80))
    assert router.route(LinkName.OFFBOARD, handshake, PARTICIPANTS) == router.Route(
        participants=(1, 2), autopilot=True
    )


# ------------------------------------------------------------------ impairment, real sockets
@pytest.fixture
def offboard_pair():
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(0.5)
    link = UdpLink(LinkName.OFFBOARD, ("127.0.0.1", 0), peer.getsockname())
    yield link, peer
    link.close()
    peer.close()


def test_without_impairment_nothing_is_held(offboard_pair) -> None:
    link, _peer = offboard_pair
    imp = router.Impairment(
        NetemConfig(), 1, {LinkName.OFFBOARD: link}, lambda: 0, lambda: None, lambda tag, overtaken: None
    )
    assert link.egress is None and imp.counters() == {}
    frames = [Received(LinkName.OFFBOARD, received(mavlink.MAVLink_timesync_message(0, 1)))]
    assert imp.arrived(LinkName.OFFBOARD, frames) == frames


def test_a_delayed_datagram_leaves_when_the_sim_clock_says_and_its_tag_with_it(offboard_pair) -> None:
    link, peer = offboard_pair
    now = [0]
    left: list[object] = []
    imp = router.Impairment(
        NetemConfig(latency_s=0.02),
        1,
        {LinkName.OFFBOARD: link},
        lambda: now[0],
        lambda: "tick-0",
        lambda tag, overtaken: left.append(tag),
    )
    link.send([mavlink.MAVLink_timesync_message(0, 1)])
    peer.settimeout(0.05)
    with pytest.raises(TimeoutError):
        peer.recvfrom(2048)  # held: 20 ms of sim time have not passed
    now[0] = 19_999
    imp.release_outgoing()
    assert left == []
    now[0] = 20_000
    imp.release_outgoing()
    data, _ = peer.recvfrom(2048)
    assert mavlink.MAVLink(None).decode(bytearray(data)).get_type() == "TIMESYNC"
    assert left == ["tick-0"]
    assert imp.counters()["offboard_out"]["delivered"] == 1


def test_a_received_datagram_is_acted_on_after_its_delay(offboard_pair) -> None:
    link, _ = offboard_pair
    now = [1_000]
    imp = router.Impairment(
        NetemConfig(latency_s=0.01),
        1,
        {LinkName.OFFBOARD: link},
        lambda: now[0],
        lambda: None,
        lambda tag, overtaken: None,
    )
    frames = [Received(LinkName.OFFBOARD, received(mavlink.MAVLink_timesync_message(0, 1)))]
    assert imp.arrived(LinkName.OFFBOARD, frames) == []
    now[0] = 11_000
    assert imp.release_incoming() == frames
    assert imp.release_incoming() == []


def test_at_the_tick_end_what_is_sent_leaves_only_on_release_the_platform_link_first() -> None:
    """Lockstep with a barrier: nothing leaves while the loop sends or reads; at the release,
    the platform's own link goes before the offboard link (a client reads its platform
    connection before each autopilot datagram)."""
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(1.0)
    links = {
        name: UdpLink(name, ("127.0.0.1", 0), client.getsockname())
        for name in (LinkName.PLATFORM, LinkName.OFFBOARD)
    }
    try:
        imp = router.Impairment(
            NetemConfig(jitter_s=0.001),  # delays of 0..1 ms: many of them clipped to 0
            1,
            links,
            lambda: 0,
            lambda: None,
            lambda tag, overtaken: None,
            at_tick_end=True,
        )
        for i in range(20):
            links[LinkName.OFFBOARD].send([mavlink.MAVLink_timesync_message(0, i)])
            links[LinkName.PLATFORM].send([mavlink.MAVLink_timesync_message(0, 100 + i)], 2, 1)
        client.setblocking(False)
        with pytest.raises(BlockingIOError):
            client.recvfrom(2048)  # held, delay 0 or not
        client.setblocking(True)
        imp.release_outgoing()
        due = imp.counters()["offboard_out"]["delivered"] + imp.counters()["platform_out"]["delivered"]
        assert due > 0
        parser = mavlink.MAVLink(None)
        got = [parser.decode(bytearray(client.recvfrom(2048)[0])) for _ in range(due)]
        systems = [m.get_srcSystem() for m in got]
        assert systems == sorted(systems, reverse=True), "the platform's (2) before the autopilot's (1)"
    finally:
        for link in links.values():
            link.close()
        client.close()
