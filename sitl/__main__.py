"""``python -m sitl [MISSION] [--lockstep] [--out DIR] [--seed N]``: run the SITL.

Boots on the ground, disarmed, in AUTO.LOITER (Hold), as PX4 does; binds UDP 14580 (sending to
14540, the offboard/API link) and 18570 (sending to 14550, the GCS link) unless the mission's
``[link]`` table says otherwise; ``--platform-port`` (``[link] platform_port``) sends the platform
system on a link of its own.  Ctrl-C or SIGTERM stop it cleanly (logs flushed, exit 0).
A lockstep client that stops answering ends it with exit code 3; a bad mission file with 2.
"""

from __future__ import annotations

import os

# numpy's BLAS (OpenBLAS) serial, set before numpy loads: the SITL's matrices are 3x3 and never
# use a BLAS thread, and starting OpenBLAS's thread pool costs ~40 ms of CPU per start
# (docs/RESULTS.md, "Speed"). A value set by the caller is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import logging
import signal
import sys
from dataclasses import replace
from pathlib import Path

from mavsign import SigningStateError, load_key_file
from missionfile import MissionFileError, load
from sitl.app import SitlApp
from sitl.autopilot_config import load_shell
from sitl.clock import LockstepTimeout
from sitl.imagestream import camera_participants

EXIT_OK = 0
EXIT_BAD_MISSION = 2
EXIT_LOCKSTEP_TIMEOUT = 3
EXIT_BIND_FAILED = 4


def default_mission() -> Path:
    return Path(__file__).resolve().parent.parent / "missions" / "paper.toml"


def _shell(mission, args: argparse.Namespace):
    """The mission's shell tables with the command line's link and duration overrides."""
    shell = load_shell(mission)
    overrides = {
        "offboard_port": args.offboard_port,
        "gcs_port": args.gcs_port,
        "offboard_bind_port": args.bind_offboard_port,
        "gcs_bind_port": args.bind_gcs_port,
        "platform_port": args.platform_port,
    }
    if args.signing_key_file:
        overrides["signing_key_hex"] = load_key_file(args.signing_key_file).hex()
    overrides["signing_state_file"] = args.signing_state_file
    link = replace(shell.link, **{k: v for k, v in overrides.items() if v is not None})
    sitl = replace(shell.sitl, duration_s=args.duration) if args.duration else shell.sitl
    return replace(shell, link=link, sitl=sitl)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m sitl", description="PX4-like SITL of a quadrotor and a moving platform"
    )
    parser.add_argument(
        "mission", nargs="?", default=None, help="mission TOML (default: missions/paper.toml)"
    )
    parser.add_argument(
        "--lockstep", action="store_true", help="advance only when the offboard client answers each tick"
    )
    parser.add_argument(
        "--out", default=None, help="run folder for truth.csv and events.jsonl (default: none)"
    )
    parser.add_argument("--seed", type=int, default=None, help="RNG seed (default: [mission] seed)")
    parser.add_argument("--no-camera", action="store_true", help="run without the camera (component 100)")
    parser.add_argument("-v", "--verbose", action="store_true", help="log mode changes and events")
    ports = parser.add_argument_group("link overrides (default: the mission's [link] table)")
    ports.add_argument("--offboard-port", type=int, help="send the offboard/API link here (PX4: 14540)")
    ports.add_argument("--gcs-port", type=int, help="send the GCS link here (PX4: 14550)")
    ports.add_argument("--bind-offboard-port", type=int, help="bind the offboard link here (PX4: 14580)")
    ports.add_argument("--bind-gcs-port", type=int, help="bind the GCS link here (PX4: 18570)")
    ports.add_argument(
        "--platform-port",
        type=int,
        help="send the platform system (2/1) here on a link of its own instead of the offboard link",
    )
    sign = parser.add_argument_group("MAVLink 2 signing (default: the mission's [link] table)")
    sign.add_argument("--signing-key-file", help="sign every link with the key in this file (64 hex digits)")
    sign.add_argument("--signing-state-file", help="keep the signing stream table here between runs")
    parser.add_argument("--duration", type=float, help="stop after this much sim time (s)")
    args = parser.parse_args(argv)
    import cv2

    # OpenCV serial: the camera renders on its own thread beside the physics already, and
    # OpenCV's worker pool on top of it spun ~0.3-0.75 CPU-s per paper flight for nothing
    # (docs/RESULTS.md, "Speed"). Same pixels either way (checked byte for byte by bench_mission).
    cv2.setNumThreads(1)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="sitl: %(message)s")

    path = Path(args.mission) if args.mission else default_mission()
    try:
        mission = load(path)
        app = SitlApp(
            mission, lockstep=args.lockstep, out_dir=args.out, seed=args.seed, shell=_shell(mission, args)
        )
        if not args.no_camera:
            for participant in camera_participants(mission, app.physics, seed=app.seed):
                app.add_participant(participant)
    except (MissionFileError, SigningStateError) as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return EXIT_BAD_MISSION
    except OSError as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return EXIT_BIND_FAILED

    def on_signal(signum: int, _frame: object) -> None:
        app.stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    code = EXIT_OK
    try:
        reason = app.run()
        logging.getLogger("sitl").info("stopped (%s) at t = %.2f s", reason, app.t_s)
    except LockstepTimeout as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        code = EXIT_LOCKSTEP_TIMEOUT
    finally:
        app.close()
    return code


if __name__ == "__main__":
    sys.exit(main())
