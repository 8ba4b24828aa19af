"""The SITL's frame encoder builds, byte for byte, the frames pymavlink's own ``msg.pack(mav)``
builds: for every message of the common dialect, any field values, any source ids and sequence
numbers, signed or not (sitl/link.py ``frame_v2``, ``FrameEncoder``)."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from sitl.imagestream import EncapsulatedChunk
from sitl.link import FrameEncoder, FrameParser

_INT_RANGES = {
    "uint8_t": (0, 2**8 - 1),
    "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}
_MESSAGE_CLASSES = sorted(mavlink.mavlink_map.values(), key=lambda c: c.id)


def _scalar(ftype: str) -> st.SearchStrategy:
    if ftype == "float":
        return st.one_of(st.just(0.0), st.floats(width=32, allow_nan=False))
    if ftype == "double":
        return st.one_of(st.just(0.0), st.floats(allow_nan=False))
    lo, hi = _INT_RANGES[ftype]
    return st.one_of(st.just(0), st.integers(lo, hi))  # zeros: the trailing-zero truncation


def _field(ftype: str, length: int) -> st.SearchStrategy:
    if ftype == "char":
        return st.binary(max_size=max(1, length)) if length else st.binary(min_size=1, max_size=1)
    if length:
        return st.lists(_scalar(ftype), min_size=length, max_size=length)
    return _scalar(ftype)


@st.composite
def messages(draw: st.DrawFn) -> mavlink.MAVLink_message:
    cls = draw(st.sampled_from(_MESSAGE_CLASSES))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))  # pymavlink keeps them in wire order
    kwargs = {name: draw(_field(ftype, lengths[name])) for name, ftype in zip(cls.fieldnames, cls.fieldtypes)}
    return cls(**kwargs)


@st.composite
def image_chunks(draw: st.DrawFn) -> mavlink.MAVLink_message:
    data = draw(st.binary(max_size=253)).ljust(253, b"\0")
    return EncapsulatedChunk(draw(st.integers(0, 2**16 - 1)), data)


def _pymavlink_frames(msgs, sysid, compid, seq0, signing):
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq0
    if signing is not None:
        mav.signing.secret_key, mav.signing.link_id, mav.signing.timestamp = signing
        mav.signing.sign_outgoing = True
    out = []
    for m in msgs:
        out.append(bytes(m.pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    return out


@settings(max_examples=200, deadline=None)
@given(
    msgs=st.lists(st.one_of(messages(), image_chunks()), min_size=1, max_size=6),
    sysid=st.integers(0, 255),
    compid=st.integers(0, 255),
    seq0=st.integers(0, 255),
    signing=st.one_of(
        st.none(),
        st.tuples(st.binary(min_size=32, max_size=32), st.integers(0, 255), st.integers(0, 2**48 - 10)),
    ),
)
def test_frames_equal_pymavlinks_own_packing(msgs, sysid, compid, seq0, signing):
    enc = FrameEncoder(sysid, compid, *(signing[0], signing[2], signing[1]) if signing else ())
    enc.seq = seq0
    ours = [enc.pack(m) for m in msgs]
    assert ours == _pymavlink_frames(msgs, sysid, compid, seq0, signing)
    if signing is not None:
        assert enc.timestamp == signing[2] + len(msgs)  # one tick per signed frame, as pymavlink


def test_an_all_zero_payload_keeps_one_byte_and_parses_back():
    enc = FrameEncoder(1, 1)
    frame = enc.pack(mavlink.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0))
    assert frame[1] == 1  # payload length: MAVLink 2 keeps the first byte of an all-zero payload
    good, bad = FrameParser(None).parse_datagram(frame)
    assert bad == [] and good[0].get_type() == "HEARTBEAT" and good[0].mavlink_version == 0


def test_sequence_numbers_wrap_after_255():
    enc = FrameEncoder(1, 1)
    enc.seq = 255
    frames = [enc.pack(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)) for _ in range(2)]
    assert [f[4] for f in frames] == [255, 0]
