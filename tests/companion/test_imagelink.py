"""Image-stream reassembly: whole frames or nothing, under loss, duplication, reordering,
truncation, oversized frames and garbage; never a crash.

Streams are built by the SITL camera's own framing (``sitl.imagestream.frame_messages``),
packed and parsed by pymavlink, so the header sequence numbers are the real ones.
"""

import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from companion.imagelink import Drop, ImageReassembler, jpeg_problem
from sitl.imagestream import encode_jpeg, frame_messages

pytestmark = pytest.mark.timeout(120)


def _frames(n=6):
    rng = np.random.default_rng(11)
    out = []
    for i in range(n):
        img = (rng.random((60 + 20 * i, 80 + 10 * i)) * 255).astype(np.uint8)
        out.append(encode_jpeg(img, 50 + 5 * i, i, 1000 * i))
    return out


FRAMES = _frames()


def stream(frames=FRAMES, first_seq=0):
    """Datagrams of the frames as the camera sends them (own source, consecutive seq numbers)."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=100)
    out = []
    for i, jpeg in enumerate(frames):
        for m in frame_messages(jpeg, 64, 48, 60, 33_000 * (first_seq + i), first_seq + i):
            out.append(m.pack(mav))
            mav.seq = (mav.seq + 1) % 256
    return out


def feed(datagrams, reasm=None):
    reasm = reasm or ImageReassembler(max_frame_bytes=200_000)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    out = []
    for d in datagrams:
        try:
            msgs = parser.parse_buffer(d) or []
        except mavlink.MAVError:
            continue  # the link layer's business: the daemon drops unparsable datagrams
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                continue
            f = reasm.on_message(m)
            if f is not None:
                out.append(f)
    return out, reasm


def test_clean_stream_gives_every_frame_byte_for_byte():
    got, r = feed(stream())
    assert [f.data for f in got] == FRAMES
    assert [f.seq for f in got] == list(range(len(FRAMES)))
    assert [f.exposure_t_s for f in got] == pytest.approx([0.033 * i for i in range(len(FRAMES))])
    assert r.stats.frames_ok == len(FRAMES) and r.stats.frames_dropped == 0


def test_a_lost_chunk_drops_the_frame_as_incomplete():
    d = stream()
    per_frame = [2 + -(-len(f) // 253) for f in FRAMES]
    del d[per_frame[0] + 5]  # a chunk of frame 1
    got, r = feed(d)
    assert [f.seq for f in got] == [0, 2, 3, 4, 5]
    assert r.stats.drops[Drop.INCOMPLETE.value] == 1


def test_duplicates_are_ignored_and_conflicting_ones_corrupt_the_frame():
    d = stream(FRAMES[:2])
    got, r = feed(d[:5] + d[3:5] + d[5:])  # chunks 1 and 2 of frame 0 repeated verbatim
    assert [f.data for f in got] == FRAMES[:2]
    assert r.stats.chunks_duplicate == 2 and r.stats.frames_dropped == 0
    r2 = ImageReassembler()
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=100)
    msgs = frame_messages(FRAMES[0], 64, 48, 60, 0, 0)
    parser = mavlink.MAVLink(None)
    parsed = []
    for m in msgs:
        parsed += parser.parse_buffer(m.pack(mav))
        mav.seq += 1
    bad = mavlink.MAVLink_encapsulated_data_message(0, bytes(253))
    bad_parsed = parser.parse_buffer(bad.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=100)))[0]
    bad_parsed._header.seq = parsed[2].get_seq()  # same slot, same link sequence, other bytes
    for m in [*parsed[:3], bad_parsed, *parsed[3:]]:
        assert r2.on_message(m) is None
    assert r2.stats.drops[Drop.CORRUPT.value] == 1


def test_untimed_frames_and_bad_handshakes_are_refused():
    r = ImageReassembler(max_frame_bytes=5000)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=100)
    parser = mavlink.MAVLink(None)

    def send(m):
        out = parser.parse_buffer(m.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        return r.on_message(out[0])

    msgs = frame_messages(FRAMES[0], 64, 48, 60, 0, 0)
    for m in msgs[1:]:  # no CAMERA_TRIGGER
        assert send(m) is None
    assert r.stats.drops[Drop.UNTIMED.value] == 1
    hs = mavlink.MAVLink_data_transmission_handshake_message
    send(mavlink.MAVLink_camera_trigger_message(0, 1))
    send(hs(0, 10_000, 64, 48, 40, 253, 60))  # announced above max_frame_bytes
    send(mavlink.MAVLink_camera_trigger_message(0, 2))
    send(hs(0, 100, 64, 48, 3, 253, 60))  # 100 bytes cannot need 3 packets
    send(mavlink.MAVLink_camera_trigger_message(0, 3))
    send(hs(1, 100, 64, 48, 1, 253, 60))  # BMP, not JPEG
    assert r.stats.drops[Drop.TOO_LARGE.value] == 1 and r.stats.drops[Drop.BAD_HANDSHAKE.value] == 2
    send(hs(0, 0, 0, 0, 0, 253, 0))  # a request/ack: not a frame, not counted
    assert r.stats.frames_dropped == 4


def test_other_sources_are_not_images():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    d = []
    for m in frame_messages(FRAMES[0], 64, 48, 60, 0, 0):
        d.append(m.pack(mav))
        mav.seq += 1
    got, r = feed(d)
    assert got == [] and r.stats.chunks == 0


def test_jpeg_checks():
    assert jpeg_problem(FRAMES[0], 0) is None
    assert jpeg_problem(FRAMES[0], 1) is Drop.CORRUPT  # frame number is not the trigger's
    flipped = bytearray(FRAMES[0])
    flipped[len(flipped) // 2] ^= 0x10
    assert jpeg_problem(bytes(flipped), 0) is Drop.CORRUPT  # CRC
    assert jpeg_problem(FRAMES[0][:-1], 0) is Drop.CORRUPT  # no EOI
    assert jpeg_problem(b"", 0) is Drop.CORRUPT


@settings(max_examples=80, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1))
def test_fuzz_whole_frames_or_nothing(seed):
    """Random loss, duplication, reordering, truncation, garbage: every frame handed on is
    byte-identical to the one sent with that number and exposure; nothing raises."""
    rnd = random.Random(seed)
    d = stream()
    ops = []
    for x in d:
        u = rnd.random()
        if u < 0.02:
            continue  # loss
        ops.append(x)
        if u < 0.04:
            ops.append(x)  # duplicate
        elif u < 0.05:
            ops.append(bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 300))))  # garbage datagram
        elif u < 0.06:
            junk = mavlink.MAVLink_encapsulated_data_message(
                rnd.randrange(70), bytes(rnd.randrange(256) for _ in range(253))
            )
            jm = mavlink.MAVLink(None, srcSystem=1, srcComponent=100)
            jm.seq = rnd.randrange(256)
            ops.append(junk.pack(jm))  # a well-formed but bogus chunk from the camera's own address
        elif u < 0.07:
            ops.append(x[: rnd.randrange(1, len(x))])  # truncated datagram
    for _ in range(rnd.randrange(4)):  # local reordering
        i = rnd.randrange(len(ops) - 3)
        j = i + rnd.randrange(1, 3)
        ops[i], ops[j] = ops[j], ops[i]
    if rnd.random() < 0.3:
        ops = ops[: rnd.randrange(len(ops))]  # the stream stops mid-frame
    got, r = feed(ops)
    for f in got:
        assert f.data == FRAMES[f.seq]
        assert f.exposure_t_s == pytest.approx(0.033 * f.seq)
    assert len({f.seq for f in got}) == len(got)
    assert r.stats.frames_ok == len(got)
    assert r.stats.frames_ok + r.stats.frames_dropped <= len(FRAMES) + r.stats.chunks_garbage + 1
