"""Contract tests: what companion/mav.py relies on in the installed pymavlink.

companion/mav.py is the companion's only user of pymavlink internals (attributes of connections
and parsers, the send bookkeeping, the wording of a BAD_DATA reason). Each test here pins one of
them against pymavlink itself, on real framing and real UDP sockets on 127.0.0.1, so that a
pymavlink outside the tested range (pyproject.toml) fails here, by name, rather than in flight.
"""

from __future__ import annotations

import io
import re
import socket
import tomllib
from importlib.metadata import version
from pathlib import Path

import pytest
from packaging.specifiers import SpecifierSet
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from companion import mav

ROOT = Path(__file__).resolve().parents[2]


def _heartbeat() -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3)


def _udp_pair() -> tuple[socket.socket, int]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    return s, s.getsockname()[1]


def test_the_installed_pymavlink_is_in_the_pinned_range() -> None:
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    spec = next(d for d in deps if d.startswith("pymavlink"))
    assert version("pymavlink") in SpecifierSet(spec.removeprefix("pymavlink")), spec


def test_pack_all_does_the_bookkeeping_of_mavlink_send() -> None:
    sent = io.BytesIO()
    ref = mavlink.MAVLink(sent, srcSystem=1, srcComponent=191)
    ours = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    ref.seq = ours.seq = 254  # across the wrap
    msgs = [_heartbeat(), mavlink.MAVLink_attitude_message(10, 0.1, 0.2, 0.3, 0, 0, 0), _heartbeat()]
    for m in msgs:
        ref.send(m)
    bufs = mav.pack_all(ours, msgs)
    assert b"".join(bufs) == sent.getvalue()
    for name in ("seq", "total_packets_sent", "total_bytes_sent"):
        assert getattr(ours, name) == getattr(ref, name), name


@pytest.fixture
def pristine_mavutil(monkeypatch):
    """mavutil as a fresh process has it. Its auto-switch on the first MAVLink 2 byte is
    process-global: it sets ``os.environ["MAVLINK20"]`` and swaps the module's dialect to v2 for
    every later connection, so after any plain mavutil link has heard a v2 frame in this process
    (other tests), a fresh connection no longer starts as MAVLink 1."""
    from pymavlink.dialects.v10 import common as mavlink1

    monkeypatch.delenv("MAVLINK20", raising=False)
    monkeypatch.setattr(mavutil, "mavlink", mavlink1)
    monkeypatch.setattr(mavutil, "current_dialect", "common")


def test_pymavlinks_auto_switch_is_process_global(pristine_mavutil) -> None:
    import os

    plain = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=191)
    assert _first_heartbeat_swaps_the_parser(plain)
    assert os.environ.get("MAVLINK20") == "1" and mavutil.mavlink.WIRE_PROTOCOL_VERSION == "2.0"


def test_a_fresh_connection_frames_mavlink1_until_told_and_speak_mavlink2_switches_it(
    pristine_mavutil,
) -> None:
    rx, port = _udp_pair()
    try:
        plain = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=191)
        # what speak_mavlink2 overrides: a MAVLink 1 parser, to be looked at again on the first byte
        assert plain.first_byte and plain.WIRE_PROTOCOL_VERSION == "1.0"
        assert not isinstance(plain.mav, mavlink.MAVLink)
        conn = mav.connect(f"udpout:127.0.0.1:{port}", source_system=1, source_component=191)
        assert not conn.first_byte and conn.WIRE_PROTOCOL_VERSION == "2.0"
        conn.mav.send(_heartbeat())
        frame = rx.recv(300)
        assert frame[0] == mavlink.PROTOCOL_MARKER_V2 and (frame[5], frame[6]) == (1, 191)
        plain.close()
        conn.close()
    finally:
        rx.close()


def _first_heartbeat_swaps_the_parser(conn) -> bool:
    tx, _ = _udp_pair()
    try:
        parser = conn.mav
        sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        tx.sendto(bytes(_heartbeat().pack(sender)), mav.udp_socket(conn).getsockname())
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0)
        assert msg is not None
        return conn.mav is not parser
    finally:
        conn.close()
        tx.close()


def test_mavutil_swaps_its_parser_on_the_first_v2_frame_unless_speak_mavlink2_ran(pristine_mavutil) -> None:
    # the swap would drop a signing setup attached to the old parser object (docs/SIGNING.md)
    plain = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=191)
    assert _first_heartbeat_swaps_the_parser(plain)
    assert not _first_heartbeat_swaps_the_parser(
        mav.connect("udpin:127.0.0.1:0", source_system=1, source_component=191)
    )


def test_udpin_writes_to_its_client_set_which_send_only_to_narrows() -> None:
    conn = mav.connect("udpin:127.0.0.1:0", source_system=1, source_component=191)
    a, _ = _udp_pair()
    b, _ = _udp_pair()
    try:
        assert mav.is_udp(conn) and mav.udp_server(conn)
        addr = mav.udp_socket(conn).getsockname()
        sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        for s in (a, b):
            s.sendto(bytes(_heartbeat().pack(sender)), addr)
            assert conn.recv_match(blocking=True, timeout=2.0) is not None
        assert conn.clients == {a.getsockname(), b.getsockname()}  # mavutil's recv adds each sender
        mav.send_only_to(conn, a.getsockname())
        conn.write(b"x")
        assert a.recv(10) == b"x"
        b.settimeout(0.2)
        try:
            got_b = b.recv(10)
        except TimeoutError:
            got_b = None
        assert got_b is None
        mav.add_udp_client(conn, b.getsockname())
        conn.write(b"y")
        assert b.recv(10) == b"y"
    finally:
        for s in (a, b):
            s.close()
        conn.close()


def test_udpout_is_not_a_server_and_a_stream_has_an_fd() -> None:
    conn = mavutil.mavlink_connection("udpout:127.0.0.1:9", source_system=1)
    try:
        assert mav.is_udp(conn) and not mav.udp_server(conn)
    finally:
        conn.close()
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    tcp = mavutil.mavlink_connection(f"tcp:127.0.0.1:{srv.getsockname()[1]}", source_system=1)
    try:
        assert not mav.is_udp(tcp) and mav.stream_fd(tcp) == tcp.port.fileno()
    finally:
        tcp.close()
        srv.close()


def test_reset_parser_gives_the_fields_of_a_fresh_parser_and_parsing_goes_on() -> None:
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = bytes(_heartbeat().pack(sender))
    fresh = mavlink.MAVLink(None)
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    assert mav.parser_idle(p)
    assert not p.parse_buffer(frame[:7])
    assert p.buf_len() > 0 and not mav.parser_idle(p)
    mav.reset_parser(p)
    for name in ("buf", "buf_index", "expected_length", "have_prefix_error"):
        assert getattr(p, name) == getattr(fresh, name), name
    assert p.buf_len() == 0 and mav.parser_idle(p)
    assert [m.get_type() for m in p.parse_buffer(frame)] == ["HEARTBEAT"]


def test_parser_idle_needs_robust_parsing_and_no_callback() -> None:
    p = mavlink.MAVLink(None)
    assert not mav.parser_idle(p)  # robust_parsing is off by default
    p.robust_parsing = True
    p.set_callback(lambda m: None)
    assert not mav.parser_idle(p)


def _signed_off_v2(flags: int) -> bytearray:
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = bytearray(_heartbeat().pack(sender))
    frame[2] = flags
    return frame


def test_decode_frames_gives_parse_buffers_messages_reasons_and_counters() -> None:
    good = bytearray(_heartbeat().pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1)))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    bad_flags = _signed_off_v2(0x02)  # an incompat flag pymavlink does not know
    frames = [good, bad_crc, bad_flags]
    ref = mavlink.MAVLink(None)
    ref.robust_parsing = True
    expected = ref.parse_buffer(b"".join(frames))
    ours = mavlink.MAVLink(None)
    ours.robust_parsing = True
    got = mav.decode_frames(ours, frames, sum(len(f) for f in frames))
    assert (
        [m.get_type() for m in got]
        == [m.get_type() for m in expected]
        == ["HEARTBEAT", "BAD_DATA", "BAD_DATA"]
    )
    assert [getattr(m, "reason", None) for m in got] == [getattr(m, "reason", None) for m in expected]
    assert re.match(r"invalid incompat_flags 0x2 0xfd 12$", expected[2].reason)
    assert mav.incompat_flags_error(bad_flags) == expected[2].reason
    for name in ("total_bytes_received", "total_packets_received", "total_receive_errors"):
        assert getattr(ours, name) == getattr(ref, name), name
