"""Reassembly of camera frames sent with the MAVLink image transmission protocol.

A frame on the wire is CAMERA_TRIGGER (exposure time, frame number), then a
DATA_TRANSMISSION_HANDSHAKE (type, size, width, height, packets, payload, quality), then
``packets`` ENCAPSULATED_DATA chunks (``seqnr`` 0..packets-1, ``payload`` bytes each, the
last one zero-padded). :class:`ImageReassembler` turns that stream back into whole JPEG files
and nothing else: loss, duplicates, reordering, truncated or oversized frames and garbage are
tolerated, and a frame that is not provably whole is dropped and counted, never handed on.

What makes a frame whole:

- every chunk 0..packets-1 arrived while this frame was current (a new handshake ends the
  current frame; an unfinished one is dropped as INCOMPLETE);
- with ``check_link_seq`` (default), each chunk's MAVLink sequence number is the handshake's
  plus 1 + seqnr (the camera sends a frame back to back from its own source, so a chunk of an
  older frame, reordered past the next handshake, cannot be mistaken for one of this frame);
- a chunk repeated with different bytes makes the frame CORRUPT (identical repeats are just
  duplicates);
- the file starts with SOI and ends with EOI, and, when it carries the SITL camera's ``DLK1``
  COM segment, its CRC-32 matches and its frame number is the trigger's.

A frame without a preceding CAMERA_TRIGGER has no exposure time and is dropped as UNTIMED.
"""

from __future__ import annotations

import enum
import struct
import zlib
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

JPEG = mavlink.MAVLINK_DATA_STREAM_IMG_JPEG
MAX_PAYLOAD = 253
COM_TAG = b"DLK1"
_COM_BODY = struct.Struct("<4sIQI")  # tag, frame seq, exposure time_usec, crc32 of the rest


class Drop(enum.Enum):
    """Why a frame was not handed on."""

    INCOMPLETE = "incomplete"  # chunks missing when the next frame began (loss, truncation)
    CORRUPT = "corrupt"  # conflicting chunk, bad JPEG framing, CRC or frame-number mismatch
    BAD_HANDSHAKE = "bad_handshake"  # unusable description (type, size vs packets, zero size...)
    TOO_LARGE = "too_large"  # announced size above max_frame_bytes
    UNTIMED = "untimed"  # no CAMERA_TRIGGER before its handshake


@dataclass(frozen=True, slots=True)
class JpegFrame:
    """A whole JPEG file and when it was exposed (autopilot clock)."""

    seq: int
    exposure_t_s: float
    width_px: int
    height_px: int
    quality: int
    data: bytes


@dataclass(slots=True)
class LinkStats:
    """Counters of the reassembly (for the logs)."""

    frames_ok: int = 0
    frames_dropped: int = 0
    drops: dict[str, int] = field(default_factory=lambda: {d.value: 0 for d in Drop})
    frames_missing: int = 0  # frame numbers skipped by the camera (dropped at the source)
    chunks: int = 0
    chunks_duplicate: int = 0
    chunks_garbage: int = 0  # no current frame, seqnr out of range, wrong link sequence
    triggers: int = 0

    def drop(self, why: Drop) -> None:
        self.frames_dropped += 1
        self.drops[why.value] += 1


@dataclass(slots=True)
class _Partial:
    link_seq: int
    packets: int
    payload: int
    size: int
    width_px: int
    height_px: int
    quality: int
    trigger_seq: int
    exposure_t_s: float
    chunks: list[bytes | None]
    got: int = 0


def handshake_problem(msg, max_frame_bytes: int) -> Drop | None:
    """Why a frame handshake cannot describe a JPEG frame we accept (None if it can)."""
    if msg.type != JPEG:
        return Drop.BAD_HANDSHAKE
    if not (0 < msg.payload <= MAX_PAYLOAD) or msg.packets <= 0 or msg.width <= 0 or msg.height <= 0:
        return Drop.BAD_HANDSHAKE
    if not ((msg.packets - 1) * msg.payload < msg.size <= msg.packets * msg.payload):
        return Drop.BAD_HANDSHAKE
    if msg.size > max_frame_bytes:
        return Drop.TOO_LARGE
    return None


def jpeg_problem(data: bytes, trigger_seq: int) -> Drop | None:
    """Check a reassembled file: SOI/EOI framing and, if present, the DLK1 CRC and frame number."""
    if len(data) < 4 or data[:2] != b"\xff\xd8" or data[-2:] != b"\xff\xd9":
        return Drop.CORRUPT
    if data[2:4] == b"\xff\xfe" and len(data) >= 6:
        seg_len = struct.unpack_from(">H", data, 4)[0]
        if seg_len == _COM_BODY.size + 2 and data[6:10] == COM_TAG and len(data) >= 4 + seg_len:
            _, seq, _, crc = _COM_BODY.unpack_from(data, 6)
            if zlib.crc32(memoryview(data)[4 + seg_len :]) != crc or seq != (trigger_seq & 0xFFFFFFFF):
                return Drop.CORRUPT
    return None


class ImageReassembler:
    """Stateful protocol decoder: feed every message, get whole frames back (see module doc)."""

    def __init__(
        self,
        max_frame_bytes: int = 1_000_000,
        camera_system_id: int = 1,
        camera_component_id: int = mavlink.MAV_COMP_ID_CAMERA,
        check_link_seq: bool = True,
    ) -> None:
        self.max_frame_bytes = max_frame_bytes
        self.source = (camera_system_id, camera_component_id)
        self.check_link_seq = check_link_seq
        self.stats = LinkStats()
        self._trigger: tuple[int, float] | None = None
        self._last_trigger_seq: int | None = None
        self._current: _Partial | None = None

    def on_message(self, msg) -> JpegFrame | None:
        """Take one message (any type, any source); return a frame when one is complete."""
        kind = msg.get_type()
        if kind not in ("ENCAPSULATED_DATA", "DATA_TRANSMISSION_HANDSHAKE", "CAMERA_TRIGGER"):
            return None
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self.source:
            return None
        if kind == "ENCAPSULATED_DATA":
            return self._chunk(msg)
        if kind == "DATA_TRANSMISSION_HANDSHAKE":
            self._handshake(msg)
            return None
        self._on_trigger(msg)
        return None

    # ------------------------------------------------------------------ pieces
    def _on_trigger(self, msg) -> None:
        self.stats.triggers += 1
        seq = int(msg.seq)
        if self._last_trigger_seq is not None and seq > self._last_trigger_seq + 1:
            self.stats.frames_missing += seq - self._last_trigger_seq - 1
        self._last_trigger_seq = seq
        self._trigger = (seq, msg.time_usec * 1e-6)

    def _handshake(self, msg) -> None:
        if msg.size == 0 and msg.packets == 0:
            return  # a request or an acknowledgement, not a frame
        if self._current is not None:
            self.stats.drop(Drop.INCOMPLETE)
            self._current = None
        trigger, self._trigger = self._trigger, None
        problem = handshake_problem(msg, self.max_frame_bytes)
        if problem is None and trigger is None:
            problem = Drop.UNTIMED
        if problem is not None or trigger is None:
            self.stats.drop(problem or Drop.UNTIMED)
            return
        self._current = _Partial(
            link_seq=msg.get_seq(),
            packets=int(msg.packets),
            payload=int(msg.payload),
            size=int(msg.size),
            width_px=int(msg.width),
            height_px=int(msg.height),
            quality=int(msg.jpg_quality),
            trigger_seq=trigger[0],
            exposure_t_s=trigger[1],
            chunks=[None] * int(msg.packets),
        )

    def _chunk(self, msg) -> JpegFrame | None:
        self.stats.chunks += 1
        cur = self._current
        i = msg.seqnr
        if cur is None or not (0 <= i < cur.packets):
            self.stats.chunks_garbage += 1
            return None
        if self.check_link_seq and msg.get_seq() != (cur.link_seq + 1 + i) & 0xFF:
            self.stats.chunks_garbage += 1
            return None
        data = bytes(msg.data[: cur.payload])
        old = cur.chunks[i]
        if old is not None:
            if old == data:
                self.stats.chunks_duplicate += 1
                return None
            self.stats.drop(Drop.CORRUPT)
            self._current = None
            return None
        cur.chunks[i] = data
        cur.got += 1
        if cur.got < cur.packets:
            return None
        self._current = None
        whole = b"".join(cur.chunks)[: cur.size]  # type: ignore[arg-type]
        problem = jpeg_problem(whole, cur.trigger_seq)
        if problem is not None:
            self.stats.drop(problem)
            return None
        self.stats.frames_ok += 1
        return JpegFrame(cur.trigger_seq, cur.exposure_t_s, cur.width_px, cur.height_px, cur.quality, whole)
