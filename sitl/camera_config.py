"""``[camera]``: the SITL's downward camera (component 1/100) and the landing pad it sees.

The defaults are ``missions/paper.toml``'s values. Angles are in degrees only where the key
says ``_deg``. The pad layout here is the SITL's (what is painted on the deck); the companion
has its own copy in ``[companion.vision]`` (the wire is the contract: neither side imports the
other), and the two must agree for the pad to be recognised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from missionfile import Mission, bind
from sitl.gimbal_config import GimbalConfig, Mount

Vec3 = tuple[float, float, float]

#: ArUco dictionaries the pad may use (cv2.aruco names).
DICTIONARIES = ("DICT_4X4_50", "DICT_5X5_50", "DICT_6X6_50", "DICT_APRILTAG_36h11")


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


@dataclass(frozen=True, slots=True)
class PadConfig:
    """``[camera.pad]``: the fiducial pad painted at the deck top centre.

    A large ArUco marker (``outer_*``) whose centre cell holds a small one (``inner_*``), so the
    pad is detectable from about 10 m (the outer one, ~45 px wide) down to about 0.2 m (the
    inner one fills the image). Both markers are concentric with the deck top centre, the
    platform's reference point p_R, and their top edge points along the platform's heading.
    ``quiet_zone_cells``: white border around the outer marker, in marker cells.
    """

    dictionary: str = "DICT_5X5_50"
    outer_id: int = 0
    outer_size_m: float = 1.4
    inner_id: int = 3
    inner_size_m: float = 0.14
    quiet_zone_cells: float = 1.0

    def __post_init__(self) -> None:
        _check(
            self.dictionary in DICTIONARIES,
            f"dictionary must be one of {DICTIONARIES} (got {self.dictionary!r})",
        )
        _check(0 <= self.outer_id < 50 and 0 <= self.inner_id < 50, "marker ids must be in [0, 50)")
        _check(self.outer_id != self.inner_id, "outer_id and inner_id must differ")
        _check(
            math.isfinite(self.outer_size_m) and self.outer_size_m > 0,
            f"outer_size_m must be > 0 (got {self.outer_size_m})",
        )
        _check(
            math.isfinite(self.inner_size_m) and self.inner_size_m > 0,
            f"inner_size_m must be > 0 (got {self.inner_size_m})",
        )
        _check(self.quiet_zone_cells >= 0.5, f"quiet_zone_cells must be >= 0.5 (got {self.quiet_zone_cells})")

    @property
    def cells(self) -> int:
        """Cells per side of a marker, border included (5X5 -> 7)."""
        return {"DICT_4X4_50": 6, "DICT_5X5_50": 7, "DICT_6X6_50": 8, "DICT_APRILTAG_36h11": 8}[
            self.dictionary
        ]


@dataclass(frozen=True, slots=True)
class CameraConfig:
    """``[camera]``: pinhole camera looking down from the body origin, image top = body forward.

    Intrinsics: fx = fy = (width/2) / tan(hfov/2), principal point at the image centre
    ((w-1)/2, (h-1)/2) in OpenCV pixel coordinates (pixel centres at integers), no distortion.
    Mounting: the nominal R_B^C = [[0,-1,0],[1,0,0],[0,0,1]] (docs/PAPER-MAP.md, section 1), turned by
    ``mounting_rpy_deg`` (roll, pitch, yaw about the body axes, ZYX) and offset by
    ``offset_frd_m`` from the body origin. ``latency_s`` is exposure-to-send; a frame is lost
    with ``drop_probability`` (its trigger number is skipped). ``noise_sigma`` is the standard
    deviation of the additive Gaussian image noise in grey levels. ``pixel_pitch_mm`` only sets
    the physical sensor size reported in CAMERA_INFORMATION. ``mount``: ``"fixed"`` (the body
    mounting above) or ``"gimbal"`` (the 2-axis stabilised gimbal of ``[camera.gimbal]``,
    sitl/gimbal.py, which replaces the mounting rotation: ``mounting_rpy_deg`` must then be zero;
    the offset is the gimbal's centre).
    """

    rate_hz: float = 30.0
    width_px: int = 640
    height_px: int = 480
    hfov_deg: float = 90.0
    latency_s: float = 0.03
    drop_probability: float = 0.0
    jpeg_quality: int = 40
    noise_sigma: float = 2.0
    mounting_rpy_deg: Vec3 = (0.0, 0.0, 0.0)
    offset_frd_m: Vec3 = (0.0, 0.0, 0.0)
    pixel_pitch_mm: float = 0.003
    pad: PadConfig = field(default_factory=PadConfig)
    mount: Mount = Mount.FIXED
    gimbal: GimbalConfig = field(default_factory=GimbalConfig)

    def __post_init__(self) -> None:
        _check(
            0 < self.rate_hz <= 120 and math.isfinite(self.rate_hz),
            f"rate_hz must be in (0, 120] (got {self.rate_hz})",
        )
        _check(16 <= self.width_px <= 4096, f"width_px must be in [16, 4096] (got {self.width_px})")
        _check(16 <= self.height_px <= 4096, f"height_px must be in [16, 4096] (got {self.height_px})")
        _check(10.0 <= self.hfov_deg <= 150.0, f"hfov_deg must be in [10, 150] (got {self.hfov_deg})")
        _check(0.0 <= self.latency_s <= 1.0, f"latency_s must be in [0, 1] s (got {self.latency_s})")
        _check(
            0.0 <= self.drop_probability <= 1.0,
            f"drop_probability must be in [0, 1] (got {self.drop_probability})",
        )
        _check(1 <= self.jpeg_quality <= 100, f"jpeg_quality must be in [1, 100] (got {self.jpeg_quality})")
        _check(
            0.0 <= self.noise_sigma <= 50.0,
            f"noise_sigma must be in [0, 50] grey levels (got {self.noise_sigma})",
        )
        _check(
            all(math.isfinite(a) and abs(a) <= 180.0 for a in self.mounting_rpy_deg),
            f"mounting_rpy_deg must be finite angles in [-180, 180] (got {self.mounting_rpy_deg})",
        )
        _check(
            all(math.isfinite(a) and abs(a) <= 1.0 for a in self.offset_frd_m),
            f"offset_frd_m must be within 1 m of the body origin (got {self.offset_frd_m})",
        )
        _check(
            0.0 < self.pixel_pitch_mm < 1.0, f"pixel_pitch_mm must be in (0, 1) (got {self.pixel_pitch_mm})"
        )
        _check(
            self.pad.inner_size_m <= 0.8 * self.pad.outer_size_m / self.pad.cells,
            f"pad.inner_size_m must fit in the outer marker's centre cell (<= {0.8 * self.pad.outer_size_m / self.pad.cells:.3f} m)",
        )
        _check(
            self.mount is Mount.FIXED or not any(self.mounting_rpy_deg),
            f'mounting_rpy_deg must be zero with mount = "gimbal" (got {self.mounting_rpy_deg})',
        )

    @property
    def fx_px(self) -> float:
        return 0.5 * self.width_px / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


def load_camera_config(mission: Mission | None) -> CameraConfig:
    """Bind ``[camera]`` (and ``[camera.pad]``) of a mission file; errors name the file and key."""
    return bind(mission, "camera", CameraConfig)
