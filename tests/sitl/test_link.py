"""UDP links: pymavlink framing, per-source encoders, batching, bad-input tolerance, signing."""

from __future__ import annotations

import random
import select
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavsign import timestamp_at
from sitl.link import MAX_DATAGRAM_PAYLOAD, BadInput, FrameEncoder, FrameParser, LinkName, UdpLink

pytestmark = pytest.mark.timeout(30)
KEY = bytes(range(32))


def hb(t: int = 2) -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(t, 12, 29, 0, 3, 3)


def frame(msg: mavlink.MAVLink_message, sysid: int = 1, compid: int = 191) -> bytes:
    return bytes(msg.pack(mavlink.MAVLink(None, sysid, compid)))


@pytest.fixture
def peer():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    yield s
    s.close()


def make_link(peer: socket.socket, **kw) -> UdpLink:
    return UdpLink(LinkName.OFFBOARD, ("127.0.0.1", 0), peer.getsockname(), **kw)


def test_parser_classifies_every_kind_of_bad_input() -> None:
    p = FrameParser()
    good = frame(hb())
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(good)
    unknown[7:10] = b"\x60\xea\x00"  # message id 60000
    cases = {
        bytes(bad_crc): [BadInput.BAD_CRC],
        good[:-3]: [BadInput.TRUNCATED],
        bytes(unknown): [BadInput.UNKNOWN_ID],
        b"hello world": [BadInput.GARBAGE],
    }
    for data, kinds in cases.items():
        msgs, bad = p.parse_datagram(data)
        assert msgs == [] and bad == kinds, data
    # a good frame after garbage in the same datagram survives, and a truncated datagram does
    # not swallow the next one
    msgs, bad = p.parse_datagram(b"\x00\x01garbage" + good)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"] and bad == [BadInput.GARBAGE]
    p.parse_datagram(good[:5])
    msgs, bad = p.parse_datagram(good)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"] and bad == []


def test_parser_survives_random_datagrams() -> None:
    p = FrameParser()
    rnd = random.Random(11)
    good = frame(hb())
    for _ in range(2000):
        data = bytes(rnd.randrange(256) for _ in range(rnd.randrange(0, 120)))
        if rnd.random() < 0.3:  # mutate a real frame
            b = bytearray(good)
            b[rnd.randrange(len(b))] = rnd.randrange(256)
            data = bytes(b)
        p.parse_datagram(data)
    msgs, bad = p.parse_datagram(good)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"] and bad == []


def test_each_source_has_its_own_sequence(peer: socket.socket) -> None:
    link = make_link(peer)
    try:
        link.send([hb(), hb()], 1, 1)
        link.send([hb()], 1, 100)
        link.send([hb()], 2, 1)
        link.send([hb()], 1, 1)
        parser = mavlink.MAVLink(None)
        seen = []
        for _ in range(4):
            data, _ = peer.recvfrom(65535)
            seen += [
                (m.get_srcSystem(), m.get_srcComponent(), m.get_seq()) for m in parser.parse_buffer(data)
            ]
        assert seen == [(1, 1, 0), (1, 1, 1), (1, 100, 0), (2, 1, 0), (1, 1, 2)]
    finally:
        link.close()


def test_frames_are_batched_in_order_within_the_datagram_limit(peer: socket.socket) -> None:
    link = make_link(peer)
    try:
        msgs = [mavlink.MAVLink_statustext_message(6, f"m{i}".encode(), 0, 0) for i in range(100)]
        link.send_groups([(msgs[:50], 1, 1), (msgs[50:], 2, 1)])
        parser = mavlink.MAVLink(None)
        got = []
        while len(got) < 100:
            data, _ = peer.recvfrom(65535)
            assert len(data) <= MAX_DATAGRAM_PAYLOAD
            got += parser.parse_buffer(data)
        assert [m.text for m in got] == [f"m{i}" for i in range(100)]
        assert [m.get_srcSystem() for m in got] == [1] * 50 + [2] * 50
        assert link.counters.frames_out == 100 and link.counters.bytes_out > 0
    finally:
        link.close()


def test_answers_to_whoever_was_heard_last(peer: socket.socket) -> None:
    link = make_link(peer)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    other.settimeout(2.0)
    try:
        assert link.remote == peer.getsockname()  # the default remote, from boot
        other.sendto(frame(hb(6)), link.local_address)
        other.sendto(b"junk", link.local_address)  # garbage does not steal the link
        peer.sendto(b"junk", link.local_address)
        select.select([link], [], [], 1.0)
        rx = link.receive()
        assert [r.msg.get_type() for r in rx] == ["HEARTBEAT"]
        assert link.remote == other.getsockname()
        assert link.counters.bad[BadInput.GARBAGE] == 2
        link.send([hb()])
        assert other.recvfrom(65535)[0][0] == mavlink.PROTOCOL_MARKER_V2
    finally:
        link.close()
        other.close()


def test_binding_a_busy_port_names_it(peer: socket.socket) -> None:
    busy = peer.getsockname()
    with pytest.raises(OSError, match=f"127.0.0.1:{busy[1]}"):
        UdpLink(LinkName.GCS, busy, ("127.0.0.1", 9))


def test_signing_signs_outgoing_and_refuses_unsigned_incoming(peer: socket.socket) -> None:
    link = make_link(peer, signing_key=KEY, unix_time=lambda: 1.7e9)
    try:
        link.send([hb()])
        data, _ = peer.recvfrom(65535)
        assert data[2] & mavlink.MAVLINK_IFLAG_SIGNED
        verifier = mavlink.MAVLink(None)
        verifier.signing.secret_key = KEY
        assert verifier.parse_buffer(data)[0].get_type() == "HEARTBEAT"
        # unsigned, and signed with the wrong key: refused
        peer.sendto(frame(hb(6)), link.local_address)
        wrong = mavlink.MAVLink(None, 1, 191)
        wrong.signing.secret_key = bytes(32)
        wrong.signing.sign_outgoing = True
        now_ts = timestamp_at(1.7e9)  # the link's clock
        wrong.signing.timestamp = now_ts + 10**9  # far in the future: must not lock the stream
        peer.sendto(bytes(hb(6).pack(wrong)), link.local_address)
        good = mavlink.MAVLink(None, 1, 191)
        good.signing.secret_key = KEY
        good.signing.sign_outgoing = True
        good.signing.timestamp = now_ts  # behind the stranger's: accepted all the same
        peer.sendto(bytes(hb(6).pack(good)), link.local_address)
        got = []
        while link.counters.datagrams_in < 3 and select.select([link], [], [], 1.0)[0]:
            got += link.receive()
        assert len(got) == 1 and got[0].msg.get_type() == "HEARTBEAT"
        assert link.counters.bad[BadInput.BAD_SIGNATURE] == 2
    finally:
        link.close()


def test_encoder_packs_mavlink2() -> None:
    enc = FrameEncoder(1, 1)
    a, b = enc.pack(hb()), enc.pack(hb())
    assert a[0] == mavlink.PROTOCOL_MARKER_V2 and a[4] == 0 and b[4] == 1


def _signed(msg: mavlink.MAVLink_message, key: bytes, ts: int) -> bytes:
    m = mavlink.MAVLink(None, 1, 191)
    m.signing.secret_key = key
    m.signing.sign_outgoing = True
    m.signing.timestamp = ts
    return bytes(msg.pack(m))


def _summary(result: tuple[list[mavlink.MAVLink_message], list[BadInput]]) -> tuple[list, list[BadInput]]:
    msgs, bad = result
    return [(m.get_type(), m.get_srcSystem(), m.get_seq(), m.to_dict()) for m in msgs], bad


@pytest.mark.parametrize("key", [None, KEY])
def test_fast_parse_agrees_with_pymavlinks_robust_parser(key: bytes | None) -> None:
    """The whole-frame fast path gives exactly what pymavlink's byte-wise robust parser gives,
    over datagrams of good frames (v1, v2, signed), garbage, mutations and truncations."""
    rnd = random.Random(5)
    sp = mavlink.MAVLink_set_attitude_target_message(1234, 1, 1, 128, [1.0, 0, 0, 0], 0.1, -0.2, 0.3, 0.5)
    v1 = mavlink.MAVLink(None, 3, 4)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    pieces = [
        frame(hb()),
        frame(sp),
        bytes(hb().pack(v1, force_mavlink1=True)),
        _signed(hb(), KEY, 10**12),
        _signed(sp, bytes(32), 10**12),
        b"garbage!",
        b"\xfd\x09\x02",  # a v2 header with an unknown incompat flag
    ]
    fast, robust = FrameParser(key), FrameParser(key)
    ts = 10**12
    for _ in range(1500):
        parts = []
        for _ in range(rnd.randrange(1, 5)):
            ts += 1
            p = rnd.choice([*pieces, _signed(sp, KEY, ts)])
            if rnd.random() < 0.2:
                b = bytearray(p)
                b[rnd.randrange(len(b))] = rnd.randrange(256)
                p = bytes(b)
            parts.append(p)
        data = b"".join(parts)
        if rnd.random() < 0.2:
            data = data[: rnd.randrange(len(data) + 1)]
        assert _summary(fast.parse_datagram(data)) == _summary(robust._parse_robust(data)), data


def _every_message_the_sitl_sends() -> list[mavlink.MAVLink_message]:
    from sitl import telemetry as tm
    from sitl.modes import FlightMode

    f = tm.TelemetryFrame(
        t_us=12_345_678,
        armed=True,
        mode=FlightMode.OFFBOARD,
        system_status=4,
        landed_state=2,
        q_wxyz=(0.9, 0.1, -0.2, 0.3),
        euler_rad=(0.1, -0.2, 3.0),
        rate_frd_rad_s=(0.01, 0.0, -0.5),
        p_local_ned_m=(1.0, -2.0, -3.0),
        v_ned_m_s=(0.0, 0.5, 0.0),
        lat_deg=47.397742,
        lon_deg=8.545594,
        alt_amsl_m=491.0,
        home_lat_deg=47.3977,
        home_lon_deg=8.5455,
        home_alt_amsl_m=488.0,
        gps=tm.GpsFix(47.397742, 8.545594, 491.0, (0.0, 0.5, 0.0)),
        accel_frd_m_s2=(0.0, 0.0, -9.81),
        gyro_frd_rad_s=(0.0, 0.0, 0.0),
        baro_alt_amsl_m=491.0,
        range_m=None,
    )
    msgs = [b(f) for b in tm.BUILDERS.values()]
    msgs += [tm.statustext(6, "x" * 60), tm.statustext(4, "")]
    msgs += [
        mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0),  # an all-zero payload keeps one byte
        mavlink.MAVLink_command_ack_message(400, 0, 0, 0, 1, 191),
        mavlink.MAVLink_named_value_int_message(1000, b"LAND_AUTH", 1),
        mavlink.MAVLink_encapsulated_data_message(7, bytes(range(253))),
        mavlink.MAVLink_param_value_message(b"MPC_THR_HOVER", 0.5, 9, 40, 3),
        mavlink.MAVLink_camera_information_message(  # message id 259: the 24-bit id's high bytes
            1000,
            list(b"deckland".ljust(32, b"\0")),
            list(b"sitl".ljust(32, b"\0")),
            1,
            4.0,
            6.4,
            4.8,
            640,
            480,
            0,
            0,
            0,
            b"",
            0,
            0,
        ),
    ]
    return msgs


def test_encoder_frames_byte_for_byte_as_pymavlink() -> None:
    """Each source's frames are pymavlink's, with that source's own sequence numbers (wrap
    included), unsigned and signed."""
    msgs = _every_message_the_sitl_sends()
    for sysid, compid in ((1, 1), (2, 1), (1, 100)):
        enc = FrameEncoder(sysid, compid)
        ref = mavlink.MAVLink(None, sysid, compid)
        for k in range(300):
            msg = msgs[k % len(msgs)]
            got = enc.pack(msg)
            want = bytes(msg.pack(ref))
            ref.seq = (ref.seq + 1) % 256
            assert got == want, (msg.get_type(), k)
    enc = FrameEncoder(1, 1, KEY, 10**12)
    ref = mavlink.MAVLink(None, 1, 1)
    ref.signing.secret_key, ref.signing.sign_outgoing, ref.signing.timestamp = KEY, True, 10**12
    for msg in msgs:
        want = bytes(msg.pack(ref))
        ref.seq += 1
        assert enc.pack(msg) == want
