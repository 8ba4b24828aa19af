"""The companion's signed link over real UDP (docs/SIGNING.md): a stranger's wrongly signed
far-future frame claiming to be the autopilot cannot make the companion drop the autopilot's
frames, replays are refused, and the table persists in the companion's own state file."""

from __future__ import annotations

import socket
import time
from dataclasses import replace
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from companion.core import load_companion_config
from companion.daemon import Daemon, DaemonOptions
from mavsign import Verdict, timestamp_at

KEY = bytes(range(1, 33))


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def sender(key: bytes, ts: int) -> mavlink.MAVLink:
    """A MAVLink encoder claiming to be the autopilot (1/1), signing with ``key`` from ``ts``."""
    mav = mavlink.MAVLink(None, 1, 1)
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, ts
    return mav


def attitude(mav: mavlink.MAVLink, t_ms: int) -> bytes:
    return bytes(mavlink.MAVLink_attitude_message(t_ms, 0, 0, 0, 0, 0, 0).pack(mav))


def received(daemon: Daemon, n: int, timeout_s: float = 2.0) -> list[int]:
    """time_boot_ms of the ATTITUDEs the companion's connection accepts (up to ``n``)."""
    out: list[int] = []
    end = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < end:
        m = daemon.conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.1)
        if m is not None:
            out.append(m.time_boot_ms)
    return out


def make_daemon(port: int, state_file: Path | None = None) -> Daemon:
    cfg = load_companion_config(None)
    link = replace(cfg.link, signing_key_hex=KEY.hex(), signing_state_file=str(state_file or ""))
    return Daemon(replace(cfg, link=link), DaemonOptions(connect=f"udpin:127.0.0.1:{port}"))


def test_a_stranger_cannot_make_the_companion_drop_the_autopilots_frames(tmp_path: Path) -> None:
    port = free_udp_port()
    state = tmp_path / "companion-signing.json"
    daemon = make_daemon(port, state)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    now = timestamp_at(time.time())
    autopilot, stranger = sender(KEY, now), sender(bytes(32), now + 10**12)
    try:
        sock.sendto(attitude(stranger, 1), ("127.0.0.1", port))  # wrong key, 4 months ahead
        time.sleep(0.05)
        frames = [attitude(autopilot, k) for k in range(10, 15)]
        for f in frames:
            sock.sendto(f, ("127.0.0.1", port))
        assert received(daemon, 5) == [10, 11, 12, 13, 14], "every autopilot frame accepted"
        sock.sendto(frames[2], ("127.0.0.1", port))  # a replay
        sock.sendto(attitude(autopilot, 15), ("127.0.0.1", port))
        assert received(daemon, 2, timeout_s=1.0) == [15]
        assert daemon.signing is not None
        assert daemon.signing.counts[Verdict.BAD_SIGNATURE] == 1
        assert daemon.signing.counts[Verdict.REPLAYED] == 1
    finally:
        daemon.close()
        sock.close()
    # the next run of the companion still knows the stream: the old frame is a replay there too
    daemon = make_daemon(port, state)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.sendto(frames[4], ("127.0.0.1", port))
        sock.sendto(attitude(autopilot, 16), ("127.0.0.1", port))
        assert received(daemon, 2, timeout_s=1.0) == [16]
        assert daemon.signing is not None and daemon.signing.counts[Verdict.REPLAYED] == 1
    finally:
        daemon.close()
        sock.close()
