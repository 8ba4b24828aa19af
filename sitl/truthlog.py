"""The SITL's truth log: ``truth.csv`` (one row per control tick, 100 Hz) and ``events.jsonl``.

Ground truth for scoring, never sent to the companion (docs/CONTRACTS.md "Run folder").

``truth.csv`` columns (the header row carries the units in the names):

=====================================  =====================================================
``t_s``                                sim time of the row (s since boot)
``p_n_m, p_e_m, p_d_m``                vehicle CoG position, world NED (origin: deck top centre at t = 0)
``v_n_m_s, v_e_m_s, v_d_m_s``          vehicle inertial velocity, NED
``qw, qx, qy, qz``                     attitude quaternion, body FRD -> NED
``roll_rad, pitch_rad, yaw_rad``       ZYX Euler angles of that quaternion
``p_rad_s, q_rad_s, r_rad_s``          body rates, FRD
``thrust_n``                           collective rotor thrust (sum of the four rotors)
``rotor1_n .. rotor4_n``               rotor thrusts (PX4 quad_x numbering)
``thrust_cmd_n``                       collective thrust commanded at this tick
``plat_p_n_m, plat_p_e_m, plat_p_d_m`` platform reference point (deck top centre), NED
``plat_v_n_m_s .. plat_v_d_m_s``       platform velocity, NED
``plat_yaw_rad``                       platform heading
``chi``                                landing authorisation (0/1)
``mode``                               PX4 mode name (e.g. ``OFFBOARD``, ``AUTO.LOITER``)
``armed``                              0/1
``landed_state``                       MAV_LANDED_STATE name (``ON_GROUND``, ``IN_AIR``, ...)
``contact``                            surface the vehicle rests on: ``none``, ``ground``, ``deck``
=====================================  =====================================================

``events.jsonl``: one JSON object per line, ``{"t_s": ..., "kind": "...", ...}`` with kinds
``BOOT``, ``ARMED``, ``DISARMED``, ``MODE``, ``TOUCHDOWN``, ``CRASH``, ``LIFTOFF``, ``AUTH``,
``FAILSAFE``, ``BAD_INPUT`` (``what``), ``STOP`` (with the link counters).  Numbers are written
with 9 significant digits, so two identical runs give byte-identical files.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

COLUMNS: tuple[str, ...] = (
    "t_s",
    "p_n_m",
    "p_e_m",
    "p_d_m",
    "v_n_m_s",
    "v_e_m_s",
    "v_d_m_s",
    "qw",
    "qx",
    "qy",
    "qz",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "p_rad_s",
    "q_rad_s",
    "r_rad_s",
    "thrust_n",
    "rotor1_n",
    "rotor2_n",
    "rotor3_n",
    "rotor4_n",
    "thrust_cmd_n",
    "plat_p_n_m",
    "plat_p_e_m",
    "plat_p_d_m",
    "plat_v_n_m_s",
    "plat_v_e_m_s",
    "plat_v_d_m_s",
    "plat_yaw_rad",
    "chi",
    "mode",
    "armed",
    "landed_state",
    "contact",
)

#: Events of these kinds are capped (a flood of garbage must not fill the disk).
_CAPPED_KINDS = {"BAD_INPUT": 1000}


@dataclass(frozen=True, slots=True)
class TruthRow:
    """One row of truth.csv (see the module docstring for the meaning of each field)."""

    t_s: float
    p_ned_m: tuple[float, float, float]
    v_ned_m_s: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float]
    euler_rad: tuple[float, float, float]
    rate_frd_rad_s: tuple[float, float, float]
    rotor_thrust_n: tuple[float, float, float, float]
    thrust_cmd_n: float
    plat_p_ned_m: tuple[float, float, float]
    plat_v_ned_m_s: tuple[float, float, float]
    plat_yaw_rad: float
    chi: bool
    mode: str
    armed: bool
    landed_state: str
    contact: str


def _num(x: float) -> str:
    return f"{x:.9g}"


_NUM_FMT = ",".join(["%.9g"] * 30)  # the 30 numeric columns before chi


def format_row(row: TruthRow) -> str:
    """The CSV line of ``row`` (without newline)."""
    nums = (
        row.t_s,
        *row.p_ned_m,
        *row.v_ned_m_s,
        *row.q_wxyz,
        *row.euler_rad,
        *row.rate_frd_rad_s,
        sum(row.rotor_thrust_n),
        *row.rotor_thrust_n,
        row.thrust_cmd_n,
        *row.plat_p_ned_m,
        *row.plat_v_ned_m_s,
        row.plat_yaw_rad,
    )
    tail = ("1" if row.chi else "0", row.mode, "1" if row.armed else "0", row.landed_state, row.contact)
    return _NUM_FMT % nums + "," + ",".join(tail)


def _jsonable(value: Any) -> Any:
    if isinstance(value, float):
        return float(_num(value)) if math.isfinite(value) else str(value)
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (bool, int, str)) or value is None:
        return value
    return str(value)


def format_event(t_s: float, kind: str, data: Mapping[str, Any]) -> str:
    """The JSON line of an event (keys in insertion order after ``t_s`` and ``kind``)."""
    obj = {"t_s": _jsonable(float(t_s)), "kind": kind}
    obj.update({k: _jsonable(v) for k, v in data.items() if k not in ("t_s", "kind")})
    return json.dumps(obj, separators=(",", ":"))


class TruthLog:
    """Writes truth.csv and events.jsonl into a run folder (shell).

    Events are flushed as they happen, rows every :attr:`FLUSH_EVERY_ROWS` (0.25 s of sim time)
    and on close, so that a reader can follow the run.
    """

    FLUSH_EVERY_ROWS = 25

    def __init__(self, out_dir: str | Path) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._csv: TextIO = open(self.out_dir / "truth.csv", "w", encoding="utf-8", newline="\n")  # noqa: SIM115
        self._events: TextIO = open(self.out_dir / "events.jsonl", "w", encoding="utf-8", newline="\n")  # noqa: SIM115
        self._csv.write(",".join(COLUMNS) + "\n")
        self._counts: dict[str, int] = {}
        self._rows = 0
        self._closed = False

    def row(self, row: TruthRow) -> None:
        self._csv.write(format_row(row) + "\n")
        self._rows += 1
        if self._rows % self.FLUSH_EVERY_ROWS == 0:  # readers (the mission runner) follow the file
            self._csv.flush()

    def event(self, t_s: float, kind: str, **data: Any) -> None:
        n = self._counts.get(kind, 0) + 1
        self._counts[kind] = n
        cap = _CAPPED_KINDS.get(kind)
        if cap is not None and n > cap:
            return
        self._events.write(format_event(t_s, kind, data) + "\n")
        self._events.flush()

    @property
    def event_counts(self) -> dict[str, int]:
        return dict(self._counts)

    def flush(self) -> None:
        if not self._closed:
            self._csv.flush()
            self._events.flush()

    def close(self) -> None:
        if not self._closed:
            self._csv.close()
            self._events.close()
            self._closed = True
