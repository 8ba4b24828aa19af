"""``[companion.vision]``: what the companion knows about its camera and the landing pad.

The pad layout must match what is painted on the deck (the SITL's ``[camera.pad]``); the
intrinsics come from the camera's CAMERA_INFORMATION unless ``[companion.vision.intrinsics]``
overrides them (a real camera with a calibration, distortion included); the mounting is the
camera's rotation and offset in the FRD body frame. Angles are in degrees only where the key
says ``_deg``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from missionfile import Mission, bind

Vec3 = tuple[float, float, float]

DICTIONARIES = ("DICT_4X4_50", "DICT_5X5_50", "DICT_6X6_50", "DICT_APRILTAG_36h11")


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


class GimbalPointing(enum.Enum):
    """Where the companion points a gimbal-carried camera (companion/gimbal_pointing.py)."""

    DOWN = "down"  # straight down; the sphere's view pole vertical
    POLE = "pole"  # along the thrust-aligned view pole (companion/guidance.py), as a fixed camera would look


class FixSource(enum.Enum):
    """Which relative position goes to the flight core as the VisionFix."""

    EQ6 = "eq6"  # (6) with h = rangefinder and marker (PnP) heights fused by variance (default)
    EQ6_RANGE = "eq6-range"  # (6) with the rangefinder's h alone, as the paper has it
    PNP = "pnp"  # the marker's full pose from its known size


@dataclass(frozen=True, slots=True)
class PadLayout:
    """``[companion.vision.pad]``: the nested markers, concentric with the deck top centre."""

    dictionary: str = "DICT_5X5_50"
    outer_id: int = 0
    outer_size_m: float = 1.4
    inner_id: int = 3
    inner_size_m: float = 0.14

    def __post_init__(self) -> None:
        _check(
            self.dictionary in DICTIONARIES,
            f"dictionary must be one of {DICTIONARIES} (got {self.dictionary!r})",
        )
        _check(self.outer_id != self.inner_id, "outer_id and inner_id must differ")
        _check(min(self.outer_id, self.inner_id) >= 0, "marker ids must be >= 0")
        for name in ("outer_size_m", "inner_size_m"):
            v = getattr(self, name)
            _check(math.isfinite(v) and v > 0, f"{name} must be > 0 (got {v})")

    def size_of(self, marker_id: int) -> float | None:
        if marker_id == self.outer_id:
            return self.outer_size_m
        if marker_id == self.inner_id:
            return self.inner_size_m
        return None


@dataclass(frozen=True, slots=True)
class CameraIntrinsics:
    """``[companion.vision.intrinsics]``: pinhole K in pixels (OpenCV), optional distortion."""

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int
    distortion: tuple[float, ...] = ()  # OpenCV order (k1, k2, p1, p2[, k3...]); empty = none

    def __post_init__(self) -> None:
        _check(
            self.fx_px > 0 and self.fy_px > 0, f"fx_px and fy_px must be > 0 (got {self.fx_px}, {self.fy_px})"
        )
        _check(self.width_px > 0 and self.height_px > 0, "width_px and height_px must be > 0")
        _check(
            0 <= self.cx_px < self.width_px and 0 <= self.cy_px < self.height_px,
            "the principal point must lie inside the image",
        )
        _check(
            len(self.distortion) in (0, 4, 5, 8),
            f"distortion needs 0, 4, 5 or 8 terms (got {len(self.distortion)})",
        )


@dataclass(frozen=True, slots=True)
class VisionConfig:
    """``[companion.vision]``: pad, camera and the acceptance thresholds of the vision pipeline.

    - ``mounting_rpy_deg``/``offset_frd_m``: the camera's extra rotation (ZYX, body axes) on
      top of the nominal down-looking mount R_B^C = [[0,-1,0],[1,0,0],[0,0,1]], and its offset
      from the body origin (where the rangefinder is assumed to be).
    - ``deck_height_m``: deck top above the ground, used to recognise a rangefinder reading
      taken off the deck edge (the range then jumps by this much).
    - ``fix_source``: ``eq6`` (default: (6) with the rangefinder's and the marker's heights
      fused), ``eq6-range`` ((6) with the rangefinder alone, as printed) or ``pnp``; (6) and
      PnP are computed and logged side by side. ``range_sigma_m`` (the rangefinder's noise)
      and ``corner_sigma_px`` (marker corner noise) weight the fusion.
    - ``min_h_uv``: (6) is refused below this ray inclination (docs/PAPER-MAP.md D28: 0.5).
    - ``attitude_max_gap_s``: largest gap between the two ATTITUDE samples used to interpolate
      the exposure attitude; ``range_max_age_s``: oldest rangefinder sample usable at exposure;
      ``max_wait_s``: how long a detection waits for the attitude after its exposure.
    - ``min_marker_px``: markers smaller than this (side) are not searched for.
    - ``threshold_window_px``: the adaptive-threshold window of the detector (odd, >= 3).
    - ``max_frame_bytes``: larger announced frames are refused unreassembled.
    - ``camera_system_id``/``camera_component_id``: whose images to take.
    - ``gimbal_pointing``: ``down`` (the camera held straight down, the view pole vertical) or
      ``pole`` (the camera pointed along the thrust-aligned view pole, the pole kept).
    - ``gimbal_look_ahead``: with the camera on a gimbal (learnt from the wire), pitch it up
      towards the platform while searching, at most ``look_ahead_max_deg`` from straight down,
      re-commanded when the wanted pitch moves by ``look_ahead_step_deg``
      (companion/gimbal_pointing.py); off: the gimbal is left looking down.
    """

    pad: PadLayout = field(default_factory=PadLayout)
    intrinsics: CameraIntrinsics | None = None
    mounting_rpy_deg: Vec3 = (0.0, 0.0, 0.0)
    offset_frd_m: Vec3 = (0.0, 0.0, 0.0)
    deck_height_m: float = 1.5
    fix_source: FixSource = FixSource.EQ6
    range_sigma_m: float = 0.09
    corner_sigma_px: float = 0.5
    min_h_uv: float = 0.5
    attitude_max_gap_s: float = 0.1
    range_max_age_s: float = 0.15
    max_wait_s: float = 0.3
    min_marker_px: float = 12.0
    threshold_window_px: int = 13
    max_frame_bytes: int = 1_000_000
    camera_system_id: int = 1
    camera_component_id: int = 100
    gimbal_pointing: GimbalPointing = GimbalPointing.DOWN
    gimbal_look_ahead: bool = False
    look_ahead_max_deg: float = 45.0
    look_ahead_step_deg: float = 1.0

    def __post_init__(self) -> None:
        _check(
            all(math.isfinite(a) and abs(a) <= 180 for a in self.mounting_rpy_deg),
            f"mounting_rpy_deg must be finite angles in [-180, 180] (got {self.mounting_rpy_deg})",
        )
        _check(
            all(math.isfinite(a) and abs(a) <= 1.0 for a in self.offset_frd_m),
            f"offset_frd_m must be within 1 m of the body origin (got {self.offset_frd_m})",
        )
        for name in (
            "deck_height_m",
            "range_sigma_m",
            "corner_sigma_px",
            "attitude_max_gap_s",
            "range_max_age_s",
        ):
            v = getattr(self, name)
            _check(v > 0, f"{name} must be > 0 (got {v})")
        _check(0.0 < self.min_h_uv <= 1.0, f"min_h_uv must be in (0, 1] (got {self.min_h_uv})")
        _check(0.0 <= self.max_wait_s <= 2.0, f"max_wait_s must be in [0, 2] s (got {self.max_wait_s})")
        _check(
            4.0 <= self.min_marker_px <= 200.0,
            f"min_marker_px must be in [4, 200] (got {self.min_marker_px})",
        )
        _check(
            self.threshold_window_px >= 3 and self.threshold_window_px % 2 == 1,
            f"threshold_window_px must be odd and >= 3 (got {self.threshold_window_px})",
        )
        _check(self.max_frame_bytes >= 1024, f"max_frame_bytes must be >= 1024 (got {self.max_frame_bytes})")
        _check(
            0.0 <= self.look_ahead_max_deg <= 60.0,
            f"look_ahead_max_deg must be in [0, 60] (got {self.look_ahead_max_deg})",
        )
        _check(
            0.0 < self.look_ahead_step_deg <= 10.0,
            f"look_ahead_step_deg must be in (0, 10] (got {self.look_ahead_step_deg})",
        )


def load_vision_config(mission: Mission | None) -> VisionConfig:
    """Bind ``[companion.vision]`` (and its ``pad`` and ``intrinsics`` sub-tables)."""
    return bind(mission, "companion.vision", VisionConfig)
