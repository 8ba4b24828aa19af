"""The platform system on a link of its own ([link] platform_port, issue 8.4): like a real PX4,
only the autopilot and its components are then on the offboard link."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from sitl.app import SitlApp
from sitl.autopilot_config import LinkConfig, ShellConfig
from sitl.link import LinkName
from tests.sitl.test_lockstep import next_attitude
from tests.sitl.test_protocol_udp import Client, running

pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def platform_app() -> Iterator[tuple[SitlApp, Client, Client]]:
    """A lockstep SITL running with the platform on a port of its own: (app, offboard client,
    platform receiver); stopped and closed, clients too, after the test."""
    off, plat = Client(), Client()
    try:
        shell = ShellConfig(
            link=LinkConfig(
                offboard_port=off.port, gcs_enabled=False, offboard_bind_port=0, platform_port=plat.port
            )
        )
        with running(SitlApp(None, lockstep=True, shell=shell)) as app:
            yield app, off, plat
    finally:
        off.close()
        plat.close()


def test_platform_frames_go_to_their_own_port_and_never_on_the_offboard_link(platform_app) -> None:
    _app, off, plat = platform_app
    off.connect()
    on_offboard = []
    while True:
        att, before = next_attitude(off)
        assert att is not None
        on_offboard += before
        off.setpoint(0.0, time_boot_ms=att.time_boot_ms)
        if att.time_boot_ms >= 1200:
            break
    on_platform = []
    while frames := plat.recv(0.2):
        on_platform += frames
    assert on_offboard and {m.get_srcSystem() for m in on_offboard} == {1}
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in on_platform} == {(2, 1)}
    kinds = [m.get_type() for m in on_platform]
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "NAMED_VALUE_INT"} <= set(kinds)
    assert kinds.count("GLOBAL_POSITION_INT") == 13  # 10 Hz from t = 0 to 1.2 s, on the sim clock


def test_without_platform_port_the_platform_shares_the_offboard_link() -> None:
    off = Client()
    app = SitlApp(
        None,
        lockstep=True,
        shell=ShellConfig(link=LinkConfig(offboard_port=off.port, gcs_enabled=False, offboard_bind_port=0)),
    )
    try:
        assert LinkName.PLATFORM not in app.links
    finally:
        app.close()
        off.close()


def test_a_strangers_frame_on_the_platform_port_does_not_divert_the_platforms_stream(platform_app) -> None:
    """The companion only listens on its platform connection, so the SITL's platform link has no
    peer to keep: it sends to its configured receiver whoever writes to it (found by the fuzz
    test, tests/e2e/test_fuzz_landing.py: unsigned, the platform's GPS went to the fuzzer)."""
    from pymavlink.dialects.v20 import common as mavlink

    app, off, plat = platform_app
    stranger = Client(sysid=42, compid=1)
    stranger.peer = app.links[LinkName.PLATFORM].local_address
    try:
        off.connect()
        on_platform, to_stranger = [], []
        while True:
            att, _ = next_attitude(off)
            assert att is not None
            if att.time_boot_ms == 200:  # a valid frame from a stranger, then another one later
                stranger.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 4, 3))
            if att.time_boot_ms == 600:
                stranger.send(mavlink.MAVLink_param_request_list_message(1, 1))
            off.setpoint(0.0, time_boot_ms=att.time_boot_ms)
            while frames := plat.recv(0.001):
                on_platform += frames
            while frames := stranger.recv(0.001):
                to_stranger += frames
            if att.time_boot_ms >= 1200:
                break
        while frames := plat.recv(0.2):
            on_platform += frames
    finally:
        stranger.close()
    assert not to_stranger
    assert [m.get_type() for m in on_platform].count("GLOBAL_POSITION_INT") == 13  # none lost to it
