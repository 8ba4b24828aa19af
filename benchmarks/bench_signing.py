"""Cost of checking MAVLink 2 signatures the safe way (mavsign) next to pymavlink's own check.

``python benchmarks/bench_signing.py [--frames 20000] [--repeats 7]``

Decodes the same signed ATTITUDE frames (one stream, increasing timestamps) with pymavlink's
``MAVLink.decode`` three ways: unsigned frames without a key (the floor), signed frames with
pymavlink's own ``check_signature``, and signed frames with :class:`mavsign.SigningGuard`
attached.  Printed per frame: median and p99 over the repeats of the mean cost of a pass, and
the ratio of the guard to pymavlink's check.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

from benchstats import p99
from pymavlink.dialects.v20 import common as mavlink

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from mavsign import SigningGuard, timestamp_at

KEY = bytes(range(1, 33))


def frames(n: int, signed: bool) -> list[bytes]:
    mav = mavlink.MAVLink(None, 1, 1)
    if signed:
        mav.signing.secret_key, mav.signing.sign_outgoing = KEY, True
        mav.signing.timestamp = timestamp_at(time.time())
    out = []
    for i in range(n):
        out.append(bytes(mavlink.MAVLink_attitude_message(i, 0.01, 0.02, 0.03, 0.1, 0.2, 0.3).pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    return out


def per_frame_us(make_rx, data: list[bytes], repeats: int) -> list[float]:
    costs = []
    for _ in range(repeats):
        rx = make_rx()
        t0 = time.perf_counter()
        for f in data:
            rx.decode(bytearray(f))
        costs.append((time.perf_counter() - t0) / len(data) * 1e6)
    return costs


def plain():
    return mavlink.MAVLink(None)


def pymavlink_check():
    rx = mavlink.MAVLink(None)
    rx.signing.secret_key = KEY
    return rx


def guarded():
    rx = mavlink.MAVLink(None)
    SigningGuard(KEY).attach(rx, sign_outgoing=False)
    return rx


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    unsigned, signed = frames(args.frames, False), frames(args.frames, True)
    rows = {
        "unsigned, no key": per_frame_us(plain, unsigned, args.repeats),
        "signed, pymavlink check": per_frame_us(pymavlink_check, signed, args.repeats),
        "signed, mavsign guard": per_frame_us(guarded, signed, args.repeats),
    }
    for name, c in rows.items():
        print(f"{name:26s} median {statistics.median(c):6.2f} us/frame  p99 {p99(c):6.2f} us/frame")
    ratio = statistics.median(rows["signed, mavsign guard"]) / statistics.median(
        rows["signed, pymavlink check"]
    )
    print(f"guard / pymavlink check: {ratio:.2f}x")


if __name__ == "__main__":
    main()
