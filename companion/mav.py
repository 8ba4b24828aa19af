"""The companion's one adapter to pymavlink's internals (issue 13: "pymavlink behind one adapter").

The rest of the companion uses pymavlink's public surface only: the generated dialect
(``pymavlink.dialects.v20.common``: message classes, constants, ``MAVLink(...).decode`` and
``msg.pack``), ``mavutil.mavlink_connection``, ``recv_match`` and the mode helpers. What the
companion needs beyond that (connection attributes, the parser's fields, the send counters, the
wording of an error) is done here and nowhere else, and tests/companion/test_mav_contract.py pins
what each of these internals must do in the installed pymavlink (the version range pinned in
pyproject.toml is the tested one):

- :func:`connect` / :func:`speak_mavlink2`: a connection that frames MAVLink 2 from its first byte
  (mavutil starts in MAVLink 1 and swaps its ``mav`` object when it first hears a v2 frame, which
  would drop a signing setup attached to it).
- :func:`pack_all`: pack messages with the bookkeeping ``MAVLink.send`` does (sequence number,
  counters), so that a tick's messages can leave in one write.
- :func:`udp_socket`, :func:`udp_server`, :func:`add_udp_client`, :func:`send_only_to`,
  :func:`stream_fd`: the UDP connection's socket and its set of reply addresses.
- :func:`parser_idle`, :func:`reset_parser`, :func:`decode_frames`: the parser's state, its reset
  (pymavlink has no public one), and decoding pre-cut MAVLink 2 frames with the counters and the
  BAD_DATA reasons of ``parse_buffer``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

__all__ = [
    "add_udp_client",
    "connect",
    "decode_frames",
    "incompat_flags_error",
    "is_udp",
    "pack_all",
    "parser_idle",
    "reset_parser",
    "send_only_to",
    "speak_mavlink2",
    "stream_fd",
    "udp_server",
    "udp_socket",
]

_V2 = mavlink.PROTOCOL_MARKER_V2
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_HEADER_AND_CRC = mavlink.HEADER_LEN_V2 + 2


def connect(url: str, *, source_system: int, source_component: int) -> Any:
    """``mavutil.mavlink_connection`` (common dialect, reconnecting) speaking MAVLink 2 at once."""
    conn = mavutil.mavlink_connection(
        url,
        source_system=source_system,
        source_component=source_component,
        dialect="common",
        autoreconnect=True,
    )
    speak_mavlink2(conn)
    return conn


def speak_mavlink2(conn: Any) -> None:
    """Make a pymavlink connection frame MAVLink 2 from its first byte.

    mavutil starts in MAVLink 1 unless told otherwise and switches when it first hears a v2
    frame (``first_byte``, ``WIRE_PROTOCOL_VERSION``); the project speaks MAVLink 2 only (and
    signing needs it), so switch now, and tell mavutil it need not look again.
    """
    if getattr(conn, "WIRE_PROTOCOL_VERSION", "2.0") != "2.0" or not isinstance(conn.mav, mavlink.MAVLink):
        conn.mav = mavlink.MAVLink(conn, srcSystem=conn.source_system, srcComponent=conn.source_component)
        conn.mav.robust_parsing = conn.robust_parsing
        conn.WIRE_PROTOCOL_VERSION = "2.0"
        conn.first_byte = False


def pack_all(mav: mavlink.MAVLink, msgs: Iterable[Any]) -> list[bytes]:
    """Each message packed as ``mav.send`` would send it (its sequence number, signature), with
    ``send``'s bookkeeping (sequence, packet and byte counters), but not written."""
    bufs = []
    for m in msgs:
        buf = m.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        bufs.append(buf)
    return bufs


# ---- connections


def is_udp(conn: Any) -> bool:
    """A mavutil UDP connection (``udpin:``, ``udpout:``): datagrams with their senders' addresses."""
    return isinstance(conn, mavutil.mavudp)


def udp_socket(conn: Any) -> Any:
    """The UDP connection's socket."""
    return conn.port


def udp_server(conn: Any) -> bool:
    """True for ``udpin:`` (replies go to every address heard), False for ``udpout:``."""
    return bool(conn.udp_server)


def stream_fd(conn: Any) -> Any:
    """What ``select`` waits on for a stream connection (TCP, serial, file)."""
    return conn.fd


def add_udp_client(conn: Any, addr: tuple[str, int]) -> None:
    """As mavutil's own ``recv`` on ``udpin``: replies go to ``addr`` too."""
    conn.clients.add(addr)


def send_only_to(conn: Any, addr: tuple[str, int]) -> None:
    """On ``udpin``: from now on mavutil's ``write`` sends to ``addr`` alone."""
    conn.clients = {addr}
    conn.clients_last_alive = {addr: 0.0}


# ---- the parser


def parser_idle(mav: mavlink.MAVLink) -> bool:
    """A robust parser with an empty buffer and no callback: frames can be decoded one by one."""
    return not mav.buf_len() and mav.callback is None and bool(mav.robust_parsing)


def reset_parser(mav: mavlink.MAVLink) -> None:
    """Empty pymavlink's parse buffer (it has no public reset): the state of a fresh parser."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


def incompat_flags_error(frame: bytes | bytearray) -> str:
    """The BAD_DATA reason pymavlink's parser gives a v2 frame with unknown incompat flags."""
    return f"invalid incompat_flags 0x{frame[2]:x} 0x{_V2:x} {_HEADER_AND_CRC}"


def decode_frames(mav: mavlink.MAVLink, frames: Sequence[bytearray], n_bytes: int) -> list[Any]:
    """Decode whole MAVLink 2 frames (cut from one datagram of ``n_bytes``) as ``parse_buffer``
    would: pymavlink's ``decode`` (header, CRC with CRC_EXTRA, signature, payload) for each, a
    failure becoming BAD_DATA with pymavlink's reason, and the parser's receive counters kept."""
    mav.total_bytes_received += n_bytes
    out = []
    for frame in frames:
        try:
            if frame[2] & ~_SIGNED:  # pymavlink's check and message, before it decodes
                raise mavlink.MAVError(incompat_flags_error(frame))
            m = mav.decode(frame)
        except mavlink.MAVError as reason:
            m = mavlink.MAVLink_bad_data(frame, reason.message)
            mav.total_receive_errors += 1
        mav.total_packets_received += 1
        out.append(m)
    return out
