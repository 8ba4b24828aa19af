"""``python -m missions``: fly a mission, redraw its figures, compare controllers.

python -m missions run [MISSION] [--out DIR] [--seed N] [--realtime] [--controller NAME] [--unsigned]
python -m missions report RUN_DIR
python -m missions compare MISSION [--seeds N] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from missionfile import MissionFileError

PACKAGE_DIR = Path(__file__).resolve().parent
DEFAULT_MISSION = PACKAGE_DIR / "paper.toml"


def _resolve_mission(name: str | None) -> Path:
    """A mission by path, or by name of a file in missions/ (``paper``, ``line-5ms``...)."""
    if name is None:
        return DEFAULT_MISSION
    p = Path(name)
    if p.exists():
        return p
    for candidate in (PACKAGE_DIR / name, PACKAGE_DIR / f"{name}.toml"):
        if candidate.exists():
            return candidate
    known = ", ".join(sorted(f.stem for f in PACKAGE_DIR.glob("*.toml")))
    raise MissionFileError(str(p), "", f"mission file not found (bundled missions: {known})")


def _default_out(mission: Path, seed: int | None, controller: str | None = None) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    tag = f"-{controller}" if controller else ""
    tag += f"-s{seed}" if seed is not None else ""
    return Path("runs") / f"{mission.stem}{tag}-{stamp}"


def cmd_run(args: argparse.Namespace) -> int:
    from missions.report import draw_figures
    from missions.runner import RunOptions, run
    from missions.score import score_run

    mission = _resolve_mission(args.mission)
    out = Path(args.out) if args.out else _default_out(mission, args.seed, args.controller)
    print(
        f"[missions] flying {mission} -> {out} ({'real time' if args.realtime else 'lockstep'})",
        file=sys.stderr,
    )
    result = run(
        RunOptions(
            mission=mission,
            out=out,
            seed=args.seed,
            realtime=args.realtime,
            controller=args.controller,
            signed=not args.unsigned,
        )
    )
    summary = score_run(out, wall_s=result.wall_s)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    figures = draw_figures(out)
    print(_headline(summary, result.wall_s), file=sys.stderr)
    print(f"[missions] run folder: {out} ({len(figures)} figures)", file=sys.stderr)
    return 0 if summary["passed"] else 1


def _headline(s: dict, wall_s: float) -> str:
    parts = [f"outcome {s['outcome']}"]
    if s.get("pad_distance_m") is not None:
        parts.append(f"pad distance {s['pad_distance_m']:.3f} m")
        parts.append(f"|v_z| {abs(s['touchdown_v_z_m_s']):.2f} m/s, |v_h| {s['touchdown_v_h_m_s']:.2f} m/s")
    if s.get("chi_to_touchdown_s") is not None:
        parts.append(f"chi=1 -> touchdown {s['chi_to_touchdown_s']:.1f} s")
    sim = s.get("sim_time_s") or 0.0
    parts.append(f"{sim:.1f} s flown in {wall_s:.1f} s wall ({sim / wall_s if wall_s else 0:.1f}x real time)")
    return "[missions] " + "; ".join(parts)


def cmd_report(args: argparse.Namespace) -> int:
    from missions.report import draw_figures
    from missions.score import score_run

    out = Path(args.run_dir)
    if not (out / "truth.csv").exists():
        print(f"missions: {out}: not a run folder (no truth.csv)", file=sys.stderr)
        return 2
    summary_path = out / "summary.json"
    old = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    summary = score_run(out, wall_s=old.get("wall_time_s"))
    summary_path.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    for f in draw_figures(out):
        print(f)
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from missions.campaign import compare

    mission = _resolve_mission(args.mission)
    out = (
        Path(args.out)
        if args.out
        else Path("runs") / f"compare-{mission.stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    )
    table = compare(mission, seeds=args.seeds, out=out)
    print(table)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m missions")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="fly one mission (SITL + companion) and score it")
    r.add_argument("mission", nargs="?", help="mission file or bundled name (default: paper)")
    r.add_argument("--out", help="run folder (default: runs/<mission>-<time>)")
    r.add_argument("--seed", type=int, help="override the mission's seed")
    r.add_argument("--realtime", action="store_true", help="real time instead of lockstep")
    r.add_argument("--controller", choices=("paper", "paper-literal", "baseline"))
    r.add_argument(
        "--unsigned",
        action="store_true",
        help="no per-run signing key (for third-party tools such as QGroundControl or MAVProxy)",
    )
    r.set_defaults(func=cmd_run)
    p = sub.add_parser("report", help="rescore a run folder and redraw its figures")
    p.add_argument("run_dir")
    p.set_defaults(func=cmd_report)
    c = sub.add_parser("compare", help="paper controller vs cascade baseline on the same seeds")
    c.add_argument("mission")
    c.add_argument("--seeds", type=int, default=3)
    c.add_argument("--out")
    c.set_defaults(func=cmd_compare)
    args = ap.parse_args(argv)
    try:
        return args.func(args)
    except MissionFileError as exc:
        print(f"missions: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
