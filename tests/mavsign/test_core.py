"""The pure signing check: signature first, then the timestamp (docs/SIGNING.md).

Frames are made by pymavlink's own signing (an independent implementation of the format);
the reference signature is recomputed here from the MAVLink 2 specification."""

from __future__ import annotations

import hashlib

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavsign.core import (
    NEW_STREAM_WINDOW_TICKS,
    TICKS_PER_S,
    Verdict,
    key_id,
    signature_ok,
    stream_of,
    timestamp_at,
    verdict,
)

KEY = bytes(range(1, 33))
OTHER = bytes(32)
NOW = timestamp_at(1.8e9)


def signed(key: bytes, ts: int, sysid: int = 1, compid: int = 191, link_id: int = 0) -> bytes:
    mav = mavlink.MAVLink(None, sysid, compid)
    mav.signing.secret_key, mav.signing.sign_outgoing = key, True
    mav.signing.timestamp, mav.signing.link_id = ts, link_id
    return bytes(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3).pack(mav))


def test_the_signature_is_the_specifications_sha256() -> None:
    f = signed(KEY, NOW)
    assert f[-6:] == hashlib.sha256(KEY + f[:-6]).digest()[:6]
    assert signature_ok(KEY, f) and not signature_ok(OTHER, f)
    tampered = bytearray(f)
    tampered[12] ^= 1
    assert not signature_ok(KEY, tampered)
    assert not signature_ok(KEY, f[:10])


def test_timestamps_count_10_us_since_2015() -> None:
    assert timestamp_at(1_420_070_400.0) == 0 and timestamp_at(0.0) == 0
    assert timestamp_at(1_420_070_401.5) == int(1.5 * TICKS_PER_S)


def judge(frame: bytes, streams: dict, local_ts: int = NOW):
    stream = stream_of(frame, 1, 191)
    return verdict(KEY, frame, 1, 191, streams.get(stream), local_ts)


def test_a_wrong_key_is_refused_before_its_timestamp_is_looked_at() -> None:
    v, stream, ts = judge(signed(OTHER, NOW + 10**12), {})
    assert v is Verdict.BAD_SIGNATURE and stream == (0, 1, 191) and ts == NOW + 10**12


def test_a_stranger_with_a_future_timestamp_cannot_lock_a_stream() -> None:
    """Only ACCEPTED frames are recorded, so the stranger leaves nothing behind."""
    streams: dict = {}
    for frame in (signed(OTHER, NOW + 10**12), signed(KEY, NOW + 5)):
        v, stream, ts = judge(frame, streams)
        if v is Verdict.ACCEPTED:
            streams[stream] = ts
    assert streams == {(0, 1, 191): NOW + 5}


def test_replays_and_old_new_streams_are_refused() -> None:
    streams = {(0, 1, 191): NOW + 100}
    assert judge(signed(KEY, NOW + 100), streams)[0] is Verdict.REPLAYED
    assert judge(signed(KEY, NOW + 99), streams)[0] is Verdict.REPLAYED
    assert judge(signed(KEY, NOW + 101), streams)[0] is Verdict.ACCEPTED
    # a new stream (another link id) may be up to a minute behind our own timestamp
    assert judge(signed(KEY, NOW - NEW_STREAM_WINDOW_TICKS, link_id=3), streams)[0] is Verdict.ACCEPTED
    assert judge(signed(KEY, NOW - NEW_STREAM_WINDOW_TICKS - 1, link_id=3), streams)[0] is Verdict.STALE


@pytest.mark.parametrize("link_id", [0, 7, 255])
def test_streams_are_told_apart_by_link_system_and_component(link_id: int) -> None:
    f = signed(KEY, NOW, sysid=9, compid=4, link_id=link_id)
    assert stream_of(f, 9, 4) == (link_id, 9, 4)


def test_a_key_id_names_the_key_without_revealing_it() -> None:
    assert key_id(KEY) == key_id(bytes(KEY)) != key_id(OTHER)
    assert len(key_id(KEY)) == 16 and KEY.hex()[:16] not in key_id(KEY)
