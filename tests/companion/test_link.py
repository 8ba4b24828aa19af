"""companion/link.py: the tick answer cache (pure) and per-datagram parsing of a real
pymavlink udpin connection."""

from __future__ import annotations

import socket

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from companion.core import attitude_target, heartbeat
from companion.link import AnswerCache, PeerLink


def test_a_new_tick_is_not_cached_a_repeat_is_and_an_overtaken_one_gets_the_latest_setpoint() -> None:
    cache = AnswerCache(depth=3)
    assert cache.lookup(100) is None
    answer = [heartbeat(), attitude_target(100, 0.5, (0.1, 0.0, 0.0))]
    cache.store(100, answer)
    assert cache.lookup(110) is None, "newer than any answered: run the core"
    assert cache.lookup(100) == answer and cache.repeats == 1
    cache.store(120, [attitude_target(120, 0.6, (0.0, 0.2, 0.0))])
    late = cache.lookup(110)  # never answered, older than the latest
    assert late is not None and len(late) == 1 and cache.stale == 1
    sp = late[0]
    assert sp.time_boot_ms == 110 and sp.thrust == 0.6 and sp.body_pitch_rate == 0.2
    for k in (130, 140, 150):
        cache.store(k, [attitude_target(k, 0.5, (0.0, 0.0, 0.0))])
    assert cache.lookup(100)[0].time_boot_ms == 100, "evicted: answered as overtaken, never re-run"


def test_each_datagram_is_parsed_alone_and_the_peer_is_locked_on_its_first_heartbeat() -> None:
    conn = mavutil.mavlink_connection(
        "udpin:127.0.0.1:0", dialect="common", source_system=1, source_component=191
    )
    port = conn.port.getsockname()[1]
    ap_sock, stranger = (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM),
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM),
    )
    for s in (ap_sock, stranger):
        s.bind(("127.0.0.1", 0))
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    link = PeerLink(conn, (1, 1))
    try:
        hb = bytes(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav))
        att = bytes(mavlink.MAVLink_attitude_message(10, 0, 0, 0, 0, 0, 0).pack(mav))
        ap_sock.sendto(hb, ("127.0.0.1", port))
        assert link.wait(2.0) and [m.get_type() for m in link.receive()] == ["HEARTBEAT"]
        assert link.peer_address == ap_sock.getsockname()
        ap_sock.sendto(att[:9], ("127.0.0.1", port))  # ends inside a frame
        ap_sock.sendto(att, ("127.0.0.1", port))
        stranger.sendto(att, ("127.0.0.1", port))
        got = []
        while link.wait(0.3):
            got += link.receive()
        assert [m.get_type() for m in got] == ["ATTITUDE"]
        assert link.counters.truncated_datagrams == 1 and link.counters.foreign_datagrams == 1
        link.write(bytes(heartbeat().pack(conn.mav)))
        stranger.settimeout(0.3)
        ap_sock.settimeout(2.0)
        assert ap_sock.recvfrom(65535)[0][:1] == b"\xfd"
        try:
            stranger.recvfrom(65535)
            raise AssertionError("the stranger got a datagram")
        except TimeoutError:
            pass
    finally:
        link.close()
        ap_sock.close()
        stranger.close()
