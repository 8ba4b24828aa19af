"""Acceptance: `python -m missions run` signs both processes' links with a fresh per-run key by
default, and the signed mission lands (docs/SIGNING.md)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from mavsign import load_key_file
from mavsign.core import signature_ok

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]


def test_a_signed_mission_lands_and_every_frame_was_signed(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "missions", "run", "paper", "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=360,
    )  # fmt: skip
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    assert summary.get("outcome") == "LANDED", proc.stderr[-3000:]
    key_file = out / "signing.key"
    assert key_file.stat().st_mode & 0o777 == 0o600 and len(load_key_file(key_file)) == 32
    stop = json.loads((out / "events.jsonl").read_text().splitlines()[-1])
    assert stop["kind"] == "STOP"
    assert stop["signing"]["accepted"] > 2000, stop["signing"]  # every setpoint, checked
    assert stop["signing"]["bad_signature"] == stop["signing"]["replayed"] == stop["signing"]["stale"] == 0
    log = mavutil.mavlink_connection(str(out / "flight.tlog"), dialect="common")
    key = load_key_file(key_file)
    sources: dict[tuple[int, int], set[bool]] = {}
    while (m := log.recv_msg()) is not None:
        if m.get_type() != "BAD_DATA":
            buf = m.get_msgbuf()
            ok = bool(m.get_header().incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED) and signature_ok(key, buf)
            sources.setdefault((m.get_srcSystem(), m.get_srcComponent()), set()).add(ok)
    log.close()
    assert {(1, 1), (1, 191), (2, 1)} <= set(sources)
    assert all(ok == {True} for ok in sources.values()), sources  # signed with the run's key
