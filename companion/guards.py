"""Divergence guards of the flight core: leave the envelope -> abort (climb and hold).

Pure. ``guards_step(cfg, state, view)`` is called on every control step after the supervisor;
when a guard trips, the flight core enters phase ABORT (the guidance climbs to the top of the
sphere, the daemon hands the vehicle to the autopilot's ``abort_action``, AUTO.LOITER by default,
which brakes and holds). Each guard needs its condition to hold for a while, so that one noisy
sample cannot abort a landing:

- tilt: the measured tilt arccos(cos(roll) cos(pitch)) above ``tilt_max_deg`` for ``tilt_hold_s``
  (the controllers limit their demand to 35 deg; 50 deg held is a loop that has lost control);
- descent rate: the vehicle sinking faster than ``descent_rate_max_m_s`` (NED v_z, ground frame)
  for ``descent_hold_s`` while more than ``descent_guard_height_m`` above the deck (the paper's
  descent is 0.6 m/s relative to a deck that does not climb or fall);
- tracking error: |p_Q - p_t| above ``tracking_error_max_m`` for ``tracking_hold_s`` in the vision
  phases (HOMING, ORBIT, DESCENT: there the error is centimetres; metres mean divergence).

``enabled = false`` switches them off (experiments with the printed controller, docs/PAPER-MAP.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from missionfile import checks


@dataclass(frozen=True, slots=True)
class GuardConfig:
    """``[companion.guards]``"""

    enabled: bool = True
    tilt_max_deg: float = 50.0
    tilt_hold_s: float = 0.3
    descent_rate_max_m_s: float = 2.0
    descent_hold_s: float = 0.3
    descent_guard_height_m: float = 0.3
    tracking_error_max_m: float = 3.0
    tracking_hold_s: float = 1.0

    def __post_init__(self) -> None:
        checks.in_interval("tilt_max_deg", self.tilt_max_deg, 0.0, 180.0)
        checks.positive_fields(self, "descent_rate_max_m_s", "tracking_error_max_m")
        checks.non_negative_fields(
            self, "tilt_hold_s", "descent_hold_s", "tracking_hold_s", "descent_guard_height_m", finite=True
        )


@dataclass(frozen=True, slots=True)
class GuardView:
    """What the guards see of one step."""

    t_s: float
    euler_rad: tuple[float, float, float]
    v_down_m_s: float  # NED v_z of the vehicle
    height_above_deck_m: float  # CoG above the deck (observer); inf when unknown
    tracking_error_m: float  # |p_Q - p_t| of the previous step
    tracking: bool  # in a vision phase (the tracking-error guard applies)


@dataclass(frozen=True, slots=True)
class GuardState:
    tilt_since_s: float | None = None
    descent_since_s: float | None = None
    tracking_since_s: float | None = None
    tripped: str = ""  # why, once a guard has tripped ("" while none has)


def _since(cond: bool, since: float | None, t_s: float) -> float | None:
    if not cond:
        return None
    return t_s if since is None else since


def guards_step(cfg: GuardConfig, st: GuardState, v: GuardView) -> GuardState:
    """Advance the guards; ``tripped`` names the first one that held its condition long enough."""
    if not cfg.enabled or st.tripped:
        return st
    t = v.t_s
    roll, pitch, _ = v.euler_rad
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch)))))
    tilt_since = _since(tilt > cfg.tilt_max_deg, st.tilt_since_s, t)
    sinking = v.v_down_m_s > cfg.descent_rate_max_m_s and v.height_above_deck_m > cfg.descent_guard_height_m
    desc_since = _since(sinking, st.descent_since_s, t)
    track_since = _since(v.tracking and v.tracking_error_m > cfg.tracking_error_max_m, st.tracking_since_s, t)
    why = ""
    if tilt_since is not None and t - tilt_since >= cfg.tilt_hold_s:
        why = f"tilt {tilt:.0f} deg above {cfg.tilt_max_deg:g} deg for {t - tilt_since:.2f} s"
    elif desc_since is not None and t - desc_since >= cfg.descent_hold_s:
        why = f"sinking at {v.v_down_m_s:.2f} m/s (limit {cfg.descent_rate_max_m_s:g}) for {t - desc_since:.2f} s"
    elif track_since is not None and t - track_since >= cfg.tracking_hold_s:
        why = (
            f"tracking error {v.tracking_error_m:.2f} m above {cfg.tracking_error_max_m:g} m "
            f"for {t - track_since:.2f} s"
        )
    if (tilt_since, desc_since, track_since, why) == (
        st.tilt_since_s, st.descent_since_s, st.tracking_since_s, st.tripped
    ):  # fmt: skip
        return st
    return GuardState(tilt_since, desc_since, track_since, why)
