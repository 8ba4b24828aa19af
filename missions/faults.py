"""``python -m missions faults``: the fault matrix of issue 9, flown through the campaign runner.

Each row is one flight of a mission (default: paper, seed 1) with a mission overlay and/or a
fault hook of the runner (missions/runner.py :class:`~missions.runner.FaultHooks`).  The table
reports what the SITL's truth says happened:

- ``LANDED``: touched down on the deck within the contact limits;
- ``CRASH``: a CRASH event (hard contact, tilt, deck side);
- ``FAILSAFE``: no landing, no crash, and the autopilot's failsafe took over (a FAILSAFE event);
- ``SAFE-HOLD``: no landing, no crash, no failsafe: the companion held or aborted;
- ``HUNG``: the flight stopped advancing (a lockstep run that stalled) until its timeout;
- ``REFUSED``: the mission overlay was refused (the feature it needs does not exist: its key
  is unknown), reported with the file and key rather than faked.

Rows that need the wall clock (a CPU hog, a killed companion, a vehicle that must fly on after
the companion stopped answering) fly in real time; the others in lockstep, where the ``[link]``
impairments act in simulated time, a run is reproducible and its verdict does not depend on how
busy the machine is.  The signed rogue rows are lockstep rows: the companion flies on.

Every row says which outcomes it accepts (``expect``), from issue 9's acceptance: LANDED up to
10 % loss, 50 ms latency, 50 % camera drops, GPS sigma 0.5 m and a companion restart; elsewhere
any safe end (LANDED, SAFE-HOLD, FAILSAFE), never a CRASH. One row expects the crash: a forced
disarm from a stranger with signing switched off. Real PX4 obeys MAV_CMD_COMPONENT_ARM_DISARM
with 21196 from any sender, and so does the SITL; the row shows what the runner's default
signing (the row above it) protects against (docs/SIGNING.md).  The table's verdict column and
the command's exit status say whether every row ended as expected.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from missionfile import fields_from
from missions.campaign import FlightSpec, mission_ref, run_campaign
from missions.runner import FaultHooks

#: a fixed key for the signed row (the rogue sender does not know it)
SIGNING_KEY_HEX = "5eed" * 16


@dataclass(frozen=True, slots=True)
class FaultRow:
    name: str
    patch: dict[str, Any] = field(default_factory=dict)
    hooks: FaultHooks = field(default_factory=FaultHooks)
    realtime: bool = False
    note: str = ""
    signed: bool = False  # fault rows fly as their mission says (SIGNED rows carry their own key)
    expect: tuple[str, ...] = ("LANDED", "SAFE-HOLD", "FAILSAFE")  # the outcomes the row accepts


#: the rows that must land (issue 9's acceptance)
MUST_LAND = ("LANDED",)


def _link(**keys: float) -> dict[str, Any]:
    return {"link": dict(keys)}


SIGNED = {
    "link": {"signing_key_hex": SIGNING_KEY_HEX},
    "companion": {"link": {"signing_key_hex": SIGNING_KEY_HEX}},
}

ROWS: tuple[FaultRow, ...] = (
    FaultRow("cpu-hog", hooks=FaultHooks(cpu_hogs=2), realtime=True, note="2 busy loops beside a real-time flight"),
    FaultRow("loss-0", _link(loss_probability=0.0), expect=MUST_LAND),
    FaultRow("loss-5", _link(loss_probability=0.05), expect=MUST_LAND),
    FaultRow("loss-10", _link(loss_probability=0.10), expect=MUST_LAND),
    FaultRow("loss-30", _link(loss_probability=0.30)),
    FaultRow("latency-20ms", _link(latency_s=0.020), expect=MUST_LAND),
    FaultRow("latency-50ms", _link(latency_s=0.050), expect=MUST_LAND),
    FaultRow("latency-100ms", _link(latency_s=0.100)),
    FaultRow("dup-reorder-5", _link(duplicate_probability=0.05, reorder_probability=0.05)),
    FaultRow("kill-1.5m", hooks=FaultHooks(kill_companion_below_m=1.5), realtime=True,
             note="SIGKILL when the feet are 1.5 m above the deck (homing)"),
    FaultRow("kill-0.6m", hooks=FaultHooks(kill_companion_below_m=0.6), realtime=True,
             note="SIGKILL at 0.6 m (early descent)"),
    FaultRow("kill-0.3m", hooks=FaultHooks(kill_companion_below_m=0.3), realtime=True,
             note="SIGKILL at 0.3 m (near the deck)"),
    FaultRow("kill-restart", hooks=FaultHooks(kill_companion_below_m=1.5, restart_companion_after_s=1.0),
             realtime=True, note="SIGKILL at 1.5 m, a new companion 1 s later", expect=MUST_LAND),
    FaultRow("camera-drop-50", {"camera": {"drop_probability": 0.5}}, expect=MUST_LAND),
    FaultRow("camera-drop-95", {"camera": {"drop_probability": 0.95}}),
    FaultRow("camera-latency-0.3s", {"camera": {"latency_s": 0.3}}),
    FaultRow("gps-sigma-0.5m", {"sensors": {"gps_sigma_m": 0.5}}, expect=MUST_LAND),
    FaultRow("gps-dropout-5s", {"sensors": {"gps_outages_s": [[8.0, 13.0]], "platform_gps_outages_s": [[8.0, 13.0]]}},
             note="no GPS fix on the vehicle or the platform from 8 to 13 s"),
    FaultRow("range-glitch", {"sensors": {"range_glitch_probability": 0.05}},
             note="5 % of the 20 Hz range readings a spike, a zero or max range"),
    FaultRow("rogue-disarm", hooks=FaultHooks(rogue_disarm_at_s=10.0), signed=True,
             note="a stranger's unsigned forced disarm at 10 s; the runner's default: a fresh signing key per run"),
    FaultRow("rogue-disarm-signed", SIGNED, FaultHooks(rogue_disarm_at_s=10.0),
             note="the same, both links signed with the mission's own key"),
    FaultRow("rogue-disarm-no-signing", hooks=FaultHooks(rogue_disarm_at_s=10.0), realtime=True,
             note="the same with signing off: obeyed, as real PX4 obeys a forced disarm", expect=("CRASH",)),
)  # fmt: skip


def fault_specs(
    mission: Path, rows: tuple[FaultRow, ...] = ROWS, seed: int | None = None
) -> list[FlightSpec]:
    ref = mission_ref(mission)
    from missionfile import loads
    from missions.scenario import scenario_of

    seed = scenario_of(loads(ref.text, ref.source)).seed if seed is None else seed
    return [
        fields_from(  # the row's patch, hooks, realtime and signed
            FlightSpec,
            r,
            mission=ref.name,
            mission_source=ref.source,
            mission_text=ref.text,
            controller=ref.default_controller,
            seed=seed,
            scenario=r.name,
        )
        for r in rows
    ]


def _events(run_dir: Path) -> list[dict[str, Any]]:
    from missions.score import read_events

    return read_events(run_dir / "events.jsonl")


def classify(summary: dict[str, Any], events: list[dict[str, Any]]) -> tuple[str, str]:
    """(outcome, detail) of one row from its summary and the SITL's events."""
    outcome = summary.get("outcome")
    if outcome == "ERROR":
        err = str(summary.get("error", "")).strip().splitlines()
        if summary.get("refused"):
            return "REFUSED", str(summary.get("refused_key") or (err[-1] if err else ""))
        return "ERROR", err[-1] if err else ""
    if outcome == "CRASHED":
        return "CRASH", str(summary.get("crash_reason") or "")
    if outcome == "LANDED":
        return "LANDED", ""
    if outcome == "HUNG":
        return (
            "HUNG",
            f"stopped advancing at {summary.get('sim_time_s') or 0:.1f} s ({summary.get('ended_by')})",
        )
    failsafe = [e for e in events if e.get("kind") == "FAILSAFE"]
    if failsafe:
        e = failsafe[0]
        return "FAILSAFE", f"{e.get('reason')} -> {e.get('action')} at {e.get('t_s')} s"
    disarmed = [e for e in events if e.get("kind") == "DISARMED"]
    why = (
        f"companion {summary.get('companion_outcome')}" if summary.get("companion_outcome") else "no landing"
    )
    if disarmed:
        why += f", disarmed at {disarmed[0].get('t_s')} s ({disarmed[0].get('reason')})"
    return "SAFE-HOLD", why


@dataclass(frozen=True, slots=True)
class FaultResult:
    scenario: str
    outcome: str
    pad_distance_m: float | None
    max_tilt_deg: float | None
    detail: str
    expect: tuple[str, ...] = ()

    @property
    def as_expected(self) -> bool:
        return self.outcome in self.expect


def run_faults(
    mission: Path,
    out: Path,
    *,
    workers: int | None = None,
    only: list[str] | None = None,
    resume: bool = False,
    progress: bool = True,
) -> list[FaultResult]:
    rows = ROWS if not only else tuple(r for r in ROWS if r.name in only)
    unknown = sorted(set(only or ()) - {r.name for r in ROWS})
    if unknown:
        raise SystemExit(f"missions faults: unknown rows {unknown} (rows: {', '.join(r.name for r in ROWS)})")
    specs = fault_specs(mission, rows)
    result = run_campaign(specs, out, workers=workers, resume=resume, progress=progress, figures=False)
    by_scenario = {s.get("scenario"): s for s in result.summaries}
    results = []
    for row, spec in zip(rows, specs):
        s = by_scenario.get(row.name)
        if s is None:
            continue
        outcome, detail = classify(s, _events(out / "flights" / spec.key))
        fired = {h["hook"] for h in s.get("hook_events", [])}
        missing = [name for name, wanted in (("companion_killed", row.hooks.kill_companion_below_m),
                                             ("rogue_disarm_sent", row.hooks.rogue_disarm_at_s))
                   if wanted is not None and name not in fired]  # fmt: skip
        if missing and outcome not in ("REFUSED", "ERROR"):
            detail = f"FAULT NOT INJECTED ({', '.join(missing)}: the flight ended first); " + detail
        hooks = [f"{h['hook']} at {h['t_s']:.1f} s" for h in s.get("hook_events", [])]
        if hooks:
            detail = ", ".join(hooks) + ("; " + detail if detail else "")
        results.append(
            FaultResult(row.name, outcome, s.get("pad_distance_m"), s.get("max_tilt_deg"), detail, row.expect)
        )
    return results


def format_faults(results: list[FaultResult]) -> str:
    head = ["scenario", "outcome", "expected", "verdict", "pad dist m", "worst tilt deg", "detail"]
    rows = [
        [r.scenario, r.outcome, "/".join(r.expect), "ok" if r.as_expected else "MISS",
         "-" if r.pad_distance_m is None else f"{r.pad_distance_m:.3f}",
         "-" if r.max_tilt_deg is None else f"{r.max_tilt_deg:.1f}", r.detail[:120]]
        for r in results
    ]  # fmt: skip
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in [head, *rows])
