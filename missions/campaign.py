"""Campaigns: many flights (missions x controllers x seeds) in parallel, here or on a Dask cluster.

``python -m missions campaign MISSION... --seeds N --controller paper,baseline --workers K``

Each flight is one :class:`FlightSpec` (the mission's TOML text, its drawn ``[campaign]``
conditions, an optional overlay and fault hooks) and one call of :func:`fly_one`, which flies
it in a folder of its own, scores it and returns a :class:`FlightRecord`: the summary and the
whole run folder as a gzipped tar.  The same function runs in a local process pool
(``concurrent.futures``) or as one Dask task per flight (``distributed.Client(address)``): no
shared file system is needed, the campaign unpacks each archive into ``OUT/flights/KEY/``.

Results (written after every flight, so an interrupted campaign leaves valid files):
``campaign.csv`` (one row per flight, :data:`CSV_SCORES`), ``campaign.json`` (success rate with a
95 % Wilson interval, median / p95 / max of each score per mission and controller, a paper vs
cascade Mann-Whitney U per mission), ``campaign_pad_error.png`` and
``campaign_touchdown_speeds.png`` (empirical CDFs).  A resumed campaign's files cover every finished
flight of the folder, requested or not (:func:`run_campaign`).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import shutil
import signal
import statistics
import sys
import tarfile
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from missionfile import MissionFileError, loads
from missions.conditions import Value, apply_conditions, campaign_spec, draw, overlay
from missions.runner import EndReason, FaultHooks, RunOptions, run, validate_mission
from missions.stats import mann_whitney, quantiles, wilson_interval

CONTROLLERS = ("paper", "baseline")

#: scores of a flight: (summary key, CSV column)
CSV_SCORES = (
    ("pad_distance_m", "pad_distance_m"),
    ("touchdown_v_z_m_s", "touchdown_v_z_m_s"),
    ("touchdown_v_h_m_s", "touchdown_v_h_m_s"),
    ("chi_to_touchdown_s", "chi_to_touchdown_s"),
    ("t_offboard_to_first_fix_s", "t_offboard_to_first_fix_s"),
    ("orbit_error_rms_m", "orbit_error_rms_m"),
    ("max_tilt_deg", "max_tilt_deg"),
    ("cpu_time_s", "cpu_time_s"),
    ("wall_time_s", "wall_time_s"),
)
#: fields of a summary that do not depend on the machine (wall and CPU times do)
DETERMINISTIC_KEYS = (
    "mission", "controller", "seed", "conditions", "outcome", "passed", "companion_outcome", "crash_reason",
    "sim_time_s", "touchdown_t_s", "touchdown_deck_xy_m", "pad_distance_m", "touchdown_v_z_m_s",
    "touchdown_v_h_m_s", "touchdown_tilt_deg", "chi_grant_t_s", "chi_to_touchdown_s", "max_tilt_deg",
    "max_thrust_to_weight", "orbit_error_rms_m", "setpoint_rate_hz", "gains",
)  # fmt: skip
#: scores compared between the paper controller and the cascade
COMPARED_SCORES = (
    "pad_distance_m",
    "touchdown_v_z_m_s",
    "touchdown_v_h_m_s",
    "orbit_error_rms_m",
    "max_tilt_deg",
)
#: outcomes of flights that did not finish: retried by --resume
UNFINISHED = ("ERROR", "STOPPED")


@dataclass(frozen=True, slots=True)
class FlightSpec:
    """One flight, self-contained (a remote worker needs no file of ours)."""

    mission: str  # the mission's name (file stem)
    mission_source: str  # where its text came from (named in errors)
    mission_text: str  # the mission file's TOML text
    controller: str  # paper | paper-literal | baseline
    seed: int
    conditions: tuple[tuple[str, Value], ...] = ()
    patch: dict[str, Any] = field(default_factory=dict)  # a mission overlay (fault rows)
    scenario: str = ""  # a fault row's name ("" for plain campaign flights)
    realtime: bool = False
    wall_timeout_s: float | None = None
    hooks: FaultHooks = field(default_factory=FaultHooks)
    signed: bool = True  # the runner's fresh per-run signing key (False: the mission's own [link] setting)

    @property
    def key(self) -> str:
        tag = f"-{self.scenario}" if self.scenario else ""
        return f"{self.mission}{tag}-{self.controller}-s{self.seed}"


@dataclass(frozen=True, slots=True)
class FlightRecord:
    key: str
    summary: dict[str, Any]
    archive: bytes  # the run folder, tar.gz, paths relative to the folder


@dataclass(frozen=True, slots=True)
class MissionRef:
    name: str
    source: str
    text: str
    default_controller: str


# ----------------------------------------------------------------------------- flights
def mission_ref(path: Path) -> MissionRef:
    """Read and check a mission file (all its tables and its ``[campaign]`` table) once."""
    from companion.core import load_companion_config

    text = Path(path).read_text(encoding="utf-8")
    mission = loads(text, source=str(path))
    validate_mission(Path(path))
    campaign_spec(mission)
    return MissionRef(
        Path(path).stem, str(path), text, load_companion_config(mission).flight.controller.value
    )


def flight_specs(
    missions: Sequence[MissionRef],
    controllers: Sequence[str] | None,
    seeds: Iterable[int],
    *,
    realtime: bool = False,
    wall_timeout_s: float | None = None,
) -> list[FlightSpec]:
    """Every (mission, controller, seed), with its conditions drawn from the mission's ``[campaign]``."""
    seeds = list(seeds)
    specs = []
    for m in missions:
        spec = campaign_spec(loads(m.text, source=m.source))
        for controller in controllers or (m.default_controller,):
            for seed in seeds:
                specs.append(
                    FlightSpec(
                        mission=m.name,
                        mission_source=m.source,
                        mission_text=m.text,
                        controller=controller,
                        seed=seed,
                        conditions=tuple(draw(spec, seed).items()),
                        realtime=realtime,
                        wall_timeout_s=wall_timeout_s,
                    )
                )
    return specs


def flown_mission(spec: FlightSpec) -> dict[str, Any]:
    """The TOML document the flight flies: the mission, its drawn conditions, the overlay."""
    doc = loads(spec.mission_text, source=spec.mission_source).doc
    return overlay(apply_conditions(doc, dict(spec.conditions)), spec.patch)


def _archive(folder: Path) -> bytes:
    buf = io.BytesIO()
    # level 1: the tlog is mostly JPEG, which level 3 packs hardly smaller (4.29 MB against 4.21)
    with tarfile.open(fileobj=buf, mode="w:gz", compresslevel=1) as tar:
        for p in sorted(folder.iterdir()):
            tar.add(p, arcname=p.name)
    return buf.getvalue()


def unpack(record: FlightRecord, dest: Path) -> None:
    """Unpack a record's run folder into ``dest`` (replacing what was there)."""
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    with tarfile.open(fileobj=io.BytesIO(record.archive), mode="r:gz") as tar:
        tar.extractall(dest, filter="data")


def fly_one(
    spec: FlightSpec, workdir: str | None = None, stop_requested: Callable[[], bool] | None = None
) -> FlightRecord:
    """Fly, score and pack one flight (the task of a worker, local or Dask).

    The run folder is made under ``workdir`` (default: a fresh temporary folder, removed after
    packing), and the flights of one ``workdir`` share a bytecode cache in it (``pycache/``,
    :func:`missions.runner.child_env`).  A failure of the runner itself is recorded as outcome
    ERROR with its traceback.
    """
    import tomli_w

    from missions.score import score_run

    base = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix="deckland-flight-"))
    run_dir = base / spec.key
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    head = {"mission": spec.mission, "controller": spec.controller, "seed": spec.seed,
            "scenario": spec.scenario, "conditions": dict(spec.conditions)}  # fmt: skip
    try:
        (run_dir / "conditions.json").write_text(json.dumps(dict(spec.conditions), sort_keys=True) + "\n")
        mission_path = run_dir / "mission.toml"
        mission_path.write_text(tomli_w.dumps(flown_mission(spec)))
        opts = RunOptions(
            mission=mission_path, out=run_dir, seed=spec.seed, realtime=spec.realtime,
            wall_timeout_s=spec.wall_timeout_s, progress=False, controller=spec.controller, hooks=spec.hooks,
            signed=spec.signed, bytecode_cache=Path(workdir) / "pycache" if workdir else None,
        )  # fmt: skip
        r = run(opts, stop_requested=stop_requested)
        summary = score_run(run_dir, wall_s=r.wall_s)
        summary.update(head)
        summary.update({"ended_by": r.ended_by.value, "cpu_time_s": r.cpu_s, "sitl_rc": r.sitl_rc,
                        "companion_rc": r.companion_rc, "hook_events": list(r.hook_events)})  # fmt: skip
        if r.ended_by is EndReason.STOPPED:
            summary["outcome"] = "STOPPED"
        elif summary["outcome"] == "TIMEOUT" and (
            r.ended_by in (EndReason.WALL_TIMEOUT, EndReason.STALLED)
            or (r.ended_by is EndReason.SITL_EXIT and r.sitl_rc not in (0, None))
        ):
            summary["outcome"] = "HUNG"  # ended by the wall clock or a stalled SITL, not by the sim duration
            summary["passed"] = False
    except MissionFileError as exc:  # the flown mission was refused: a key it needs does not exist
        summary = {**head, "outcome": "ERROR", "passed": False, "refused": True, "error": str(exc),
                   "refused_key": f"{exc.key}: {exc.reason}"}  # fmt: skip
    except Exception:
        summary = {**head, "outcome": "ERROR", "passed": False, "error": traceback.format_exc()}
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    try:
        return FlightRecord(spec.key, summary, _archive(run_dir))
    finally:
        shutil.rmtree(run_dir if workdir else base, ignore_errors=True)


# ---------------------------------------------------------------------------- executors
def _ppid_of(pid: int) -> int | None:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        return None


def _orphan_watch(workdir: Path, parent_pid: int) -> None:
    """A pool worker whose campaign died (SIGKILL) stops its flight's children by PID and exits."""
    while os.getppid() == parent_pid:
        time.sleep(1.0)
    me = os.getpid()
    for pids in workdir.glob("*/pids.json"):
        with contextlib.suppress(OSError, ValueError):
            for pid in json.loads(pids.read_text()).values():
                if _ppid_of(pid) == me:
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGKILL)
    os._exit(1)


def _local_worker_init(workdir: str, parent_pid: int) -> None:
    """In each pool worker: Ctrl-C is the parent's business; SIGTERM unwinds (children stopped by PID);
    a worker whose parent died stops its children and exits (it could block for ever sending its result)."""
    import threading

    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def on_term(_signum: int, _frame: object) -> None:
        raise SystemExit(143)

    signal.signal(signal.SIGTERM, on_term)
    registry = Path(workdir) / "workers"
    registry.mkdir(parents=True, exist_ok=True)
    (registry / f"{os.getpid()}.pid").write_text(str(os.getpid()))
    threading.Thread(target=_orphan_watch, args=(Path(workdir), parent_pid), daemon=True).start()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def stop_local(workdir: Path, grace_s: float = 10.0) -> list[int]:
    """Stop every pool worker (SIGTERM, then SIGKILL) and every flight child left, all by PID."""
    stopped = []
    registry = workdir / "workers"
    workers = [int(p.stem) for p in registry.glob("*.pid")] if registry.exists() else []
    for pid in workers:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGTERM)
            stopped.append(pid)
    deadline = time.monotonic() + grace_s
    while any(_alive(p) and "missions" in _cmdline(p) for p in workers) and time.monotonic() < deadline:
        with contextlib.suppress(ChildProcessError):
            while os.waitpid(-1, os.WNOHANG)[0]:
                pass
        time.sleep(0.1)
    for pid in workers:
        if _alive(pid) and _cmdline(pid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
    # grandchildren of a worker that could not unwind: their PIDs are in the run folders
    for pids in workdir.glob("*/pids.json"):
        with contextlib.suppress(OSError, ValueError):
            for name, pid in json.loads(pids.read_text()).items():
                cmd = _cmdline(pid) if _alive(pid) else ""
                if str(pids.parent) in cmd or (name.startswith("cpu_hog") and "while True" in cmd):
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGKILL)
                        stopped.append(pid)
    return stopped


def _iter_local(specs: Sequence[FlightSpec], workers: int, workdir: Path):
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    workdir.mkdir(parents=True, exist_ok=True)
    ctx = multiprocessing.get_context("spawn")  # no fork of a parent with threads (the progress bar)
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=ctx,
        initializer=_local_worker_init,
        initargs=(str(workdir), os.getpid()),
    )
    try:
        pending = {pool.submit(fly_one, s, str(workdir)): s for s in specs}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                spec = pending.pop(fut)
                yield _result_or_error(spec, fut.result)
    except BaseException:
        stop_local(workdir)
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    else:
        pool.shutdown(wait=True)
    finally:
        shutil.rmtree(workdir / "workers", ignore_errors=True)


def _result_or_error(spec: FlightSpec, get: Callable[[], FlightRecord]) -> FlightRecord:
    try:
        return get()
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception:
        summary = {"mission": spec.mission, "controller": spec.controller, "seed": spec.seed,
                   "scenario": spec.scenario, "conditions": dict(spec.conditions), "outcome": "ERROR",
                   "passed": False, "error": traceback.format_exc()}  # fmt: skip
        return FlightRecord(spec.key, summary, b"")


def _dask_fly(spec: FlightSpec, stop_event: str) -> FlightRecord:
    """The Dask task: :func:`fly_one`, stopped when the campaign sets its ``distributed.Event``."""
    from distributed import Event

    event = Event(stop_event)
    return fly_one(spec, None, stop_requested=event.is_set)


def _iter_dask(specs: Sequence[FlightSpec], scheduler: Any):
    """One task per flight on a Dask cluster; ``scheduler`` is an address or a ``distributed`` cluster."""
    from distributed import Client, Event, as_completed

    client = Client(scheduler)
    token = f"deckland-stop-{os.getpid()}-{time.time_ns()}"
    event = Event(token, client=client)
    futures = {}
    try:
        for s in specs:
            fut = client.submit(_dask_fly, s, token, key=f"flight-{s.key}-{token}", pure=False)
            futures[fut] = s
        for fut in as_completed(list(futures)):
            yield _result_or_error(futures[fut], fut.result)
    except BaseException:
        event.set()  # running flights stop within a second (their children by PID), the rest never start
        client.cancel(list(futures))
        raise
    finally:
        client.close()


# ------------------------------------------------------------------------------ results
def _row(summary: dict[str, Any], condition_names: Sequence[str], run_dir: str) -> dict[str, Any]:
    row: dict[str, Any] = {
        "mission": summary.get("mission"),
        "scenario": summary.get("scenario", ""),
        "controller": summary.get("controller"),
        "seed": summary.get("seed"),
    }
    conds = _conditions(summary)
    for name in condition_names:
        row[name] = conds.get(name)
    row["outcome"] = summary.get("outcome")
    row["passed"] = summary.get("passed")
    row["ended_by"] = summary.get("ended_by")
    for key, col in CSV_SCORES:
        v = summary.get(key)
        row[col] = abs(v) if key == "touchdown_v_z_m_s" and isinstance(v, (int, float)) else v
    row["run_dir"] = run_dir
    return row


def csv_columns(condition_names: Sequence[str]) -> list[str]:
    """The header of campaign.csv."""
    return ["mission", "scenario", "controller", "seed", *condition_names, "outcome", "passed", "ended_by",
            *(col for _, col in CSV_SCORES), "run_dir"]  # fmt: skip


def write_csv(path: Path, rows: Sequence[dict[str, Any]], cols: Sequence[str]) -> None:
    """Write atomically (a reader or an interrupted campaign never sees half a file)."""
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    tmp.replace(path)


def _group(summaries: Sequence[dict[str, Any]]) -> dict[str, Any]:
    n = len(summaries)
    ok = sum(1 for s in summaries if s.get("passed"))
    lo, hi = wilson_interval(ok, n)
    outcomes: dict[str, int] = {}
    for s in summaries:
        outcomes[str(s.get("outcome"))] = outcomes.get(str(s.get("outcome")), 0) + 1
    scores = {}
    for key, _ in CSV_SCORES:
        vals = [s.get(key) for s in summaries]
        if key == "touchdown_v_z_m_s":
            vals = [abs(v) if isinstance(v, (int, float)) else None for v in vals]
        scores[key] = quantiles(vals).as_dict()
    return {"flights": n, "passed": ok, "success_rate": ok / n if n else None, "wilson95": [lo, hi],
            "outcomes": outcomes, "scores": scores}  # fmt: skip


def group_name(summary: dict[str, Any]) -> str:
    """The aggregate group of a flight: ``mission:controller`` (``mission/scenario:controller``)."""
    s = summary
    name = s.get("mission") if not s.get("scenario") else f"{s.get('mission')}/{s.get('scenario')}"
    return f"{name}:{s.get('controller')}"


def aggregate(summaries: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """campaign.json: per mission and controller, overall, and paper vs baseline per mission."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for s in summaries:
        groups.setdefault(group_name(s), []).append(s)
    out: dict[str, Any] = {
        "flights": len(summaries),
        "overall": _group(summaries),
        "groups": {k: _group(v) for k, v in sorted(groups.items())},
        "comparison": {},
    }
    for mission in sorted({str(s.get("mission")) for s in summaries}):
        a = [s for s in summaries if s.get("mission") == mission and s.get("controller") == "paper"]
        b = [s for s in summaries if s.get("mission") == mission and s.get("controller") == "baseline"]
        if not a or not b:
            continue
        out["comparison"][mission] = {
            "a": "paper",
            "b": "baseline",
            "test": "Mann-Whitney U, two-sided (scipy.stats.mannwhitneyu)",
            **{
                key: mann_whitney(
                    [abs(s[key]) if isinstance(s.get(key), (int, float)) else None for s in a],
                    [abs(s[key]) if isinstance(s.get(key), (int, float)) else None for s in b],
                ).as_dict()
                for key in COMPARED_SCORES
            },
        }
    return out


def draw_cdfs(out: Path, summaries: Sequence[dict[str, Any]]) -> list[Path]:
    """Empirical CDFs of the pad error and the touchdown speeds, one curve per mission and controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    groups: dict[str, list[dict[str, Any]]] = {}
    for s in summaries:
        groups.setdefault(f"{s.get('mission')} {s.get('controller')}", []).append(s)

    def ecdf(ax, key: str, label: str, xlabel: str) -> None:
        for name, ss in sorted(groups.items()):
            v = np.sort([abs(float(s[key])) for s in ss if isinstance(s.get(key), (int, float))])
            if v.size:
                ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", label=f"{name} (n={v.size})")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("fraction of landings")
        ax.set_title(label)
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)

    paths = []
    fig, ax = plt.subplots(figsize=(6, 4))
    ecdf(ax, "pad_distance_m", "pad error at touchdown (CDF)", "distance from the pad centre (m)")
    fig.tight_layout()
    paths.append(out / "campaign_pad_error.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    ecdf(axes[0], "touchdown_v_z_m_s", "touchdown |v_z| (CDF)", "|v_z| relative to the deck (m/s)")
    ecdf(axes[1], "touchdown_v_h_m_s", "touchdown |v_h| (CDF)", "|v_h| relative to the deck (m/s)")
    fig.tight_layout()
    paths.append(out / "campaign_touchdown_speeds.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


# ----------------------------------------------------------------------------- campaign
@dataclass(frozen=True, slots=True)
class CampaignResult:
    out: Path
    summaries: tuple[dict[str, Any], ...]  # the requested flights that are finished, in their order
    flown: int  # flights flown by this call (the rest were finished before: --resume)
    wall_s: float
    aggregates: dict[str, Any]  # over summaries and kept (campaign.json)
    kept: tuple[dict[str, Any], ...] = ()  # finished flights of the folder outside the requested set


class CampaignExistsError(RuntimeError):
    pass


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    """Write atomically, like :func:`write_csv`."""
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    tmp.replace(path)


def _finished_summary(folder: Path) -> dict[str, Any] | None:
    """The summary of the flight in ``folder`` if it finished (None: absent, unreadable, unfinished)."""
    try:
        s = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(s, dict) or s.get("outcome") in UNFINISHED:
        return None
    return s


def _finished(out: Path, spec: FlightSpec) -> dict[str, Any] | None:
    return _finished_summary(out / "flights" / spec.key)


def _seed_order(summary: dict[str, Any]) -> tuple[str, str, str, int]:
    seed = summary.get("seed")
    return (str(summary.get("mission")), str(summary.get("scenario") or ""), str(summary.get("controller")),
            seed if isinstance(seed, int) else 0)  # fmt: skip


def kept_flights(out: Path, requested: Iterable[str]) -> dict[str, dict[str, Any]]:
    """The finished flights of ``out/flights/`` whose keys are not ``requested``, by key.

    Ordered by mission, scenario, controller and seed (the order :func:`flight_specs` makes).
    """
    flights_dir = Path(out) / "flights"
    if not flights_dir.is_dir():
        return {}
    skip = set(requested)
    found = []
    for folder in sorted(flights_dir.iterdir()):
        if folder.name in skip or not folder.is_dir():
            continue
        s = _finished_summary(folder)
        if s is not None:
            found.append((_seed_order(s), folder.name, s))
    return {key: s for _, key, s in sorted(found, key=lambda t: (t[0], t[1]))}


def _conditions(summary: dict[str, Any]) -> dict[str, Any]:
    conds = summary.get("conditions")
    return conds if isinstance(conds, dict) else {}


def provenance(requested: Sequence[str], flown_now: Sequence[str], finished_before: Sequence[str],
               kept: dict[str, dict[str, Any]]) -> dict[str, Any]:  # fmt: skip
    """campaign.json's ``provenance``: which rows this call flew, found finished, or kept (by key),
    and how many kept flights each aggregate group holds."""
    kept_groups: dict[str, int] = {}
    for s in kept.values():
        kept_groups[group_name(s)] = kept_groups.get(group_name(s), 0) + 1
    return {"requested": list(requested), "flown_now": list(flown_now),
            "finished_before": list(finished_before), "kept": list(kept),
            "kept_groups": dict(sorted(kept_groups.items()))}  # fmt: skip


def _stream(
    todo: Sequence[FlightSpec], scheduler: Any, workers: int | None, workdir: Path
) -> Iterable[FlightRecord]:
    """The records of ``todo`` as they finish: on the Dask cluster, in a local pool, or none."""
    if not todo:
        return ()  # no pool started for nothing
    if scheduler is not None:
        return _iter_dask(todo, scheduler)
    return _iter_local(todo, workers or os.cpu_count() or 1, workdir)


def _store(rec: FlightRecord, dest: Path) -> None:
    """A record's run folder into ``dest`` (a record without one: its summary alone)."""
    if rec.archive:
        unpack(rec, dest)
    else:
        dest.mkdir(parents=True, exist_ok=True)
        (dest / "summary.json").write_text(json.dumps(rec.summary, indent=2) + "\n")


def run_campaign(
    specs: Sequence[FlightSpec],
    out: Path,
    *,
    workers: int | None = None,
    scheduler: Any = None,
    resume: bool = False,
    progress: bool = True,
    figures: bool = True,
) -> CampaignResult:
    """Fly ``specs`` (skipping finished ones with ``resume``) and write the campaign's files.

    ``scheduler``: a Dask scheduler address (``tcp://host:8786``) or a ``distributed`` cluster
    object; None flies in a local process pool of ``workers`` (default: the number of cores).

    The tables describe the folder, not the request: with ``resume``, the finished flights of
    ``out/flights/`` outside ``specs`` (another mission, controller or seed of an earlier call)
    are *kept*: their rows follow the requested ones in campaign.csv (whose condition columns are
    the union over every row), the aggregates of campaign.json and the figures cover them too, and
    campaign.json's ``provenance`` names, by key, the flights requested, flown now, finished
    before and kept.  So a resume with a subset of the missions writes the same table as a resume
    with all of them.  An unfinished flight (ERROR, STOPPED) outside ``specs`` is left in its
    folder, untabulated, until a resume that requests it flies it again.  The tables are rewritten
    after every flight, so an interrupted call leaves them valid, kept rows included.
    """
    out = Path(out)
    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):
        raise ValueError("two flights with the same key (mission, controller, seed)")
    flights_dir = out / "flights"
    if flights_dir.exists() and any(flights_dir.iterdir()) and not resume:
        raise CampaignExistsError(f"{out} already holds a campaign: --resume to finish it, or another --out")
    flights_dir.mkdir(parents=True, exist_ok=True)
    done = {s.key: prev for s in specs if resume and (prev := _finished(out, s)) is not None}
    todo = [s for s in specs if s.key not in done]
    kept = kept_flights(out, keys) if resume else {}
    finished_before = [k for k in keys if k in done]
    flown_now: list[str] = []
    # the union of every row's condition columns (each mission's [campaign] draws its own)
    cond_names = sorted(
        {n for s in specs for n, _ in s.conditions} | {n for s in kept.values() for n in _conditions(s)}
    )

    def tabled() -> list[tuple[str, dict[str, Any]]]:
        """(key, summary) of every row: the requested flights finished, then the kept ones."""
        return [(k, done[k]) for k in keys if k in done] + list(kept.items())

    def aggregates(rows: list[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
        agg = aggregate([s for _, s in rows])
        agg["provenance"] = provenance(keys, flown_now, finished_before, kept)
        return agg

    def write_tables() -> None:
        rows = tabled()
        write_csv(out / "campaign.csv", [_row(s, cond_names, str(Path("flights") / k)) for k, s in rows],
                  csv_columns(cond_names))  # fmt: skip
        _write_json(out / "campaign.json", aggregates(rows))

    t0 = time.monotonic()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), initial=len(done), unit="flight", file=sys.stderr, dynamic_ncols=True)
    write_tables()
    try:
        for rec in _stream(todo, scheduler, workers, out / ".work"):
            if rec.summary.get("outcome") == "STOPPED":
                continue
            _store(rec, flights_dir / rec.key)
            done[rec.key] = rec.summary
            flown_now.append(rec.key)
            write_tables()
            if bar is not None:
                ok = sum(1 for s in done.values() if s.get("passed"))
                bar.set_postfix_str(f"success {ok}/{len(done)} ({100.0 * ok / len(done):.0f} %)")
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        shutil.rmtree(out / ".work", ignore_errors=True)
    rows = tabled()
    agg = aggregates(rows)
    wall_s = time.monotonic() - t0
    agg["wall_time_s"] = wall_s
    flown = len(flown_now)
    agg["flights_flown_now"] = flown
    agg["flights_per_minute"] = 60.0 * flown / wall_s if wall_s > 0 and flown else None
    _write_json(out / "campaign.json", agg)
    if figures:
        draw_cdfs(out, [s for _, s in rows])
    summaries = tuple(done[k] for k in keys if k in done)
    return CampaignResult(out, summaries, flown, wall_s, agg, tuple(kept.values()))


def format_aggregates(agg: dict[str, Any]) -> str:
    """The campaign's headline table: success rate and interval, median / p95 of the main scores."""
    head = ["group", "flights", "success", "95 % Wilson", "pad dist m (med/p95)", "|v_z| m/s (med/p95)",
            "orbit rms m (med)", "tilt deg (max)"]  # fmt: skip
    rows = []

    def f(x: Any, fmt: str) -> str:
        return "-" if x is None else fmt.format(x)

    for name, g in agg["groups"].items():
        sc = g["scores"]
        rows.append([
            name, str(g["flights"]), f"{g['passed']}/{g['flights']}",
            f"[{g['wilson95'][0]:.3f}, {g['wilson95'][1]:.3f}]",
            f"{f(sc['pad_distance_m']['median'], '{:.3f}')}/{f(sc['pad_distance_m']['p95'], '{:.3f}')}",
            f"{f(sc['touchdown_v_z_m_s']['median'], '{:.2f}')}/{f(sc['touchdown_v_z_m_s']['p95'], '{:.2f}')}",
            f(sc["orbit_error_rms_m"]["median"], "{:.3f}"), f(sc["max_tilt_deg"]["max"], "{:.1f}"),
        ])  # fmt: skip
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in [head, *rows]]
    for mission, cmp in agg.get("comparison", {}).items():
        parts = []
        for key in ("pad_distance_m", "orbit_error_rms_m", "touchdown_v_z_m_s"):
            t = cmp[key]
            if t["p_value"] is not None:
                parts.append(f"{key} U = {t['u']:.0f}, p = {t['p_value']:.3g}")
        if parts:
            lines.append(f"{mission}: paper vs baseline (Mann-Whitney U): " + "; ".join(parts))
    prov = agg.get("provenance")
    if prov:
        line = f"flights: {len(prov['flown_now'])} flown now, {len(prov['finished_before'])} finished before"
        if prov["kept"]:
            groups = ", ".join(f"{g} ({n})" for g, n in prov["kept_groups"].items())
            line += (f", {len(prov['kept'])} kept from outside the requested set (in the table and the rates "
                     f"above): {groups}")  # fmt: skip
        lines.append(line)
    return "\n".join(lines)


# ------------------------------------------------------------------- compare (a preset)
COLUMNS = (
    ("outcome", "outcome", "{}"),
    ("pad_distance_m", "pad dist m", "{:.3f}"),
    ("touchdown_v_z_m_s", "v_z m/s", "{:.2f}"),
    ("touchdown_v_h_m_s", "v_h m/s", "{:.2f}"),
    ("chi_to_touchdown_s", "chi->td s", "{:.1f}"),
    ("orbit_error_rms_m", "orbit rms m", "{:.3f}"),
    ("max_tilt_deg", "tilt deg", "{:.1f}"),
)


def _cell(fmt: str, value) -> str:
    if value is None:
        return "-"
    return fmt.format(value)


def table(results: dict[str, list[dict]]) -> str:
    """Per seed and per controller, then the median of each numeric column."""
    head = ["controller", "seed", *(title for _, title, _ in COLUMNS)]
    rows = []
    for controller, summaries in results.items():
        for s in summaries:
            rows.append(
                [controller, str(s.get("seed")), *(_cell(fmt, s.get(key)) for key, _, fmt in COLUMNS)]
            )
        med = [controller, "median"]
        for key, _, fmt in COLUMNS:
            vals = [
                s[key]
                for s in summaries
                if isinstance(s.get(key), (int, float)) and not isinstance(s.get(key), bool)
            ]
            if key == "outcome":
                landed = sum(1 for s in summaries if s.get("outcome") == "LANDED")
                med.append(f"{landed}/{len(summaries)} landed")
            else:
                med.append(_cell(fmt, statistics.median(vals)) if vals else "-")
        rows.append(med)
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in [head, *rows]]
    return "\n".join(lines)


def compare(mission: Path, seeds: int, out: Path, workers: int | None = None, progress: bool = True) -> str:
    """``missions compare``: a campaign of the paper controller and the cascade on the same seeds."""
    specs = flight_specs([mission_ref(mission)], CONTROLLERS, range(1, seeds + 1))
    result = run_campaign(specs, out, workers=workers, progress=progress)
    by_controller: dict[str, list[dict]] = {c: [] for c in CONTROLLERS}
    for s in result.summaries:
        by_controller.setdefault(str(s.get("controller")), []).append(s)
    text = table(by_controller) + "\n\n" + format_aggregates(result.aggregates)
    (out / "compare.txt").write_text(text + "\n")
    return text
