"""UDP MAVLink 2 endpoints of the SITL, as PX4 SITL has them (thin imperative shell).

One :class:`UdpLink` per link (offboard/API, GCS): a UDP socket bound to the SITL's own
port that sends to a default remote from boot and, once a valid frame arrives, answers to the
address it came from.  Framing is pymavlink's (through sitl/mav.py, the SITL's one door to
pymavlink): one parser per link (robust mode), one encoder per source (sysid, compid) sharing
the socket, so that the autopilot (1/1), the camera (1/100) and the platform (2/1) each carry
their own sequence numbers.

Bad input never raises: garbage, bad CRC, truncated frames (a datagram that ends inside a
frame), unknown message ids and badly signed frames are dropped and counted in
:class:`LinkCounters`.  Each datagram is parsed on its own (UDP keeps message boundaries), so a
truncated frame cannot swallow the next datagram.
"""

from __future__ import annotations

import enum
import hashlib
import math
import socket
import struct
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from mavsign import SigningGuard, timestamp_at
from sitl.mav import BadInput as BadInput  # re-exported: the counters' keys
from sitl.mav import classify_bad, crc16_mcrf4xx, decode_frame, laid_out_payload, mavlink, reset_parser

_MAX_DATAGRAM = 65535
#: Frames sent together share a datagram up to this size (as PX4 does; fits an Ethernet MTU).
MAX_DATAGRAM_PAYLOAD = 1472
_IFLAG_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_SIG_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
_V2_OVERHEAD = mavlink.HEADER_LEN_V2 + 2  # header + CRC
_V1_OVERHEAD = mavlink.HEADER_LEN_V1 + 2


class LinkName(enum.Enum):
    """The SITL's two links (PX4: "onboard" rates on the API link, "normal" on the GCS link)."""

    OFFBOARD = "offboard"
    GCS = "gcs"
    PLATFORM = "platform"  # the platform system on its own port ([link] platform_port)


@dataclass(slots=True)
class LinkCounters:
    """Traffic and bad-input counts of one link (mutable: owned by its link)."""

    datagrams_in: int = 0
    frames_in: int = 0
    frames_out: int = 0
    bytes_out: int = 0
    send_errors: int = 0
    bad: dict[BadInput, int] = field(default_factory=lambda: {b: 0 for b in BadInput})

    def as_dict(self) -> dict[str, int]:
        out = {
            "datagrams_in": self.datagrams_in,
            "frames_in": self.frames_in,
            "frames_out": self.frames_out,
            "bytes_out": self.bytes_out,
            "send_errors": self.send_errors,
        }
        out.update({f"bad_{k.value}": v for k, v in self.bad.items()})
        return out


@dataclass(frozen=True, slots=True)
class Received:
    """A decoded frame and the link it came in on."""

    link: LinkName
    msg: mavlink.MAVLink_message


class FrameParser:
    """pymavlink's parser in robust mode, fed one datagram at a time.

    With signing (a key, or a :class:`mavsign.SigningGuard` shared with other parsers: one
    stream table across links), every frame must be signed; the guard checks the signature
    before it records the timestamp (docs/SIGNING.md).
    """

    def __init__(self, signing: bytes | SigningGuard | None = None) -> None:
        self._mav = mavlink.MAVLink(None)
        self._mav.robust_parsing = True
        if isinstance(signing, bytes):
            signing = SigningGuard(signing)
        if signing is not None:
            signing.attach(self._mav, sign_outgoing=False)

    def parse_datagram(self, data: bytes) -> tuple[list[mavlink.MAVLink_message], list[BadInput]]:
        """The frames of one datagram and the bad parts found in it.

        Fast path: whole, well-prefixed frames are cut at their length fields and handed to
        pymavlink's ``decode`` (CRC, signature, unpacking), which is what the robust parser
        does for them after its byte-wise buffering.  From the first byte that is not the
        start of a whole frame, the rest of the datagram goes through the robust parser, so
        garbage, truncation and bad flags are classified exactly as before.
        """
        good: list[mavlink.MAVLink_message] = []
        bad: list[BadInput] = []
        mav = self._mav
        i, n = 0, len(data)
        while i < n:
            marker = data[i]
            if marker == mavlink.PROTOCOL_MARKER_V2 and i + 3 <= n and not data[i + 2] & ~_IFLAG_SIGNED:
                end = i + _V2_OVERHEAD + data[i + 1] + (_SIG_LEN if data[i + 2] else 0)
            elif marker == mavlink.PROTOCOL_MARKER_V1 and i + 2 <= n:
                end = i + _V1_OVERHEAD + data[i + 1]
            else:
                break
            if end > n:
                break
            try:
                m = decode_frame(mav, data[i:end])  # a bad whole frame as the robust parser reports it
            except Exception:  # unexpected: let the robust parser have this frame and the rest
                break
            kind = classify_bad(m)
            if kind is None:
                good.append(m)
            else:
                bad.append(kind)
            i = end
        if i >= n:
            return good, bad
        rest_good, rest_bad = self._parse_robust(data[i:] if i else data)
        return good + rest_good, bad + rest_bad

    def _parse_robust(self, data: bytes) -> tuple[list[mavlink.MAVLink_message], list[BadInput]]:
        """pymavlink's robust byte-wise parser over ``data`` (then reset for the next datagram)."""
        good: list[mavlink.MAVLink_message] = []
        bad: list[BadInput] = []
        try:
            msgs = self._mav.parse_buffer(data) or []
        except Exception:  # pymavlink's robust mode should not raise; never let it crash us
            msgs = []
            bad.append(BadInput.UNDECODABLE)
        for m in msgs:
            kind = classify_bad(m)
            if kind is None:
                good.append(m)
            else:
                bad.append(kind)
        if self._mav.buf_len() > 0:
            bad.append(BadInput.TRUNCATED)
        self._reset()
        return good, bad

    def _reset(self) -> None:
        reset_parser(self._mav)


_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_SIGN_TAIL = struct.Struct("<BQ")


def frame_v2(
    payload: bytes,
    msgid: int,
    crc_extra: int,
    seq: int,
    sysid: int,
    compid: int,
    signing: tuple[bytes, int, int] | None = None,
) -> bytes:
    """One MAVLink 2 frame around an already laid-out ``payload``, byte for byte what pymavlink's
    ``MAVLink_message._pack`` builds (tests/sitl/test_frame_encoder.py checks it against
    pymavlink for every message the SITL sends): trailing zero bytes of the payload dropped
    (keeping one), the 10-byte header, CRC-16/MCRF4XX over header-after-magic + payload +
    CRC_EXTRA, then, if ``signing = (key, link_id, timestamp)``, the 13-byte signature block
    (link id, 48-bit timestamp, first 6 bytes of SHA-256(key + frame so far)).

    Why not pymavlink's own: it builds a header object, strips the zeros byte by byte in
    Python and goes through two CRC and three hash calls per frame; the SITL sends ~1,400
    frames per simulated second with the camera on, so this is a third of its send path.
    """
    body = payload.rstrip(b"\0") or payload[:1]
    flags = _IFLAG_SIGNED if signing is not None else 0
    frame = _HEADER_V2.pack(0xFD, len(body), flags, 0, seq, sysid, compid, msgid & 0xFFFF, msgid >> 16) + body
    frame += crc16_mcrf4xx(frame[1:] + bytes((crc_extra,))).to_bytes(2, "little")
    if signing is None:
        return frame
    key, link_id, timestamp = signing
    frame += _SIGN_TAIL.pack(link_id, timestamp)[:7]
    return frame + hashlib.sha256(key + frame).digest()[:6]


class FrameEncoder:
    """Packs messages from one source (sysid, compid) with its own sequence numbers.

    The payload is pymavlink's (:func:`laid_out_payload`), the frame around it is
    :func:`frame_v2`, equal byte for byte to pymavlink's ``msg.pack(mav)`` with the same
    sequence number and signing state (the tests compare them).
    """

    def __init__(
        self,
        sysid: int,
        compid: int,
        signing_key: bytes | None = None,
        signing_timestamp: int = 0,
        link_id: int = 0,
    ) -> None:
        self.sysid = sysid
        self.compid = compid
        self.seq = 0
        self._key = signing_key
        self._link_id = link_id
        #: the signing timestamp of the next frame (pymavlink adds one per signed frame)
        self.timestamp = signing_timestamp

    def advance_timestamp(self, ts: int) -> None:
        """Sign from ``ts`` on unless already past it: signing timestamps follow the clock
        (pymavlink only adds one per frame, which falls behind the clock, and a receiver refuses a
        new stream more than a minute behind its own time)."""
        if ts > self.timestamp:
            self.timestamp = ts

    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        """The MAVLink 2 frame of ``msg`` with this source's next sequence number."""
        signing = None
        if self._key is not None:
            signing = (self._key, self._link_id, self.timestamp)
            self.timestamp += 1
        frame = frame_v2(
            laid_out_payload(msg), msg.get_msgId(), msg.crc_extra, self.seq, self.sysid, self.compid, signing
        )
        self.seq = (self.seq + 1) % 256
        return frame


def signing_timestamp_now(unix_s: float) -> int:
    """MAVLink 2 signing timestamp (10 us units since 2015-01-01) for a Unix time."""
    return timestamp_at(unix_s)


#: Set in the signing link id of frames sent past the link impairment (:meth:`UdpLink.encoder`).
DIRECT_LINK_ID_BIT = 0x80

#: A link's peer that has been silent this long (wall seconds) may be replaced by another sender.
PEER_TIMEOUT_S = 3.0


class UdpLink:
    """A bound UDP socket speaking MAVLink 2 to one peer.

    The peer is the default remote until a valid frame arrives; then it is the address of the
    first sender, as PX4's UDP link keeps its first client.  Another sender takes over only once
    the peer has been silent for ``peer_timeout_s`` (a restarted client on a new port), so a
    stranger's datagram cannot divert the link's streams and answers from its rightful peer.
    """

    def __init__(
        self,
        name: LinkName,
        bind_addr: tuple[str, int],
        default_remote: tuple[str, int],
        *,
        signing_key: bytes | None = None,
        unix_time: Callable[[], float] = time.time,
        on_bad: Callable[[LinkName, BadInput], None] | None = None,
        monotonic: Callable[[], float] = time.monotonic,
        peer_timeout_s: float = PEER_TIMEOUT_S,
        signing: SigningGuard | None = None,
        link_id: int = 0,
    ) -> None:
        """``signing``: the guard shared by the SITL's links (one stream table); a bare
        ``signing_key`` gets a guard of its own.  ``link_id`` goes into our signatures."""
        self.name = name
        self.counters = LinkCounters()
        self.remote: tuple[str, int] = default_remote
        self.heard_from: tuple[str, int] | None = None
        self._monotonic = monotonic
        self._peer_timeout_s = peer_timeout_s
        self._peer_heard_at = -math.inf
        if signing is None and signing_key is not None:
            signing = SigningGuard(signing_key, unix_time=unix_time)
        self.signing = signing
        self._signing_key = signing.key if signing is not None else None
        self._signing_ts = signing.first_outgoing_timestamp() if signing is not None else 0
        self._link_id = link_id
        self._encoders: dict[tuple[int, int, bool], FrameEncoder] = {}
        self._parser = FrameParser(signing)
        self._on_bad = on_bad
        #: Where packed datagrams go instead of the socket (the SITL's link impairment,
        #: sitl/netem.py): ``egress(data, final)``, ``final`` marking the last datagram of one
        #: :meth:`send_groups` call.  The egress hands them back to :meth:`transmit` later.
        self.egress: Callable[[bytes, bool], None] | None = None
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self._sock.bind(bind_addr)
        except OSError as exc:
            self._sock.close()
            raise OSError(
                f"{name.value} link: cannot bind UDP {bind_addr[0]}:{bind_addr[1]} ({exc.strerror}); "
                "is another SITL or PX4 running? Set [link] offboard_bind_port / gcs_bind_port"
            ) from None
        self._sock.setblocking(False)

    @property
    def local_address(self) -> tuple[str, int]:
        return self._sock.getsockname()

    def fileno(self) -> int:
        return self._sock.fileno()

    def encoder(self, sysid: int, compid: int, *, direct: bool = False) -> FrameEncoder:
        """The framing state of one source. ``direct`` frames (those sent past :attr:`egress`) are
        signed as a stream of their own, link id :data:`DIRECT_LINK_ID_BIT` set: a lockstep resend
        overtakes the datagrams the impairment still holds, and in their stream its newer timestamp
        would make a signing peer refuse every one of them (a stall that fed itself: each refused
        tick was resent, newer again)."""
        key = (sysid, compid, direct)
        enc = self._encoders.get(key)
        if enc is None:
            link_id = self._link_id | DIRECT_LINK_ID_BIT if direct else self._link_id
            enc = FrameEncoder(sysid, compid, self._signing_key, self._signing_ts, link_id)
            self._encoders[key] = enc
        return enc

    def send(self, msgs: Iterable[mavlink.MAVLink_message], sysid: int = 1, compid: int = 1) -> None:
        """Pack ``msgs`` from (sysid, compid) and send them in order.

        Consecutive frames share a datagram up to :data:`MAX_DATAGRAM_PAYLOAD` bytes (PX4
        batches the same way; pymavlink and MAVSDK parse several frames per datagram).
        """
        self.send_groups(((msgs, sysid, compid),))

    def send_groups(
        self, groups: Iterable[tuple[Iterable[mavlink.MAVLink_message], int, int]], *, direct: bool = False
    ) -> None:
        """Like :meth:`send` for several sources at once: ``(msgs, sysid, compid)`` in order.

        ``direct``: straight to the socket, past :attr:`egress` (the lockstep resend).
        """
        batch = bytearray()
        frames = 0
        now_ts = self.signing.local_ts_now() if self.signing is not None else 0
        for msgs, sysid, compid in groups:
            enc = self.encoder(sysid, compid, direct=direct)
            if now_ts:
                enc.advance_timestamp(now_ts)
            for msg in msgs:
                buf = enc.pack(msg)
                if batch and len(batch) + len(buf) > MAX_DATAGRAM_PAYLOAD:
                    self._sendto(batch, frames, False, direct)
                    batch = bytearray()
                    frames = 0
                batch += buf
                frames += 1
        if batch:
            self._sendto(batch, frames, True, direct)

    def _sendto(self, data: bytes | bytearray, frames: int, final: bool, direct: bool) -> None:
        self.counters.frames_out += frames
        if self.egress is not None and not direct:
            self.egress(bytes(data), final)
        else:
            self.transmit(data)

    def transmit(self, data: bytes | bytearray) -> None:
        """One datagram to the current remote, now."""
        try:
            self._sock.sendto(data, self.remote)
        except OSError:
            self.counters.send_errors += 1
            return
        self.counters.bytes_out += len(data)

    def receive(self, max_datagrams: int = 256) -> list[Received]:
        """Every frame waiting on the socket (non-blocking), in arrival order."""
        out: list[Received] = []
        for _ in range(max_datagrams):
            got = self.recv_datagram()
            if got is None:
                break
            out.extend(self.accept(*got))
        return out

    def recv_datagram(self) -> tuple[bytes, tuple[str, int]] | None:
        """The next datagram waiting on the socket and its sender (non-blocking), or None."""
        while True:
            try:
                return self._sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError:  # e.g. ICMP port unreachable reported on some platforms
                self.counters.send_errors += 1

    def accept(self, data: bytes, addr: tuple[str, int]) -> list[Received]:
        """Parse one received datagram (on its own) into frames; count the bad parts."""
        self.counters.datagrams_in += 1
        good, bad = self._parser.parse_datagram(data)
        for kind in bad:
            self.counters.bad[kind] += 1
            if self._on_bad is not None:
                self._on_bad(self.name, kind)
        if good:
            now = self._monotonic()
            if addr == self.heard_from or now - self._peer_heard_at > self._peer_timeout_s:
                self.remote = addr
                self.heard_from = addr
                self._peer_heard_at = now
        self.counters.frames_in += len(good)
        return [Received(self.name, m) for m in good]

    def close(self) -> None:
        self._sock.close()
