"""companion/link.py: the tick answer cache (pure), per-datagram parsing of a real
pymavlink udpin connection, and the datagram fast path against pymavlink's own parse_buffer."""

from __future__ import annotations

import socket

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from companion.core import attitude_target, heartbeat
from companion.link import AnswerCache, PeerLink, handle_tick_once, parse_v2_datagram, split_v2_frames
from mavsign import SigningGuard
from mavsign.core import timestamp_at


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


class _Core:
    """Counts what reaches the flight core (handle_tick_once decides what does)."""

    def __init__(self) -> None:
        self.handled: list[str] = []
        self.ticked = True

    def handle(self, msg) -> list:
        self.handled.append(msg.get_type())
        return (
            [attitude_target(msg.time_boot_ms, 0.5, (0.0, 0.0, 0.0))] if msg.get_type() == "ATTITUDE" else []
        )


def _from_autopilot(msg):
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(mavlink.MAVLink(None, 1, 1))))


def test_the_autopilots_timesync_request_is_answered_at_once_and_never_reaches_the_core() -> None:
    """The lockstep barrier over an impaired link (docs/CONTRACTS.md "Lockstep"): ts1 echoed,
    tc1 the companion's time (autopilot time, ns, never 0), the core untouched; an answer and a
    stranger's request are the core's business."""
    core, cache = _Core(), AnswerCache()
    request = _from_autopilot(mavlink.MAVLink_timesync_message(0, 50_000_001))
    (early,) = handle_tick_once(core, cache, request)
    assert (early.tc1, early.ts1) == (1, 50_000_001) and core.handled == [] and not core.ticked
    attitude = _from_autopilot(mavlink.MAVLink_attitude_message(40, 0, 0, 0, 0, 0, 0))
    handle_tick_once(core, cache, attitude)
    (late,) = handle_tick_once(core, cache, request)
    assert (late.tc1, late.ts1) == (40_000_000, 50_000_001) and core.handled == ["ATTITUDE"]
    answer = _from_autopilot(mavlink.MAVLink_timesync_message(7, 50_000_001))
    stranger = mavlink.MAVLink(None).decode(
        bytearray(mavlink.MAVLink_timesync_message(0, 3).pack(mavlink.MAVLink(None, 255, 190)))
    )
    assert handle_tick_once(core, cache, answer) == [] and handle_tick_once(core, cache, stranger) == []
    assert core.handled == ["ATTITUDE", "TIMESYNC", "TIMESYNC"]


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


# ---------------------------------------------------------------- the datagram fast path
# Reference: pymavlink's own parse_buffer on a twin parser with a twin signing guard.

KEY = bytes(range(32))
T_UNIX = 1.7e9  # both guards' clock: frames are signed around it


def _sender(signed: bool, ts: int) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=100)
    if signed:
        mav.signing.secret_key = KEY
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = ts
    return mav


def _receiver() -> tuple[mavlink.MAVLink, SigningGuard]:
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True  # as every mavutil connection's
    guard = SigningGuard(KEY, unix_time=lambda: T_UNIX)
    guard.attach(mav, sign_outgoing=False)
    return mav, guard


_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=32)
_MESSAGES = st.one_of(
    st.builds(
        lambda i, data: mavlink.MAVLink_encapsulated_data_message(i, list(data)),
        st.integers(0, 65535),
        st.binary(min_size=253, max_size=253),
    ),
    st.builds(mavlink.MAVLink_attitude_message, st.integers(0, 2**32 - 1), *[_FLOAT] * 6),
    st.builds(lambda t: mavlink.MAVLink_heartbeat_message(t, 12, 0, 0, 3, 3), st.integers(0, 40)),
    st.builds(
        lambda name, v: mavlink.MAVLink_param_value_message(name.encode(), v, 9, 100, 3),
        st.text("ABCXYZ_", max_size=16),
        _FLOAT,
    ),
)
#: (message, signed, timestamp offset from the guard's clock in 10 us units: old ones are refused)
_FRAME = st.tuples(_MESSAGES, st.booleans(), st.integers(-7_000_000, 1000))
_DAMAGE = st.one_of(
    st.none(),
    st.tuples(st.just("flip"), st.integers(0, 10_000), st.integers(1, 255)),
    st.tuples(st.just("truncate"), st.integers(0, 10_000)),
    st.tuples(st.just("prefix"), st.binary(min_size=1, max_size=3)),
    st.tuples(st.just("repeat")),
    st.tuples(st.just("flags"), st.integers(0, 5), st.integers(1, 255)),  # incompat_flags of frame k
)


def _datagram(frames, damage) -> tuple[bytes, bool]:
    """The packed frames back to back, damaged; and whether it is whole v2 frames by construction
    (undamaged, or repeated: the fast path must take it)."""
    now = timestamp_at(T_UNIX)
    packed = [bytes(m.pack(_sender(signed, now + dt))) for m, signed, dt in frames]
    kind = None if damage is None else damage[0]
    if kind == "flags":  # unknown incompat flags, or the signed bit flipped
        k = damage[1] % len(packed)
        f = packed[k]
        packed[k] = f[:2] + bytes([f[2] ^ damage[2]]) + f[3:]
    data = b"".join(packed)
    if kind is None:
        return data, True
    if kind == "repeat":
        return data + data, True  # a replay: the signed copies are refused the second time
    if kind == "flip":
        i = damage[1] % len(data)
        data = data[:i] + bytes([data[i] ^ damage[2]]) + data[i + 1 :]
    elif kind == "truncate":
        data = data[: damage[1] % len(data)]
    elif kind == "prefix":
        data = damage[1] + data
    return data, False


def _described(msgs) -> list[tuple]:
    out = []
    for m in msgs or []:
        if m.get_type() == "BAD_DATA":
            out.append(("BAD_DATA", bytes(m.data), m.reason))
        else:
            out.append(
                (
                    m.get_type(),
                    bytes(m.get_msgbuf()),
                    repr(m.to_dict()),
                    m.get_seq(),
                    m.get_signed(),
                    m._link_id,
                )
            )
    return out


def _state(mav, guard) -> tuple:
    return (
        mav.total_packets_received,
        mav.total_receive_errors,
        mav.total_bytes_received,
        mav.buf_len(),
        dict(guard.counts),
        dict(guard.streams),
        guard.local_ts,
    )


@settings(max_examples=300, deadline=None)
@given(st.lists(_FRAME, min_size=1, max_size=6), _DAMAGE)
def test_fast_datagram_parse_is_pymavlinks_parse_buffer(frames, damage) -> None:
    data, whole = _datagram(frames, damage)  # damaged ones may or may not still be whole frames
    fast_mav, fast_guard = _receiver()
    ref_mav, ref_guard = _receiver()
    before = _state(fast_mav, fast_guard)
    got = parse_v2_datagram(fast_mav, data)
    ref = ref_mav.parse_buffer(data)
    if whole:
        assert got is not None, "a datagram of whole v2 frames takes the fast path"
    if got is None:
        assert _state(fast_mav, fast_guard) == before, "refused: nothing done (pymavlink's parser takes it)"
        return
    assert _described(got) == _described(ref)
    assert _state(fast_mav, fast_guard) == _state(ref_mav, ref_guard)


def test_the_fast_path_refuses_what_it_does_not_cut() -> None:
    mav, _ = _receiver()
    msg = mavlink.MAVLink_attitude_message(1, 0, 0, 0, 0, 0, 0)
    att = bytes(msg.pack(_sender(False, 0)))
    v1 = bytes(msg.pack(_sender(False, 0), force_mavlink1=True))
    assert split_v2_frames(att + att) == [bytearray(att), bytearray(att)]
    assert split_v2_frames(att + v1) is None  # MAVLink 1: pymavlink's parser
    assert split_v2_frames(att[:-1]) is None  # ends inside a frame
    assert split_v2_frames(b"\x00" + att) is None  # not a v2 marker where a frame starts
    assert split_v2_frames(att[:2]) is None  # not even a header
    mav.parse_buffer(att[:5])  # a parser holding part of a frame (a stream connection)
    assert parse_v2_datagram(mav, att) is None
