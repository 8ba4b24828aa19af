"""The envelope map: landings over a grid of platform speed x turn rate (issue 10.6).

``python -m missions envelope [--speeds 0,2,...,14] [--turn-rates 0,0.1,...,0.4] [--controller paper,baseline]
[--mount fixed] [--seeds 1] [--workers K] [--out DIR]``

Every cell flies the bundled ``turn-10ms`` mission with the platform's speed and turn rate
replaced (a constant-rate turn; rate 0 is a straight line), through the campaign runner
(:mod:`missions.campaign`, one process-pool task per flight). The results are
``envelope.csv`` (one row per flight) and ``envelope.png``: per controller and camera mount, a
heat map of the outcome (the share of seeds that landed within the acceptance bounds) and one of
the median pad error. Cells the airframe cannot fly are marked from the physics, not from a
flight (:func:`feasible`): following a platform at speed v turning at r needs the horizontal
specific force sqrt((v r)^2 + (D(v) / m)^2), D(v) = c_1 v + c_2 v^2, which the thrust can give only
up to g tan(theta_max) (theta_max the tilt limit, or acos(1 / thrust_to_weight) if smaller); the
straight-line limit is the top speed of :func:`companion.intercept.top_speed_m_s`.

A deck that leaves at speed v while the vehicle takes off is ahead by about v * ``HANDOVER_S`` when
the chase begins, and the intercept closes at v_c - v (v_c its cruise, ``cruise_fraction`` of the
top speed): each cell flies the base mission's duration plus that chase (:func:`chase_s`, at most
``MAX_DURATION_S``), so a fast deck is not scored a failure for the time it takes to reach it. A
deck at v_c or faster cannot be caught from behind at the cruise speed; the map marks it O.
Cells marked X or O are not flown (``--fly-all`` flies them too).

``--mount fixed,gimbal`` flies every cell with each camera mount: ``gimbal`` overlays
``[camera] mount = "gimbal"`` (the 2-axis stabilised gimbal, sitl/gimbal.py); an unknown mount
is refused with the known ones.
"""

from __future__ import annotations

import csv
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.intercept import InterceptConfig, top_speed_m_s, usable_tilt_rad

BASE_MISSION = Path(__file__).resolve().parent / "turn-10ms.toml"
SPEEDS_M_S = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0)
TURN_RATES_RAD_S = (0.0, 0.1, 0.2, 0.3, 0.4)
MOUNTS = ("fixed", "gimbal")
#: from the mission's start to the OFFBOARD hand-over (arming, PX4's take-off, its loiter; 7.9 s on
#: the paper airframe): the deck's lead at the start of the chase is its speed times this
HANDOVER_S = 10.0
MAX_DURATION_S = 240.0
ACCEPT_PAD_M, ACCEPT_VZ_M_S, ACCEPT_VH_M_S, ACCEPT_TILT_DEG = 0.15, 0.5, 0.3, 35.0


@dataclass(frozen=True, slots=True)
class Cell:
    speed_m_s: float
    turn_rate_rad_s: float

    @property
    def name(self) -> str:
        return f"v{self.speed_m_s:g}-r{self.turn_rate_rad_s:g}"


def required_force_ratio(
    cfg: InterceptConfig, mass_kg: float, cell: Cell, gravity_m_s2: float = 9.8
) -> float:
    """The horizontal specific force the cell needs over the most the airframe can give (> 1: cannot)."""
    v, r = cell.speed_m_s, cell.turn_rate_rad_s
    drag = (cfg.drag_linear_n_per_m_s * v + cfg.drag_quadratic_n_per_m2_s2 * v * v) / mass_kg
    need = math.hypot(v * r, drag)
    return need / (gravity_m_s2 * math.tan(usable_tilt_rad(cfg)))


def feasible(cfg: InterceptConfig, mass_kg: float, cell: Cell) -> bool:
    return required_force_ratio(cfg, mass_kg, cell) <= 1.0


def chase_s(cfg: InterceptConfig, mass_kg: float, cell: Cell) -> float | None:
    """How long closing the deck's hand-over lead takes at the intercept's cruise (straight line: a
    turning deck is met sooner, across its circle); None when the deck is as fast as the cruise."""
    v_c = cfg.cruise_fraction * top_speed_m_s(cfg, mass_kg)
    v = cell.speed_m_s
    return None if v >= v_c else v * HANDOVER_S / (v_c - v)


def cell_duration_s(base_s: float, cfg: InterceptConfig, mass_kg: float, cell: Cell) -> float:
    chase = chase_s(cfg, mass_kg, cell)
    return base_s if chase is None else min(MAX_DURATION_S, base_s + chase)


def flyable(cfg: InterceptConfig, mass_kg: float, cell: Cell) -> bool:
    """Within the airframe and not outrunning the intercept: the cells worth a flight (the others
    are marked from the physics, X or O, unless ``--fly-all``)."""
    return feasible(cfg, mass_kg, cell) and chase_s(cfg, mass_kg, cell) is not None


def accepted(s: dict[str, Any]) -> bool:
    """LANDED within the acceptance bounds of issue 10 (the touchdown's tilt)."""
    if s.get("outcome") != "LANDED" or s.get("pad_distance_m") is None:
        return False
    tilt = s.get("touchdown_tilt_deg")
    return (
        s["pad_distance_m"] <= ACCEPT_PAD_M
        and abs(s.get("touchdown_v_z_m_s") or 0.0) <= ACCEPT_VZ_M_S
        and (s.get("touchdown_v_h_m_s") or 0.0) <= ACCEPT_VH_M_S
        and (tilt is None or tilt <= ACCEPT_TILT_DEG)
    )


def cell_patch(cell: Cell, duration_s: float) -> dict[str, Any]:
    return {
        "mission": {"duration_s": duration_s},
        "platform": {
            "trajectory": "turn",
            "speed_m_s": cell.speed_m_s,
            "yaw_rate_rad_s": cell.turn_rate_rad_s,
        },
    }


def mount_patch(mount: str) -> dict[str, Any]:
    """The mission overlay of a camera mount (nothing for the mission's own, fixed, camera)."""
    return {} if mount == "fixed" else {"camera": {"mount": mount}}


def envelope_specs(
    cells: Sequence[Cell],
    controllers: Sequence[str],
    mounts: Sequence[str],
    seeds: Sequence[int],
    mass_kg: float,
) -> list:
    from missions.campaign import FlightSpec

    for m in mounts:
        if m not in MOUNTS:
            raise ValueError(f"--mount {m!r}: unknown camera mount (known: {', '.join(MOUNTS)})")
    from missionfile import loads

    text = BASE_MISSION.read_text(encoding="utf-8")
    base_s = float(loads(text, str(BASE_MISSION)).doc["mission"]["duration_s"])
    cfg = InterceptConfig()
    specs = []
    for cell in cells:
        for c in controllers:
            for m in mounts:
                for s in seeds:
                    specs.append(
                        FlightSpec(
                            mission=BASE_MISSION.stem,
                            mission_source=str(BASE_MISSION),
                            mission_text=text,
                            controller=c,
                            seed=s,
                            patch={
                                **cell_patch(cell, cell_duration_s(base_s, cfg, mass_kg, cell)),
                                **mount_patch(m),
                            },
                            scenario=f"{cell.name}-{m}",
                        )
                    )
    return specs


def tabulate(
    summaries: Sequence[dict[str, Any]],
    cells: Sequence[Cell],
    mass_kg: float,
    unflown: Sequence[tuple[Cell, str, str]] = (),
) -> list[dict[str, Any]]:
    """One row per (cell, controller, mount): landed share, median pad error, feasibility; the
    ``unflown`` (cell, controller, mount) get a row with no flight (landed_share None)."""
    cfg = InterceptConfig()
    rows = []
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for s in summaries:
        scen = s.get("scenario", "")
        cell_name, _, mount = scen.rpartition("-")
        groups.setdefault((cell_name, s.get("controller", "?"), mount), []).append(s)

    def cell_row(cell: Cell, controller: str, mount: str) -> dict[str, Any]:
        """The cell's columns and what the physics says of it."""
        return {
            "speed_m_s": cell.speed_m_s, "turn_rate_rad_s": cell.turn_rate_rad_s, "controller": controller,
            "mount": mount, "force_ratio": round(required_force_ratio(cfg, mass_kg, cell), 3),
            "feasible": feasible(cfg, mass_kg, cell), "caught": chase_s(cfg, mass_kg, cell) is not None,
        }  # fmt: skip

    for cell, controller, mount in unflown:
        rows.append({**cell_row(cell, controller, mount), "flights": 0, "landed_share": None,
                     "median_pad_m": None, "outcomes": ""})  # fmt: skip
    for (cell_name, controller, mount), group in sorted(groups.items()):
        cell = next(c for c in cells if c.name == cell_name)
        pads = [
            g["pad_distance_m"]
            for g in group
            if g.get("outcome") == "LANDED" and g.get("pad_distance_m") is not None
        ]
        rows.append({
            **cell_row(cell, controller, mount), "flights": len(group),
            "landed_share": sum(accepted(g) for g in group) / len(group),
            "median_pad_m": statistics.median(pads) if pads else None,
            "outcomes": " ".join(sorted(g.get("outcome", "?") for g in group)),
        })  # fmt: skip
    return rows


def write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    cols = ["speed_m_s", "turn_rate_rad_s", "controller", "mount", "flights", "landed_share", "median_pad_m",
            "outcomes", "force_ratio", "feasible", "caught"]  # fmt: skip
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow(r)


def draw(path: Path, rows: Sequence[dict[str, Any]], speeds: Sequence[float], rates: Sequence[float]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    panels = sorted({(r["controller"], r["mount"]) for r in rows})
    fig, axes = plt.subplots(len(panels), 2, figsize=(10, 3.6 * len(panels)), squeeze=False)
    for i, (ctl, mount) in enumerate(panels):
        share = np.full((len(rates), len(speeds)), np.nan)
        pad = np.full((len(rates), len(speeds)), np.nan)
        infeasible = np.zeros((len(rates), len(speeds)), bool)
        outrun = np.zeros((len(rates), len(speeds)), bool)
        for r in rows:
            if (r["controller"], r["mount"]) != (ctl, mount):
                continue
            j, k = rates.index(r["turn_rate_rad_s"]), speeds.index(r["speed_m_s"])
            share[j, k] = r["landed_share"] if r["landed_share"] is not None else np.nan
            pad[j, k] = r["median_pad_m"] if r["median_pad_m"] is not None else np.nan
            infeasible[j, k] = not r["feasible"]
            outrun[j, k] = not r.get("caught", True)
        for ax, data, title, cmap, vmax in (
            (axes[i][0], share, "landed within bounds (share of seeds)", "RdYlGn", 1.0),
            (axes[i][1], pad, "median pad error (m)", "viridis_r", 0.15),
        ):
            im = ax.imshow(data, origin="lower", aspect="auto", cmap=cmap, vmin=0.0, vmax=vmax,
                           extent=(-0.5, len(speeds) - 0.5, -0.5, len(rates) - 0.5))  # fmt: skip
            for j in range(len(rates)):
                for k in range(len(speeds)):
                    if infeasible[j, k]:
                        ax.text(k, j, "X", ha="center", va="center", color="black", fontsize=12)
                    elif outrun[j, k]:
                        ax.text(k, j, "O", ha="center", va="center", color="black", fontsize=12)
                    elif not np.isnan(data[j, k]):
                        ax.text(k, j, f"{data[j, k]:.2f}", ha="center", va="center", fontsize=7)
            ax.set_xticks(range(len(speeds)), [f"{v:g}" for v in speeds])
            ax.set_yticks(range(len(rates)), [f"{r:g}" for r in rates])
            ax.set_xlabel("platform speed (m/s)")
            ax.set_ylabel("turn rate (rad/s)")
            ax.set_title(
                f"{ctl}, {mount} camera: {title}\nX: beyond the airframe (thrust, tilt, drag); "
                "O: outruns the intercept's cruise",
                fontsize=9,
            )
            fig.colorbar(im, ax=ax)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_envelope(
    out: Path,
    speeds: Sequence[float] = SPEEDS_M_S,
    rates: Sequence[float] = TURN_RATES_RAD_S,
    controllers: Sequence[str] = ("paper", "baseline"),
    mounts: Sequence[str] = MOUNTS,
    seeds: Sequence[int] = (1,),
    workers: int | None = None,
    *,
    resume: bool = False,
    fly_all: bool = False,
) -> list[dict[str, Any]]:
    from missionfile import load
    from missions.campaign import run_campaign
    from sitl.config import load_physics

    cells = [Cell(v, r) for r in rates for v in speeds]
    mass = load_physics(load(BASE_MISSION)).vehicle.mass_kg
    cfg = InterceptConfig()
    flown = cells if fly_all else [c for c in cells if flyable(cfg, mass, c)]
    unflown = [(c, ctl, m) for c in cells if c not in flown for ctl in controllers for m in mounts]
    specs = envelope_specs(flown, controllers, mounts, seeds, mass)
    result = run_campaign(specs, out, workers=workers, resume=resume, figures=False)
    rows = tabulate(result.summaries, cells, mass, unflown)
    write_csv(out / "envelope.csv", rows)
    draw(out / "envelope.png", rows, list(speeds), list(rates))
    return rows
