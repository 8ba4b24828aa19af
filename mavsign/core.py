"""MAVLink 2 message signing, checked in the right order (pure).

A signed MAVLink 2 frame ends with a 13-byte block: ``link_id`` (1 byte), a 48-bit timestamp
(little endian, 10 us units since 2015-01-01 00:00:00 UTC) and the first 6 bytes of
SHA-256(secret_key + frame without those 6 bytes).  A receiver keeps, per stream
``(link_id, sysid, compid)``, the last timestamp it accepted and refuses one that does not
increase (a replay); a stream it has not seen yet is accepted only if its timestamp is at most
one minute behind the receiver's own timestamp (the MAVLink signing specification).

pymavlink 2.4.50's ``MAVLink.check_signature`` records a frame's timestamp *before* it checks
the signature, so one frame with a wrong key and a far-future timestamp locks the rightful
sender out of its own stream; and a receiver whose own timestamp starts at 0 accepts any old
frame as a new stream.  :func:`check` does it in the safe order: the signature first, then the
timestamp, and only a frame that passes both changes the state.  The receiver's own timestamp
``local_ts`` starts from the clock (and from what a previous run persisted, mavsign.guard).
"""

from __future__ import annotations

import enum
import hashlib
import hmac

#: Signing timestamps count 10 us units since 2015-01-01 00:00:00 UTC.
EPOCH_UNIX_S = 1_420_070_400
TICKS_PER_S = 100_000
#: A new stream may be at most one minute behind our timestamp (MAVLink signing spec).
NEW_STREAM_WINDOW_TICKS = 60 * TICKS_PER_S
#: link_id (1) + timestamp (6) + signature (6).
SIGNATURE_BLOCK_LEN = 13

StreamKey = tuple[int, int, int]  # (link_id, sysid, compid)


class Verdict(enum.Enum):
    ACCEPTED = "accepted"
    BAD_SIGNATURE = "bad_signature"  # wrong key, altered frame, or too short to carry a signature
    REPLAYED = "replayed"  # timestamp not newer than the stream's last accepted one
    STALE = "stale"  # a new stream more than a minute behind our timestamp


def timestamp_at(unix_s: float) -> int:
    """The signing timestamp of a Unix time (0 before 2015)."""
    return max(0, int((unix_s - EPOCH_UNIX_S) * TICKS_PER_S))


def key_id(key: bytes) -> str:
    """A public name for a key (the first 16 hex digits of its SHA-256), to file its state under."""
    return hashlib.sha256(b"mavsign key id\0" + key).hexdigest()[:16]


def signature_fields(frame: bytes | bytearray) -> tuple[int, int]:
    """(link_id, timestamp) of a signed frame."""
    block = frame[-SIGNATURE_BLOCK_LEN:]
    return block[0], int.from_bytes(block[1:7], "little")


def signature_ok(key: bytes, frame: bytes | bytearray) -> bool:
    """The frame's 6 signature bytes are SHA-256(key + frame[:-6])[:6] (constant-time compare)."""
    if len(frame) <= SIGNATURE_BLOCK_LEN:
        return False
    h = hashlib.sha256(key)
    h.update(memoryview(frame)[:-6])
    return hmac.compare_digest(h.digest()[:6], bytes(frame[-6:]))


def verdict(
    key: bytes,
    frame: bytes | bytearray,
    src_system: int,
    src_component: int,
    last_ts: int | None,
    local_ts: int,
) -> tuple[Verdict, StreamKey, int]:
    """The verdict on one signed frame (whole, signature block included), and its stream and
    timestamp.

    ``last_ts``: the last timestamp accepted on the frame's stream (None: a new stream; look it
    up with :func:`stream_of`); ``local_ts``: our own timestamp (the clock, or more).  Only an
    ACCEPTED frame may be recorded (``streams[stream] = ts``, ``local_ts = max(local_ts, ts)``).
    """
    block = frame[-SIGNATURE_BLOCK_LEN:]
    stream = (block[0], src_system, src_component)
    ts = int.from_bytes(block[1:7], "little")
    if not signature_ok(key, frame):
        return Verdict.BAD_SIGNATURE, stream, ts
    if last_ts is not None:
        if ts <= last_ts:
            return Verdict.REPLAYED, stream, ts
    elif ts + NEW_STREAM_WINDOW_TICKS < local_ts:
        return Verdict.STALE, stream, ts
    return Verdict.ACCEPTED, stream, ts


def stream_of(frame: bytes | bytearray, src_system: int, src_component: int) -> StreamKey:
    """The stream ``(link_id, sysid, compid)`` a signed frame belongs to."""
    return frame[-SIGNATURE_BLOCK_LEN], src_system, src_component
