"""``[camera] mount`` and ``[camera.gimbal]``: how the SITL's camera is carried.

``mount = "fixed"`` (the default) bolts the camera to the body (``[camera] mounting_rpy_deg``);
``mount = "gimbal"`` carries it on the 2-axis stabilised gimbal of :mod:`sitl.gimbal`, which is
then on the wire as the gimbal device 1/154 (:mod:`sitl.gimbal_device`). The gimbal's limits are
hardware (joint) angles relative to the body, as GIMBAL_DEVICE_INFORMATION reports them: roll
about the body's forward axis (outer joint), pitch about the rolled right axis (inner joint);
pitch -90 deg looks straight down, 0 along the body's forward axis.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass


class Mount(enum.Enum):
    """How the camera is carried (``[camera] mount``)."""

    FIXED = "fixed"
    GIMBAL = "gimbal"


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


@dataclass(frozen=True, slots=True)
class GimbalConfig:
    """``[camera.gimbal]``: joint limits, slew-rate limit, response time, status rate.

    ``tau_s`` is the time constant of each joint's first-order response to its target; the
    joint's speed is capped at ``rate_limit_deg_s``. ``status_rate_hz`` is the rate of
    GIMBAL_DEVICE_ATTITUDE_STATUS (>= 30 Hz, the rate the companion interpolates between).
    """

    roll_min_deg: float = -45.0
    roll_max_deg: float = 45.0
    pitch_min_deg: float = -135.0
    pitch_max_deg: float = 30.0
    rate_limit_deg_s: float = 180.0
    tau_s: float = 0.03
    status_rate_hz: float = 50.0

    def __post_init__(self) -> None:
        for name in ("roll_min_deg", "roll_max_deg", "pitch_min_deg", "pitch_max_deg"):
            v = getattr(self, name)
            _check(math.isfinite(v) and -180.0 <= v <= 180.0, f"{name} must be in [-180, 180] deg (got {v})")
        _check(
            self.roll_min_deg < 0.0 < self.roll_max_deg,
            f"roll_min_deg < 0 < roll_max_deg (got {self.roll_min_deg}, {self.roll_max_deg})",
        )
        _check(
            self.pitch_min_deg <= -90.0 <= self.pitch_max_deg,
            "the pitch range must include -90 deg (looking down): "
            f"got [{self.pitch_min_deg}, {self.pitch_max_deg}]",
        )
        _check(
            math.isfinite(self.rate_limit_deg_s) and 1.0 <= self.rate_limit_deg_s <= 2000.0,
            f"rate_limit_deg_s must be in [1, 2000] (got {self.rate_limit_deg_s})",
        )
        _check(
            math.isfinite(self.tau_s) and 0.0 <= self.tau_s <= 1.0,
            f"tau_s must be in [0, 1] s (got {self.tau_s})",
        )
        _check(
            math.isfinite(self.status_rate_hz) and 30.0 <= self.status_rate_hz <= 200.0,
            f"status_rate_hz must be in [30, 200] (got {self.status_rate_hz})",
        )

    @property
    def roll_limits_rad(self) -> tuple[float, float]:
        return math.radians(self.roll_min_deg), math.radians(self.roll_max_deg)

    @property
    def pitch_limits_rad(self) -> tuple[float, float]:
        return math.radians(self.pitch_min_deg), math.radians(self.pitch_max_deg)

    @property
    def rate_limit_rad_s(self) -> float:
        return math.radians(self.rate_limit_deg_s)
