"""``python -m missions``: fly a mission, redraw its figures, compare controllers.

python -m missions run [MISSION] [--out DIR] [--seed N] [--realtime] [--controller NAME] [--unsigned]
python -m missions report RUN_DIR
python -m missions compare MISSION [--seeds N] [--out DIR] [--workers K]
python -m missions campaign MISSION... [--seeds N] [--controller paper,baseline] [--workers K]
                            [--scheduler tcp://HOST:8786] [--out DIR] [--resume]
python -m missions faults [--out DIR] [--workers K] [--only NAME,...]
"""

from __future__ import annotations

import argparse
import json
import signal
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
    figures: list[Path] = []
    if not args.no_figures:
        # matplotlib is imported once the flight is over: not at all with --no-figures, and not
        # while the flight's two processes start on the same cores (0.3-0.5 CPU-s)
        from missions.report import draw_figures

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
    from missions.campaign import CampaignExistsError

    try:
        table = compare(mission, seeds=args.seeds, out=out, workers=args.workers)
    except CampaignExistsError as exc:
        print(f"missions compare: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"[missions] interrupted: every worker stopped; partial results in {out}", file=sys.stderr)
        return 130
    print(table)
    return 0


def cmd_envelope(args: argparse.Namespace) -> int:
    from missions.envelope import run_envelope

    try:
        speeds = [float(x) for x in args.speeds.split(",") if x.strip()]
        rates = [float(x) for x in args.turn_rates.split(",") if x.strip()]
    except ValueError as exc:
        print(
            f"missions envelope: --speeds / --turn-rates must be comma-separated numbers ({exc})",
            file=sys.stderr,
        )
        return 2
    out = Path(args.out) if args.out else Path("runs") / f"envelope-{time.strftime('%Y%m%d-%H%M%S')}"
    try:
        rows = run_envelope(out, speeds, rates, _controllers(args.controller) or ["paper"],
                            [m.strip() for m in args.mount.split(",")], range(1, args.seeds + 1), args.workers,
                            resume=args.resume, fly_all=args.fly_all)  # fmt: skip
    except ValueError as exc:
        print(f"missions envelope: {exc}", file=sys.stderr)
        return 2
    for r in rows:
        mark = "" if r["feasible"] else "  (beyond the airframe)"
        mark = mark if r.get("caught", True) else mark + "  (outruns the intercept's cruise)"
        pad = f"{r['median_pad_m']:.3f} m" if r["median_pad_m"] is not None else "-"
        if r["landed_share"] is None:
            print(f"{r['controller']:8s} {r['mount']:6s} v={r['speed_m_s']:5.1f} r={r['turn_rate_rad_s']:.2f}: "
                  f"not flown{mark}")  # fmt: skip
            continue
        print(f"{r['controller']:8s} {r['mount']:6s} v={r['speed_m_s']:5.1f} r={r['turn_rate_rad_s']:.2f}: "
              f"landed {r['landed_share']:.0%}, pad {pad}, {r['outcomes']}{mark}")  # fmt: skip
    print(f"[missions] {out / 'envelope.csv'}, {out / 'envelope.png'}", file=sys.stderr)
    return 0


def _controllers(text: str | None) -> list[str] | None:
    if not text:
        return None
    known = ("paper", "paper-literal", "baseline")
    names = [c.strip() for c in text.split(",") if c.strip()]
    for c in names:
        if c not in known:
            raise SystemExit(f"missions campaign: --controller {c!r}: not one of {', '.join(known)}")
    return names


def cmd_campaign(args: argparse.Namespace) -> int:
    from missions.campaign import (
        CampaignExistsError,
        flight_specs,
        format_aggregates,
        mission_ref,
        run_campaign,
    )

    refs = [mission_ref(_resolve_mission(m)) for m in args.missions]
    if args.seeds < 1:
        print("missions campaign: --seeds must be >= 1", file=sys.stderr)
        return 2
    specs = flight_specs(
        refs, _controllers(args.controller), range(args.first_seed, args.first_seed + args.seeds),
        realtime=args.realtime, wall_timeout_s=args.timeout,
    )  # fmt: skip
    stem = "-".join(r.name for r in refs)
    out = Path(args.out) if args.out else Path("runs") / f"campaign-{stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    where = args.scheduler or f"local pool of {args.workers or 'all'} workers"
    print(f"[missions] campaign of {len(specs)} flights -> {out} ({where})", file=sys.stderr)
    try:
        result = run_campaign(
            specs, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
            progress=not args.no_progress,
        )  # fmt: skip
    except CampaignExistsError as exc:
        print(f"missions campaign: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"[missions] interrupted: every worker stopped; partial results in {out}/campaign.csv "
              "(--resume finishes the campaign)", file=sys.stderr)  # fmt: skip
        return 130
    print(format_aggregates(result.aggregates))
    fpm = result.aggregates.get("flights_per_minute")
    rate = f", {fpm:.1f} flights/min" if fpm else ""
    print(f"[missions] {result.flown} flights flown in {result.wall_s:.0f} s{rate}; {out}/campaign.csv",
          file=sys.stderr)  # fmt: skip
    return 0


def cmd_faults(args: argparse.Namespace) -> int:
    from missions.faults import format_faults, run_faults

    out = Path(args.out) if args.out else Path("runs") / f"faults-{time.strftime('%Y%m%d-%H%M%S')}"
    only = [x.strip() for x in args.only.split(",")] if args.only else None
    from missions.campaign import CampaignExistsError

    try:
        rows = run_faults(_resolve_mission(args.mission), out, workers=args.workers, only=only,
                          resume=args.resume, progress=not args.no_progress)  # fmt: skip
    except CampaignExistsError as exc:
        print(f"missions faults: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"[missions] interrupted: every worker stopped; partial results in {out}", file=sys.stderr)
        return 130
    text = format_faults(rows)
    (out / "faults.txt").write_text(text + "\n")
    print(text)
    missed = [r.scenario for r in rows if not r.as_expected]
    if missed:
        print(f"missions faults: not as expected: {', '.join(missed)}", file=sys.stderr)
        return 1
    return 0


def _interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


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
    r.add_argument(
        "--no-figures",
        action="store_true",
        help="skip Figs. 4-9 (drawing them costs more CPU than the flight; `missions report` draws them later)",
    )
    r.set_defaults(func=cmd_run)
    p = sub.add_parser("report", help="rescore a run folder and redraw its figures")
    p.add_argument("run_dir")
    p.set_defaults(func=cmd_report)
    c = sub.add_parser("compare", help="paper controller vs cascade baseline on the same seeds")
    c.add_argument("mission")
    c.add_argument("--seeds", type=int, default=3)
    c.add_argument("--out")
    c.add_argument("--workers", type=int, help="parallel flights (default: the number of cores)")
    c.set_defaults(func=cmd_compare)
    k = sub.add_parser("campaign", help="many seeds, randomised conditions, in parallel (local or Dask)")
    k.add_argument("missions", nargs="+", metavar="MISSION")
    k.add_argument("--seeds", type=int, default=10, help="flights per mission and controller (default 10)")
    k.add_argument("--first-seed", type=int, default=1)
    k.add_argument("--controller", help="comma-separated: paper,baseline (default: each mission's own)")
    k.add_argument("--workers", type=int, help="local pool size (default: the number of cores)")
    k.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://HOST:8786 (one task per flight)")
    k.add_argument("--out", help="campaign folder (default: runs/campaign-<missions>-<time>)")
    k.add_argument("--resume", action="store_true", help="skip the flights already finished in --out")
    k.add_argument("--realtime", action="store_true", help="fly in real time instead of lockstep")
    k.add_argument(
        "--timeout",
        type=float,
        help="wall-clock limit per flight, s (default: 20 x duration + 120; "
        "a flight whose sim time stands still for 60 s is ended as hung anyway)",
    )
    k.add_argument("--no-progress", action="store_true", help="no progress bar")
    k.set_defaults(func=cmd_campaign)
    f = sub.add_parser("faults", help="the fault matrix (issue 9): one mission overlay per row")
    f.add_argument("mission", nargs="?", default="paper")
    f.add_argument("--out")
    f.add_argument("--workers", type=int, help="parallel rows (default: the number of cores)")
    f.add_argument("--only", help="comma-separated row names")
    f.add_argument("--resume", action="store_true")
    f.add_argument("--no-progress", action="store_true")
    f.set_defaults(func=cmd_faults)
    e = sub.add_parser("envelope", help="speed x turn-rate grid as heat maps (issue 10.6)")
    e.add_argument("--speeds", default="0,2,4,6,8,10,12,14", help="platform speeds, m/s")
    e.add_argument("--turn-rates", default="0,0.1,0.2,0.3,0.4", help="turn rates, rad/s")
    e.add_argument("--controller", default="paper,baseline")
    e.add_argument("--mount", default="fixed", help="camera mounts: fixed, gimbal (comma-separated)")
    e.add_argument("--seeds", type=int, default=1)
    e.add_argument("--workers", type=int, default=None)
    e.add_argument("--out", default=None)
    e.add_argument("--resume", action="store_true", help="skip the flights --out already holds")
    e.add_argument("--fly-all", action="store_true", help="fly the cells beyond the airframe too")
    e.set_defaults(func=cmd_envelope)
    args = ap.parse_args(argv)
    if args.cmd in ("campaign", "compare", "faults"):
        signal.signal(signal.SIGTERM, _interrupt)  # `kill PID` stops a campaign as cleanly as Ctrl-C
    try:
        return args.func(args)
    except MissionFileError as exc:
        print(f"missions: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
