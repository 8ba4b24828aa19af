"""MAVLink 2 signing on the SITL's links over real UDP (docs/SIGNING.md): a frame captured in an
earlier run is refused, a stranger's far-future frame cannot lock the companion out, and the
runner's per-run keys make every earlier run's frames fail their signature."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from mavsign import SigningGuard, Verdict, timestamp_at
from sitl.app import SitlApp
from sitl.autopilot_config import LinkConfig, ShellConfig
from sitl.link import LinkName, UdpLink
from tests.sitl.test_protocol_udp import Client, running

KEY = bytes(range(1, 33))
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM


@contextmanager
def signed_app(off: Client, key: bytes, state_file: Path | None = None) -> Iterator[SitlApp]:
    shell = ShellConfig(
        link=LinkConfig(
            offboard_port=off.port,
            gcs_enabled=False,
            offboard_bind_port=0,
            signing_key_hex=key.hex(),
            signing_state_file=str(state_file or ""),
        )
    )
    with running(SitlApp(None, shell=shell)) as app:
        off.peer = None
        assert off.connect() is not None
        yield app


def signing_client(key: bytes) -> Client:
    """The companion (1/191), signing with ``key`` from the clock, as pymavlink's setup_signing."""
    c = Client()
    c.parser.signing.secret_key = key  # pymavlink's own check of what the SITL sends: fine for a test
    c.mav.signing.secret_key, c.mav.signing.sign_outgoing = key, True
    c.mav.signing.timestamp = timestamp_at(time.time())
    return c


def arm_frame(c: Client) -> bytes:
    return bytes(mavlink.MAVLink_command_long_message(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(c.mav))


def test_a_frame_captured_in_an_earlier_run_is_refused_as_a_replay(tmp_path: Path) -> None:
    state = tmp_path / "sitl-signing.json"
    off = signing_client(KEY)
    try:
        with signed_app(off, KEY, state):
            captured = arm_frame(off)  # run 1: the companion arms; an eavesdropper keeps the frame
            off.send_raw(captured)
            assert off.acks(ARM) == [mavlink.MAV_RESULT_ACCEPTED]
        assert state.exists(), "the stream table was saved at the end of the run"
        with signed_app(off, KEY, state) as app:  # run 2, same key, seconds later
            off.send_raw(captured)
            assert off.acks(ARM, timeout=0.6) == [], "the replayed arm command is refused"
            assert not app.state.arming
            assert app.signing.counts[Verdict.REPLAYED] == 1
            off.command(ARM, 1.0)  # the companion itself goes on: its timestamps move forward
            assert off.acks(ARM) == [mavlink.MAV_RESULT_ACCEPTED]
    finally:
        off.close()


def test_with_a_fresh_key_per_run_an_earlier_runs_frame_fails_its_signature() -> None:
    first, second = signing_client(KEY), signing_client(bytes(range(2, 34)))
    try:
        with signed_app(first, KEY):
            captured = arm_frame(first)
        with signed_app(second, bytes(range(2, 34))) as app:
            second.send_raw(captured)
            assert second.acks(ARM, timeout=0.6) == [] and not app.state.arming
            assert app.signing.counts[Verdict.BAD_SIGNATURE] == 1
    finally:
        first.close()
        second.close()


def test_a_strangers_far_future_frame_cannot_lock_the_companion_out() -> None:
    off = signing_client(KEY)
    stranger = Client(sysid=1, compid=191)  # claims to be the companion
    stranger.mav.signing.secret_key, stranger.mav.signing.sign_outgoing = bytes(32), True
    stranger.mav.signing.timestamp = timestamp_at(time.time()) + 10**12  # 4 months ahead
    try:
        with signed_app(off, KEY) as app:
            stranger.peer = off.peer
            for _ in range(5):
                stranger.command(ARM, 1.0)
            time.sleep(0.2)
            assert not app.state.arming and app.signing.counts[Verdict.BAD_SIGNATURE] == 5
            off.command(ARM, 1.0)
            assert off.acks(ARM) == [mavlink.MAV_RESULT_ACCEPTED], "the companion is not locked out"
            assert app.signing.counts[Verdict.REPLAYED] == 0
    finally:
        off.close()
        stranger.close()


def test_the_sitls_signing_timestamps_follow_the_clock() -> None:
    """A client that joins minutes after boot must not find the SITL's streams a minute stale."""
    t = [1.8e9]
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(2.0)
    guard = SigningGuard(KEY, unix_time=lambda: t[0])
    link = UdpLink(LinkName.OFFBOARD, ("127.0.0.1", 0), peer.getsockname(), signing=guard)
    try:
        hb = mavlink.MAVLink_heartbeat_message(2, 12, 29, 0x03040000, 3, 3)
        for _ in range(3):
            link.send([hb])
            first = peer.recvfrom(65535)[0]
        t[0] += 300.0  # five minutes of running
        link.send([hb])
        later = peer.recvfrom(65535)[0]
        ts = [int.from_bytes(f[-12:-6], "little") for f in (first, later)]
        assert ts[0] >= timestamp_at(1.8e9) and ts[1] >= timestamp_at(t[0])
        newcomer = SigningGuard(KEY, unix_time=lambda: t[0])
        assert newcomer.verify(later, 1, 1)
    finally:
        link.close()
        peer.close()
