"""The guard in pymavlink: the contract it relies on, one table across parsers, persistence."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavsign import SigningGuard, SigningStateError, Verdict, load_key_file, timestamp_at, write_key_file
from tests.mavsign.test_core import KEY, OTHER, signed

T0 = 1.8e9


class Clock:
    def __init__(self, t: float = T0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def parse(mav: mavlink.MAVLink, frame: bytes) -> str:
    """pymavlink's verdict on one frame: the message type, or BAD_DATA."""
    mav.robust_parsing = True
    msgs = mav.parse_buffer(frame) or []
    return msgs[0].get_type() if msgs else "nothing"


def test_pymavlink_decode_asks_check_signature_and_obeys_it() -> None:
    """The contract the guard relies on (pymavlink 2.4.50): with a key set, ``decode`` calls the
    object's ``check_signature(msgbuf, sysid, compid)`` for every signed frame, refuses the frame
    when it returns False, refuses unsigned frames without ``allow_unsigned_callback``, and leaves
    its own ``stream_timestamps`` alone when the method is replaced."""
    calls = []
    mav = mavlink.MAVLink(None)
    mav.signing.secret_key = KEY
    mav.check_signature = lambda buf, s, c: calls.append((bytes(buf), s, c)) or len(calls) == 1
    f1, f2 = signed(KEY, 100), signed(KEY, 101)
    assert parse(mav, f1) == "HEARTBEAT" and calls[0] == (f1, 1, 191)
    assert parse(mav, f2) == "BAD_DATA"
    unsigned = bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mavlink.MAVLink(None, 1, 191)))
    assert parse(mav, unsigned) == "BAD_DATA" and len(calls) == 2
    assert mav.signing.stream_timestamps == {}


def test_pymavlinks_own_check_is_the_flaw_the_guard_fixes() -> None:
    """Documented here so that a pymavlink that fixes it is noticed: its check records a wrong
    key's far-future timestamp, and the rightful sender is then refused."""
    mav = mavlink.MAVLink(None)
    mav.signing.secret_key = KEY
    assert parse(mav, signed(OTHER, 10**14)) == "BAD_DATA"
    assert parse(mav, signed(KEY, 10**13)) == "BAD_DATA"  # locked out by the stranger


def test_the_guard_refuses_strangers_replays_and_stale_streams_in_pymavlink() -> None:
    clock = Clock()
    guard = SigningGuard(KEY, unix_time=clock)
    now = timestamp_at(T0)
    offboard, gcs = mavlink.MAVLink(None), mavlink.MAVLink(None)
    guard.attach(offboard, sign_outgoing=False)
    guard.attach(gcs, sign_outgoing=False)
    assert parse(offboard, signed(OTHER, now + 10**12)) == "BAD_DATA"  # a stranger from the future
    good = signed(KEY, now)
    assert parse(offboard, good) == "HEARTBEAT", "the stranger locked nothing"
    assert parse(gcs, good) == "BAD_DATA", "one stream table across links: a replay on the other"
    assert parse(gcs, signed(KEY, now - 61 * 100_000, link_id=1)) == "BAD_DATA"  # older than a minute
    assert guard.counts == {
        Verdict.ACCEPTED: 1,
        Verdict.BAD_SIGNATURE: 1,
        Verdict.REPLAYED: 1,
        Verdict.STALE: 1,
    }


def test_outgoing_frames_start_after_everything_seen_and_follow_accepted_ones() -> None:
    clock = Clock()
    guard = SigningGuard(KEY, unix_time=clock)
    mav = mavlink.MAVLink(None, 1, 191)
    guard.attach(mav, sign_outgoing=True)
    start = mav.signing.timestamp
    assert start >= timestamp_at(T0)
    ahead = start + 10**6
    assert parse(mav, signed(KEY, ahead, sysid=1, compid=1)) == "HEARTBEAT"
    assert mav.signing.timestamp >= ahead  # never send behind what we accepted
    out = bytes(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3).pack(mav))
    assert out[2] & mavlink.MAVLINK_IFLAG_SIGNED and int.from_bytes(out[-12:-6], "little") >= ahead


def test_the_stream_table_persists_per_key_so_earlier_runs_frames_are_replays(tmp_path: Path) -> None:
    state = tmp_path / "signing-state.json"
    clock = Clock()
    captured = signed(KEY, timestamp_at(T0) + 5)
    run1 = SigningGuard(KEY, state_file=state, unix_time=clock)
    assert run1.verify(captured, 1, 191)
    other_key = SigningGuard(OTHER, state_file=state, unix_time=clock)
    run1.close()
    doc = json.loads(state.read_text())
    assert KEY.hex() not in state.read_text() and set(doc["keys"]) == {run1.key_id}
    clock.t += 10.0  # ten seconds later: inside the minute a new stream is allowed to lag
    run2 = SigningGuard(KEY, state_file=state, unix_time=clock)
    assert not run2.verify(captured, 1, 191) and run2.counts[Verdict.REPLAYED] == 1
    assert run2.verify(signed(KEY, timestamp_at(clock.t)), 1, 191)
    run2.close()
    other_key.close()  # a second key keeps its own entry beside the first
    assert set(json.loads(state.read_text())["keys"]) == {run1.key_id, other_key.key_id}
    fresh = SigningGuard(KEY, unix_time=clock)  # without the file only the minute rule is left
    assert fresh.verify(captured, 1, 191)


def test_a_broken_state_file_is_named_and_never_ignored(tmp_path: Path) -> None:
    state = tmp_path / "s.json"
    state.write_text("{not json")
    with pytest.raises(SigningStateError, match=r"s\.json"):
        SigningGuard(KEY, state_file=state)


def test_key_files(tmp_path: Path) -> None:
    path = tmp_path / "k"
    write_key_file(path, KEY)
    assert path.stat().st_mode & 0o777 == 0o600
    assert load_key_file(path) == KEY
    path.write_text("abc\n")
    with pytest.raises(SigningStateError, match="64 hex digits"):
        load_key_file(path)
    with pytest.raises(SigningStateError, match="missing"):
        load_key_file(tmp_path / "missing")


def test_outgoing_timestamps_follow_the_clock_not_only_the_frame_count() -> None:
    """pymavlink adds one tick (10 us) per frame sent, so a long-running sender falls behind the
    clock, and after a minute a receiver that has not heard it before refuses it as stale."""
    clock = Clock()
    guard = SigningGuard(KEY, unix_time=clock)
    mav = mavlink.MAVLink(None, 1, 191)
    guard.attach(mav, sign_outgoing=True)
    clock.t += 120.0
    parse(mav, signed(OTHER, 0))  # whatever arrives (even a stranger's frame) brings the clock in
    out = bytes(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3).pack(mav))
    ts = int.from_bytes(out[-12:-6], "little")
    assert ts >= timestamp_at(clock.t)
    newcomer = SigningGuard(KEY, unix_time=clock)  # a receiver that starts now accepts it
    assert newcomer.verify(out, 1, 191)
