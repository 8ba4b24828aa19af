"""The companion's MAVLink connections: one peer per connection (a thin shell over mavutil).

:class:`PeerLink` wraps one pymavlink connection (any ``mavutil`` connection string):

- **Each datagram is parsed on its own** on UDP (UDP keeps message boundaries): a datagram that
  ends inside a frame leaves nothing behind in pymavlink's parser, so it cannot swallow the
  next datagram's frames (a stream connection, TCP or serial, keeps pymavlink's buffering:
  there a frame may legitimately span reads). A datagram of whole MAVLink 2 frames is cut
  into its frames here and each is decoded by pymavlink's ``decode``
  (:func:`parse_v2_datagram`: the same messages as ``parse_buffer``, for less CPU); any
  other goes through ``parse_buffer``.
- **One peer.** On UDP (``udpin:``, ``udpout:``) the peer's address is learnt from its first
  HEARTBEAT (the autopilot's 1/1; the platform's 2/1 on its own connection); from then on
  datagrams from any other address are dropped unread and counted, and on ``udpin`` everything
  sent goes to that address alone (pymavlink's ``udpin`` sends to every address it ever heard,
  which would make any sender a permanent recipient; ``udpout`` sends to its one destination).
  Before the peer is known, frames from anyone are taken and replies go where pymavlink would
  send them.

:class:`AnswerCache` (pure bookkeeping, no I/O) makes the answer to a control tick idempotent:
the lockstep SITL sends an ATTITUDE again when its answer is late or lost, and a lossy or
duplicating link can deliver one twice; the companion then answers the same ``time_boot_ms``
with the same messages, without running the flight core a second time.  A TIMESYNC request of
the autopilot is answered at once (:func:`timesync_answer`): over an impaired link the lockstep
SITL ends each tick with one, and its answer tells it that everything sent before was read.
"""

from __future__ import annotations

import contextlib
import select
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from companion import mav as mavadapter

_MAX_DATAGRAM = 65535


@dataclass(slots=True)
class PeerCounters:
    """What one connection dropped (mutable: owned by its link)."""

    datagrams: int = 0
    foreign_datagrams: int = 0  # from an address other than the peer's, once it was known
    truncated_datagrams: int = 0  # ended inside a frame: the partial frame was discarded
    bad_frames: int = 0  # failed pymavlink's checks (CRC, signature, ...)


class PeerLink:
    """A pymavlink connection that speaks to one peer (see the module docstring).

    ``peer``: the (sysid, compid) whose first HEARTBEAT fixes the peer's address.
    """

    def __init__(self, conn: Any, peer: tuple[int, int]) -> None:
        self.conn = conn
        self.peer = peer
        self.peer_address: tuple[str, int] | None = None
        self.counters = PeerCounters()
        # mavutil's UDP connections (udpin, udpout): datagrams, with their senders' addresses
        self._udp = mavadapter.is_udp(conn)
        self._udp_server = self._udp and mavadapter.udp_server(conn)
        self._sock: Any = mavadapter.udp_socket(conn) if self._udp else None

    def selectable(self) -> Any:
        """What ``select`` waits on for this connection."""
        return self._sock if self._udp else mavadapter.stream_fd(self.conn)

    def wait(self, timeout_s: float) -> bool:
        """True when something is ready to read within ``timeout_s``."""
        if self._udp:
            try:
                ready, _, _ = select.select([self._sock], [], [], max(0.0, timeout_s))
            except (InterruptedError, ValueError):
                return False
            return bool(ready)
        return bool(self.conn.select(timeout_s))

    def receive(self) -> list:
        """The frames of the next datagram (or read, on a stream), non-blocking; [] if none."""
        if not self._udp:
            data = self.conn.recv()
            if not data:
                return []
            return self._good(self.conn.mav.parse_buffer(data) or [])
        try:
            data, addr = self._sock.recvfrom(_MAX_DATAGRAM)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError:  # e.g. ICMP port unreachable reported on some platforms
            return []
        self.counters.datagrams += 1
        if self.peer_address is not None and addr != self.peer_address:
            self.counters.foreign_datagrams += 1
            return []
        msgs = self._parse_datagram(data)
        if self.peer_address is None:
            if self._udp_server:
                mavadapter.add_udp_client(self.conn, addr)  # replies go where mavutil would send them
            if any(
                m.get_type() == "HEARTBEAT" and (m.get_srcSystem(), m.get_srcComponent()) == self.peer
                for m in msgs
            ):
                self.lock_peer(addr)
        return msgs

    def lock_peer(self, addr: tuple[str, int]) -> None:
        """From now on, take datagrams from ``addr`` only and send to it alone."""
        self.peer_address = addr
        if self._udp_server:
            mavadapter.send_only_to(self.conn, addr)

    def _parse_datagram(self, data: bytes) -> list:
        mav = self.conn.mav
        msgs = parse_v2_datagram(mav, data)
        if msgs is not None:
            return self._good(msgs)
        msgs = mav.parse_buffer(data) or []
        if mav.buf_len() > 0:  # the datagram ended inside a frame: drop the partial frame
            self.counters.truncated_datagrams += 1
            mavadapter.reset_parser(mav)
        return self._good(msgs)

    def _good(self, msgs: Sequence) -> list:
        out = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.counters.bad_frames += 1
            else:
                out.append(m)
        return out

    def write(self, data: bytes) -> None:
        if self._udp_server and self.peer_address is not None:
            with contextlib.suppress(OSError):  # as mavutil's write: a send error is not fatal
                self._sock.sendto(data, self.peer_address)
            return
        self.conn.write(data)

    def close(self) -> None:
        self.conn.close()


_V2 = mavlink.PROTOCOL_MARKER_V2
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_SIGNATURE_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
_HEADER_AND_CRC = mavlink.HEADER_LEN_V2 + 2


def split_v2_frames(data: bytes) -> list[bytearray] | None:
    """The MAVLink 2 frames a datagram holds back to back, cut where their length fields say
    (header, payload length, CRC, and the signature block if the signed flag is set: the
    lengths pymavlink's parser cuts at); None unless the datagram is exactly such a run of
    whole frames (a byte other than the v2 marker where a frame starts, a v1 frame, a frame
    that does not end inside the datagram)."""
    frames = []
    i, n = 0, len(data)
    while i < n:
        if data[i] != _V2 or n - i < 3:
            return None
        end = i + _HEADER_AND_CRC + data[i + 1] + (_SIGNATURE_LEN if data[i + 2] & _SIGNED else 0)
        if end > n:
            return None
        frames.append(bytearray(data[i:end]))
        i = end
    return frames


def parse_v2_datagram(mav: mavlink.MAVLink, data: bytes) -> list | None:
    """What ``mav.parse_buffer(data)`` gives for a datagram of whole MAVLink 2 frames, for
    ~3/4 of its CPU; None (nothing done) for any other datagram, which pymavlink's parser then
    takes as it is.

    Each frame is decoded by pymavlink's own ``decode`` (header, CRC with CRC_EXTRA, the
    signature check, the payload), and what fails becomes BAD_DATA with pymavlink's reason,
    as its robust parser does; only the cutting of the datagram into frames is done here, once
    per datagram, instead of pymavlink's byte-buffer bookkeeping per frame (``parse_char``
    copies the buffer's tail, re-reads the header and re-checks its state for every frame:
    ~7 of its ~16 us per unsigned frame, docs/RESULTS.md "Speed"). tests/companion/test_link.py
    checks messages, BAD_DATA reasons, counters and the signing state against
    ``parse_buffer`` on random and damaged datagrams. Only for a robust parser with an empty
    buffer and no callback (the companion's UDP connections): otherwise None.
    """
    if not mavadapter.parser_idle(mav):
        return None
    frames = split_v2_frames(data)
    if frames is None:
        return None
    return mavadapter.decode_frames(mav, frames, len(data))


@dataclass(slots=True)
class AnswerCache:
    """The answers to the last ``depth`` control ticks, by the ATTITUDE's ``time_boot_ms``.

    :meth:`lookup` decides what a received ATTITUDE is: ``None`` for a new tick (newer than any
    answered: run the core, then :meth:`store` its answer); the cached messages for a repeat;
    for an older ATTITUDE never answered (overtaken on the link), the latest setpoint stamped
    with its time, the core not run (it never steps back in time).
    """

    depth: int = 64
    _answers: dict[int, list] = field(default_factory=dict)
    _latest_ms: int | None = None
    repeats: int = 0
    stale: int = 0

    def lookup(self, time_boot_ms: int) -> list | None:
        if self._latest_ms is None or time_boot_ms > self._latest_ms:
            return None
        cached = self._answers.get(time_boot_ms)
        if cached is not None:
            self.repeats += 1
            return list(cached)
        self.stale += 1
        last = self._answers.get(self._latest_ms, [])
        sp = next((m for m in reversed(last) if m.get_type() == "SET_ATTITUDE_TARGET"), None)
        if sp is None:
            return []
        return [
            mavlink.MAVLink_set_attitude_target_message(
                time_boot_ms,
                sp.target_system,
                sp.target_component,
                sp.type_mask,
                list(sp.q),
                sp.body_roll_rate,
                sp.body_pitch_rate,
                sp.body_yaw_rate,
                sp.thrust,
            )
        ]

    @property
    def latest_ms(self) -> int | None:
        """The newest ``time_boot_ms`` answered (None before the first)."""
        return self._latest_ms

    def store(self, time_boot_ms: int, msgs: list) -> None:
        self._answers[time_boot_ms] = list(msgs)
        self._latest_ms = time_boot_ms
        while len(self._answers) > self.depth:
            del self._answers[next(iter(self._answers))]


def timesync_answer(request: Any, latest_ms: int | None) -> Any:
    """The answer to a TIMESYNC request (``tc1 = 0``): ``ts1`` echoed, ``tc1`` our time in ns,
    which is autopilot time (the latest ATTITUDE answered; never 0, which reads as a request)."""
    return mavlink.MAVLink_timesync_message(max(1, (latest_ms or 0) * 1_000_000), request.ts1)


def handle_tick_once(core: Any, cache: AnswerCache, msg: Any) -> list:
    """``core.handle(msg)``, but a repeated or overtaken ATTITUDE of the autopilot (1/1) is
    answered from ``cache`` without running the core (the daemon and replay both use this, so
    a replayed tlog with repeats reproduces every setpoint); the autopilot's TIMESYNC request is
    answered (:func:`timesync_answer`), the core not run."""
    mtype = msg.get_type()
    if mtype == "TIMESYNC" and msg.tc1 == 0 and (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 1):
        core.ticked = False
        return [timesync_answer(msg, cache.latest_ms)]
    if mtype == "ATTITUDE" and (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 1):
        cached = cache.lookup(msg.time_boot_ms)
        if cached is not None:
            core.ticked = False  # nothing new to process in the background
            return cached
        outs = core.handle(msg)
        cache.store(msg.time_boot_ms, outs)
        return outs
    return core.handle(msg)
