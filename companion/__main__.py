"""``python -m companion``: the companion daemon, and ``python -m companion replay``.

python -m companion --connect udpin:127.0.0.1:14540 [--platform URL] [--mission FILE] [--log FILE.tlog] [--diag FILE.csv]
python -m companion --bringup [--mission FILE]   # first flight: take off, hold in OFFBOARD, land back
python -m companion replay RUN_DIR/flight.tlog [--mission FILE]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

# numpy's BLAS (OpenBLAS) serial, set before numpy loads (this module imports nothing heavy at its
# top): the companion's matrices are 3x3 and never use a BLAS thread, and starting OpenBLAS's
# thread pool costs ~40 ms of CPU per start (docs/RESULTS.md, "Speed"). A value set by the caller
# is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    from missionfile import MissionFileError

    try:
        if argv and argv[0] == "replay":
            return _replay(argv[1:])
        return _daemon(argv)
    except MissionFileError as exc:
        print(f"companion: {exc}", file=sys.stderr)
        return 2


def _mission(path: str | None):
    from missionfile import load

    return load(path) if path else None


def _with_companion_key(mission, key: str, value: str):
    from missionfile import Mission

    doc = dict(mission.doc) if mission else {}
    doc["companion"] = {**doc.get("companion", {}), key: value}
    return Mission(source=mission.source if mission else "<command line>", doc=doc)


def _daemon(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m companion", description="Land on the moving platform.")
    ap.add_argument("--connect", default="udpin:127.0.0.1:14540", help="pymavlink connection string")
    ap.add_argument(
        "--platform",
        help="the platform's own pymavlink connection (e.g. udpin:127.0.0.1:14541); default: it is on --connect",
    )
    ap.add_argument("--mission", help="mission TOML file (its [companion] tables)")
    ap.add_argument("--log", type=Path, help="write every message sent and received to this tlog")
    ap.add_argument("--diag", type=Path, help="write the flight core's diagnostics to this CSV")
    ap.add_argument(
        "--controller", choices=("paper", "paper-literal", "baseline"), help="override [companion] controller"
    )
    ap.add_argument(
        "--bringup",
        action="store_true",
        help="bring-up flight ([companion] mode = 'bringup'): take off, hold in OFFBOARD, land back; no platform",
    )
    ap.add_argument("--signing-key-file", help="sign the link with the key in this file (64 hex digits)")
    ap.add_argument("--signing-state-file", help="keep the signing stream table here between runs")
    args = ap.parse_args(argv)
    import cv2

    # OpenCV serial: decoding and detection run between ticks, beside the SITL's step, and
    # OpenCV's worker pool cost more CPU than it saved on 640x480 frames (docs/RESULTS.md, "Speed").
    cv2.setNumThreads(1)
    from dataclasses import replace

    from companion.core import load_companion_config
    from companion.daemon import Daemon, DaemonOptions
    from mavsign import SigningStateError, load_key_file

    mission = _mission(args.mission)
    if args.controller:
        mission = _with_companion_key(mission, "controller", args.controller)
    if args.bringup:
        mission = _with_companion_key(mission, "mode", "bringup")
    cfg = load_companion_config(mission)
    try:
        link = cfg.link
        if args.signing_key_file:
            link = replace(link, signing_key_hex=load_key_file(args.signing_key_file).hex())
        if args.signing_state_file:
            link = replace(link, signing_state_file=args.signing_state_file)
        cfg = replace(cfg, link=link)
        daemon = Daemon(
            cfg,
            DaemonOptions(connect=args.connect, platform=args.platform, tlog=args.log, diag_csv=args.diag),
        )
    except SigningStateError as exc:
        print(f"companion: {exc}", file=sys.stderr)
        return 2
    return daemon.run()


def _replay(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m companion replay", description="Re-fly a recorded flight.")
    ap.add_argument("tlog", type=Path)
    ap.add_argument(
        "--mission", help="mission TOML for the replayed companion (default: the run's mission.toml)"
    )
    args = ap.parse_args(argv)
    from companion.replay import replay

    mission_path = args.mission
    if mission_path is None and (args.tlog.parent / "mission.toml").exists():
        mission_path = str(args.tlog.parent / "mission.toml")
    result = replay(args.tlog, _mission(mission_path))
    print(result.describe())
    return 0 if result.identical or args.mission else 1


if __name__ == "__main__":
    sys.exit(main())
