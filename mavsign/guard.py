"""The shell around :mod:`mavsign.core`: one signing state per key, its file, and pymavlink.

:class:`SigningGuard` owns the key, the receiver state (one stream table for every link and
parser it is attached to), the clock, and optionally a state file where the table and the own
timestamp persist between runs, so that a frame captured in an earlier run is refused as a
replay.  :meth:`SigningGuard.attach` puts it into a pymavlink ``MAVLink`` object: the key goes
where pymavlink expects it (so outgoing frames are signed by pymavlink's own framing) and the
object's ``check_signature`` method, which pymavlink's ``decode`` calls for every signed frame
when a key is set, is replaced by the guard's (pymavlink's own records the timestamp before it
checks the signature: see mavsign.core).  tests/mavsign/test_guard.py pins that contract of
pymavlink.  Unsigned frames are refused (no ``allow_unsigned_callback``).

State file (JSON, written atomically): ``{"format": "mavsign-state/1", "keys": {KEY_ID:
{"local_ts": N, "streams": [[link_id, sysid, compid, ts], ...]}}}``; the key itself is never
written, only :func:`mavsign.core.key_id`.  Several keys may share a file; each save rewrites
only its own key's entry (give each process its own file: saves are not locked).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mavsign.core import StreamKey, Verdict, key_id, stream_of, timestamp_at, verdict

FORMAT = "mavsign-state/1"


class SigningStateError(ValueError):
    """A signing state file that cannot be used (named, with what to do)."""


def load_key_file(path: str | Path) -> bytes:
    """A 32-byte key from a file holding 64 hex digits (whitespace around them ignored)."""
    p = Path(path)
    try:
        text = p.read_text().strip()
    except OSError as exc:
        raise SigningStateError(f"{p}: cannot read the signing key file ({exc.strerror})") from None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != 32:
        raise SigningStateError(f"{p}: a signing key file must hold 64 hex digits (a 32-byte MAVLink 2 key)")
    return key


def write_key_file(path: str | Path, key: bytes) -> None:
    """Write ``key`` as 64 hex digits, readable by the owner only."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")


def _read_states(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {}
    try:
        doc = json.loads(path.read_text())
        if doc.get("format") != FORMAT or not isinstance(doc.get("keys"), dict):
            raise ValueError(f"not a {FORMAT} document")
        return doc["keys"]
    except (OSError, ValueError, AttributeError) as exc:
        raise SigningStateError(
            f"{path}: unreadable signing state ({exc}); delete the file to start afresh "
            "(frames of earlier runs younger than a minute would then be accepted once)"
        ) from None


def _state_from(entry: dict[str, Any] | None) -> tuple[int, dict[StreamKey, int]]:
    if not entry:
        return 0, {}
    streams = {(int(a), int(b), int(c)): int(ts) for a, b, c, ts in entry.get("streams", [])}
    return int(entry.get("local_ts", 0)), streams


class SigningGuard:
    """Signing for one key: the receiver state, its persistence and pymavlink's hooks."""

    def __init__(
        self,
        key: bytes,
        *,
        state_file: str | Path | None = None,
        unix_time: Callable[[], float] = time.time,
        monotonic: Callable[[], float] = time.monotonic,
        save_period_s: float = 1.0,
    ) -> None:
        if len(key) != 32:
            raise ValueError("a MAVLink 2 signing key has 32 bytes")
        self.key = key
        self.key_id = key_id(key)
        self._unix_time = unix_time
        self._monotonic = monotonic
        self._save_period_s = save_period_s
        self._path = Path(state_file) if state_file else None
        local_ts, streams = 0, dict[StreamKey, int]()
        if self._path is not None:
            local_ts, streams = _state_from(_read_states(self._path).get(self.key_id))
        #: our own timestamp: never behind the clock, the persisted one, or an accepted frame
        self.local_ts = max(local_ts, self.now_ts())
        #: the last accepted timestamp of every stream (link_id, sysid, compid), all links
        self.streams: dict[StreamKey, int] = streams
        self.counts: dict[Verdict, int] = {v: 0 for v in Verdict}
        self._saved_at = monotonic()

    def now_ts(self) -> int:
        return timestamp_at(self._unix_time())

    def local_ts_now(self) -> int:
        """Our own timestamp now: the clock, or more if we have accepted or persisted more."""
        now = self.now_ts()
        if now > self.local_ts:
            self.local_ts = now
        return self.local_ts

    def first_outgoing_timestamp(self) -> int:
        """Where our own signed frames start: after everything we have seen or sent before."""
        return max(self.now_ts(), self.local_ts + 1)

    # ------------------------------------------------------------------ pymavlink
    def attach(self, mav: Any, *, sign_outgoing: bool, link_id: int = 0) -> None:
        """Make pymavlink ``mav`` verify with this guard (and sign outgoing frames if asked)."""
        mav.signing.secret_key = self.key
        mav.signing.allow_unsigned_callback = None
        mav.signing.sign_outgoing = sign_outgoing
        mav.signing.link_id = link_id
        if sign_outgoing:
            mav.signing.timestamp = max(int(mav.signing.timestamp), self.first_outgoing_timestamp())

        def check_signature(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
            ok = self.verify(msgbuf, src_system, src_component)
            if sign_outgoing and self.local_ts > mav.signing.timestamp:
                # our frames follow the clock and never fall behind what we accepted (the spec;
                # pymavlink only adds one per frame sent, which lags the clock more and more)
                mav.signing.timestamp = self.local_ts
            return ok

        mav.check_signature = check_signature

    def verify(self, frame: bytes | bytearray, src_system: int, src_component: int) -> bool:
        """Check a whole signed frame; True if accepted (only then is its timestamp recorded)."""
        self.local_ts_now()
        stream = stream_of(frame, src_system, src_component)
        v, stream, ts = verdict(
            self.key, frame, src_system, src_component, self.streams.get(stream), self.local_ts
        )
        self.counts[v] += 1
        if v is not Verdict.ACCEPTED:
            return False
        self.streams[stream] = ts
        if ts > self.local_ts:
            self.local_ts = ts
        if self._path is not None and self._monotonic() - self._saved_at >= self._save_period_s:
            self.save()
        return True

    # ------------------------------------------------------------------ persistence
    def save(self) -> None:
        """Write the state file now (no-op without one)."""
        self._saved_at = self._monotonic()
        if self._path is None:
            return
        keys = _read_states(self._path)  # other keys' entries as they are now
        keys[self.key_id] = {
            "local_ts": max(self.local_ts, self.now_ts()),
            "streams": sorted([*k, ts] for k, ts in self.streams.items()),
        }
        tmp = self._path.with_name(self._path.name + ".tmp")
        tmp.write_text(json.dumps({"format": FORMAT, "keys": keys}, indent=1) + "\n")
        os.replace(tmp, self._path)

    def close(self) -> None:
        """Persist the state (call when the process ends)."""
        self.save()

    def counts_dict(self) -> dict[str, int]:
        return {v.value: n for v, n in self.counts.items()}
