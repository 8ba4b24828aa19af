"""A gentle OFFBOARD entry: the flight envelope opens over the first seconds (docs/GAINS.md).

At the hand-over the vehicle hovers where AUTO.TAKEOFF left it, metres from the rendezvous point.
A full-gain start there demands the full tilt at once; through a slow rate loop that overshoots
(the real-PX4 flight of issue 8 tilted to 72 deg). So the controllers see an envelope factor

    e(t) = e0 + (1 - e0) min(1, (t - t_entry) / ramp_s),   e0 = tan(tilt_start) / tan(tilt_max)   (E1)

that scales, from the entry on: tan of the tilt limit, the body-rate limit, the slew (acceleration)
limits of mu* and the speed caps (homing.py, baseline.py read ``TrackingReference.envelope``).
The reference velocity already starts at the vehicle's own (homing.py's slew limit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class EntryConfig:
    """``[companion.entry]``"""

    ramp_s: float = 7.0  # fully open this long after the entry (at 3 s: 22 deg of a 35 deg limit)
    tilt_start_deg: float = 10.0  # tilt limit at the entry (the full one is the controller's)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.ramp_s) and self.ramp_s >= 0.0):
            raise ValueError(f"ramp_s must be >= 0 (got {self.ramp_s})")
        if not 0.0 < self.tilt_start_deg < 90.0:
            raise ValueError(f"tilt_start_deg must be in (0, 90) (got {self.tilt_start_deg})")


def envelope(cfg: EntryConfig, tilt_max_deg: float, t_since_entry_s: float) -> float:
    """(E1): the envelope factor in (0, 1] at ``t_since_entry_s`` after the entry."""
    if cfg.ramp_s <= 0.0 or t_since_entry_s >= cfg.ramp_s:
        return 1.0
    e0 = min(1.0, math.tan(math.radians(cfg.tilt_start_deg)) / math.tan(math.radians(tilt_max_deg)))
    frac = max(0.0, t_since_entry_s) / cfg.ramp_s
    return e0 + (1.0 - e0) * frac
