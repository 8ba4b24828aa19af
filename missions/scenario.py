"""The ``[mission]`` table: what a run is called, its seed and how long it may last."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from missionfile import Mission, bind, load


@dataclass(frozen=True, slots=True)
class Scenario:
    name: str = "unnamed"
    seed: int = 1
    duration_s: float = 45.0  # sim time after which the run is a TIMEOUT
    description: str = ""
    expect: str = (
        "LANDED"  # the outcome that counts as a pass: LANDED, or TIMEOUT for a mission that must not land
    )

    def __post_init__(self) -> None:
        if not self.duration_s > 0:
            raise ValueError(f"duration_s must be > 0 (got {self.duration_s})")
        if self.expect not in ("LANDED", "TIMEOUT", "ABORTED"):
            raise ValueError(f"expect must be LANDED, TIMEOUT or ABORTED (got {self.expect!r})")


def scenario_of(mission: Mission) -> Scenario:
    return bind(mission, "mission", Scenario)


def load_scenario(path: Path | str) -> Scenario:
    return scenario_of(load(path))
