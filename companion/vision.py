"""Vision front end: camera frames in, the relative position p of (6) out.

Pipeline per frame (``VisionFrontEnd``):

1. reassembly of the image stream (:mod:`companion.imagelink`) or a local camera
   (:mod:`companion.camera_source`), then JPEG decode to grey;
2. ArUco detection of the nested pad (:class:`PadDetector`): the largest visible pad marker is
   used (the inner one once it is big enough, the outer one from afar), searched first in a
   window around last frame's marker (:func:`search_window`), then in the whole frame;
3. its centre as the intersection of the marker's diagonals (the projective image of the
   square's centre, exact under perspective), undistorted into normalised camera coordinates
   through the intrinsics, then turned through the mounting R_B^C into the paper's camera
   convention (camera axes = body axes, f = 1) as (u, v) (:func:`paper_uv`);
4. the attitude at the exposure time, interpolated from the ATTITUDE stream (the fix waits
   for the first ATTITUDE at or after the exposure, so it is never extrapolated); and the
   camera's own attitude R_C^I at the exposure: the body's composed with the mounting R_B^C for
   a fixed camera, or, when the camera rides a gimbal (CAMERA_INFORMATION names its
   ``gimbal_device_id`` and that component has sent a HEARTBEAT as MAV_TYPE_GIMBAL), the
   gimbal's attitude from its GIMBAL_DEVICE_ATTITUDE_STATUS stream interpolated to the exposure
   (again waiting for the first status at or after it; :class:`GimbalTrack`);
5. the vertical relative height h from the rangefinder's slant range r (DISTANCE_SENSOR,
   downward): h = r cos(phi) cos(theta) at the range sample's own attitude (docs/PAPER-MAP.md
   D16), interpolated to the exposure time (or, with only a sample before it, carried there
   with the vertical speed of LOCAL_POSITION_NED); off the deck edge the ray hits the ground and r
   jumps by the deck height: the marker's PnP height says which surface was hit
   (:func:`deck_height`);
6. eq. (6), p = (h/h_uv) R_C^I [u, v, 1]^T (:func:`companion.measurements.relative_from_image`),
   corrected for the camera's offset from the body origin; and, side by side, the marker's full
   pose from its known size (PnP, IPPE_SQUARE). On a gimbal, (6) is evaluated in the frame
   R_C^I R_B^C,nominal^T (the camera as if it were bolted down in the nominal mount on a body
   with that attitude), so the paper's form with camera axes = body axes holds unchanged.

Which one the supervisor gets (``fix_source``): by default (6), with h the inverse-variance
mean of the rangefinder's height and the marker's PnP height (:func:`fuse_heights`). The two
heights fail in opposite places: a monocular PnP depth degrades as range^2 / (f * marker
size) (about 7 cm at 10 m on the outer marker, under 1 cm below 2 m), while the rangefinder is
range-independent but noisy (the paper's sigma_h = 9 cm) and sees the ground past the deck
edge. On the paper mission PnP is about ten times more accurate below 1.5 m (docs/RESULTS.md,
"Vision"). So the fused h keeps
(6)'s structure (image ray, exposure attitude, a height) and gets the better height wherever
it is. ``eq6-range`` is the paper as printed (rangefinder only; no range, no fix); ``pnp``
hands on the PnP position itself.

Stages. ``VisionFrontEnd`` is the stateful shell: it routes each message by type into the
histories (one :class:`TimeSeries` each for ATTITUDE, DISTANCE_SENSOR, LOCAL_POSITION_NED's vz
and the gimbal's statuses), finds the pad in each frame (:func:`detect_tracked`, step 2), holds
the detections waiting for their exposure attitude, and hands each one, once covered, to pure
functions: :func:`attitude_at` and :func:`fixed_exposure_attitude` / :func:`gimbal_camera_at` + :func:`gimbal_exposure_attitude`
(step 4, an :class:`ExposureAttitude`), :func:`vertical_range_at` (step 5), :func:`choose_height`
(the h for (6) under ``fix_source``), :func:`eq6_relative` (step 6), :func:`measure` (all of it
for one detection: a :class:`VisionReport`) and :func:`fix_of` (the supervisor's fix).
"""

from __future__ import annotations

import bisect
import enum
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from companion.imagelink import ImageReassembler, JpegFrame
from companion.mathutil import Vec3, rotation_zyx, wrap_pi
from companion.measurements import MeasurementError, VisionFix, relative_from_image
from companion.vision_config import CameraIntrinsics, FixSource, VisionConfig

#: R_B^C of the nominal mounting (docs/PAPER-MAP.md, section 1): camera axes (columns) in FRD body axes.
R_BODY_CAM_NOMINAL = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
#: the OpenCV camera axes (columns) in MAVLink gimbal axes (x along the optical axis, y right, z down)
R_GIMBAL_CAM = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
_GIMBAL_VEHICLE_FRAME = mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
_GIMBAL_EARTH_FRAME = mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
AUTOPILOT = (1, 1)
ORIENTATION_DOWN = mavlink.MAV_SENSOR_ROTATION_PITCH_270
HISTORY = 256
MAX_PENDING = 8  # detections waiting for their exposure attitude
TRACK_MAX_AGE_S = 0.2  # search near last frame's marker if it was seen this recently


class HeightSource(enum.Enum):
    RANGE_DECK = "range_deck"  # the rangefinder saw the deck
    RANGE_GROUND = "range_ground"  # it saw the ground beside the deck: minus the deck height
    PNP = "pnp"  # no usable range: the marker's own height


@dataclass(frozen=True, slots=True)
class GreyFrame:
    """A decoded image and its exposure time on the autopilot clock."""

    seq: int
    exposure_t_s: float
    image: np.ndarray


@dataclass(frozen=True, slots=True)
class Detection:
    """A pad marker in the image: id, corners in pixels (ArUco order), side length (px)."""

    marker_id: int
    size_m: float
    corners_px: np.ndarray
    side_px: float


@dataclass(frozen=True, slots=True)
class VisionReport:
    """Everything one frame gave, (6) and PnP side by side (for the logs)."""

    t_s: float
    seq: int
    marker_id: int
    centre_px: tuple[float, float]
    uv: tuple[float, float]
    h_uv: float
    h_m: float  # the h used in (6): camera above the deck top
    h_source: HeightSource  # what the rangefinder saw (PNP: no usable range)
    h_range_m: float | None  # rangefinder height of the body origin above the deck, if usable
    h_pnp_m: float  # the marker's PnP height of the body origin above the deck
    euler_rad: Vec3
    p_eq6_ned_m: Vec3 | None
    yaw_eq6_rad: float | None
    p_pnp_ned_m: Vec3
    yaw_pnp_rad: float


@dataclass(slots=True)
class VisionCounters:
    frames_decoded: int = 0
    decode_failed: int = 0
    no_intrinsics: int = 0
    detections: int = 0
    no_detection: int = 0
    no_attitude: int = 0
    no_height: int = 0
    rejected: int = 0  # (6) refused: ray too shallow (h_uv < min) or not below the camera
    fixes: int = 0

    def as_dict(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.__slots__}


# ---------------------------------------------------------------------------- pure pieces
def intrinsics_from_camera_information(msg) -> CameraIntrinsics | None:
    """K from CAMERA_INFORMATION (focal length and sensor size in mm, resolution in px).

    Square pixels and a centred principal point ((w-1)/2, (h-1)/2) are assumed, as the
    message cannot say otherwise. None if the message does not define them plausibly.
    """
    f, sw, sh = msg.focal_length, msg.sensor_size_h, msg.sensor_size_v
    w, h = int(msg.resolution_h), int(msg.resolution_v)
    if not all(math.isfinite(x) and x > 0 for x in (f, sw, sh)) or w <= 0 or h <= 0:
        return None
    fx, fy = f / sw * w, f / sh * h
    if not (0.05 * w < fx < 100.0 * w and 0.05 * h < fy < 100.0 * h):
        return None  # not a plausible lens (about 0.6 to 170 deg of field of view)
    return CameraIntrinsics(fx, fy, (w - 1) / 2.0, (h - 1) / 2.0, w, h)


def body_to_camera_rotation(mounting_rpy_deg: Vec3) -> np.ndarray:
    """R_B^C: the nominal down-looking mount turned by the configured roll, pitch, yaw (ZYX).

    Rz(yaw) Ry(pitch) Rx(roll) by :func:`companion.mathutil.rotation_zyx`, not scipy's
    ``Rotation``: importing scipy.spatial costs each companion start ~0.4 s of CPU for this one
    matrix (tests/companion/test_vision.py checks it against scipy's Rotation to 1e-12)."""
    roll, pitch, yaw = (math.radians(a) for a in mounting_rpy_deg)
    return np.array(rotation_zyx(roll, pitch, yaw)).reshape(3, 3) @ R_BODY_CAM_NOMINAL


def camera_matrix(k: CameraIntrinsics) -> np.ndarray:
    return np.array([[k.fx_px, 0.0, k.cx_px], [0.0, k.fy_px, k.cy_px], [0.0, 0.0, 1.0]])


class PadDetector:
    """ArUco detection of the nested pad: one threshold window, subpixel corners.

    Markers smaller than ``min_marker_px`` (side) are not searched for (``minMarkerPerimeterRate``
    is set for each image searched, whole frame or window). Besides speed this matters for the
    nested pad: OpenCV reports only the inner of two nested candidates, so a tiny, undecodable
    inner marker must not hide the outer one.
    """

    def __init__(self, cfg: VisionConfig) -> None:
        self.pad = cfg.pad
        self._dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, cfg.pad.dictionary))
        self._cells = self._dictionary.markerSize + 2
        self._params = cv2.aruco.DetectorParameters()
        self._params.adaptiveThreshWinSizeMin = cfg.threshold_window_px
        self._params.adaptiveThreshWinSizeMax = cfg.threshold_window_px
        self._params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self._min_perimeter_px = 4.0 * cfg.min_marker_px
        self._detector = cv2.aruco.ArucoDetector(self._dictionary, self._params)
        self._rate_for: int | None = None

    def markers(self, image: np.ndarray, offset=(0, 0)) -> list[Detection]:
        """Pad markers in ``image`` (corners shifted by ``offset``, the image's origin)."""
        size = max(image.shape[:2])
        if size != self._rate_for:
            self._params.minMarkerPerimeterRate = min(4.0, self._min_perimeter_px / size)
            self._detector.setDetectorParameters(self._params)
            self._rate_for = size
        corners, ids, _ = self._detector.detectMarkers(image)
        if ids is None:
            return []
        out = []
        for c, i in zip(corners, ids.ravel()):
            size_m = self.pad.size_of(int(i))
            if size_m is None:
                continue
            pts = c.reshape(4, 2).astype(np.float64) + np.asarray(offset, float)
            side = float(np.min(np.linalg.norm(pts - np.roll(pts, 1, axis=0), axis=1)))
            out.append(Detection(int(i), size_m, pts, side))
        return out

    def detect(
        self,
        image: np.ndarray,
        window: tuple[int, int, int, int] | None = None,
        reveal_below_px: float = 60.0,
    ) -> Detection | None:
        """The largest pad marker in ``image`` (or in ``window`` = (x0, y0, x1, y1) of it), or None.

        When only the inner marker is reported and it is small (side < ``reveal_below_px``),
        the outer one, ten times larger, is usually in view and far more precise: it is looked
        for again around the inner one with the inner marker painted over (its cell of the
        outer marker is white, see the SITL's pad).
        """
        if window is None:
            found = self.markers(image)
        else:
            x0, y0, x1, y1 = window
            found = self.markers(image[y0:y1, x0:x1], (x0, y0))
        best = max(found, key=lambda d: d.side_px, default=None)
        if best is not None and best.marker_id == self.pad.inner_id and best.side_px < reveal_below_px:
            outer = self._reveal_outer(image, best)
            if outer is not None:
                return outer
        return best

    def _reveal_outer(self, image: np.ndarray, inner: Detection) -> Detection | None:
        pad = self.pad
        h, w = image.shape[:2]
        if not outer_may_be_in_view(inner.corners_px, pad.outer_size_m / pad.inner_size_m, w, h):
            return None  # ArUco finds only whole markers: no search (it was most of the frame)
        centre = diagonal_centre(inner.corners_px)
        ratio = pad.outer_size_m / pad.inner_size_m
        half = 1.3 * ratio * float(np.max(np.linalg.norm(inner.corners_px - centre, axis=1)))
        x0, y0 = max(0, int(centre[0] - half)), max(0, int(centre[1] - half))
        x1, y1 = min(w, int(centre[0] + half) + 1), min(h, int(centre[1] + half) + 1)
        if x1 - x0 < 16 or y1 - y0 < 16:
            return None
        roi = image[y0:y1, x0:x1].copy()
        # the inner marker and most of its white ring, up to just inside its cell of the outer one
        grow = 0.9 * (pad.outer_size_m / self._cells) / pad.inner_size_m
        quad = centre + grow * (inner.corners_px - centre) - np.array([x0, y0])
        cv2.fillConvexPoly(roi, np.rint(quad).astype(np.int32), 255)
        outer = [d for d in self.markers(roi, (x0, y0)) if d.marker_id == pad.outer_id]
        return outer[0] if outer else None


def outer_may_be_in_view(inner_corners_px: np.ndarray, ratio: float, width_px: int, height_px: int) -> bool:
    """Could the outer marker (``ratio`` times the inner one, concentric, coplanar) lie wholly
    in the image? ArUco finds only whole markers, so when it cannot, there is nothing to search.

    The outer marker's corners are predicted by scaling the inner one's about its centre (the
    affine approximation of the plane's projection there). Perspective moves the true corners
    (docs/RESULTS.md, "Vision"), so the position test allows 30 %. The size test is tighter: along any line on the
    plane, perspective only stretches the projected extent of a centred segment (a/(1-ka) +
    a/(1+ka) >= 2a), so a predicted box larger than the image (3 % allowed for the corners'
    noise) cannot fit.
    """
    centre = diagonal_centre(inner_corners_px)
    pred = centre + ratio * (inner_corners_px - centre)
    lo, hi = pred.min(axis=0), pred.max(axis=0)
    extent = hi - lo
    if not np.all(np.isfinite(extent)):
        return True
    if extent[0] > 1.03 * width_px or extent[1] > 1.03 * height_px:
        return False
    slack = 0.3 * float(np.max(extent))
    return bool(
        lo[0] >= -slack
        and lo[1] >= -slack
        and hi[0] <= width_px - 1 + slack
        and hi[1] <= height_px - 1 + slack
    )


def search_window(corners_px: np.ndarray, width_px: int, height_px: int) -> tuple[int, int, int, int] | None:
    """Where to look for a marker seen last frame at ``corners_px``: its box grown by its own
    size (at least 48 px) each way; None (search the whole frame) if that is most of the image."""
    lo, hi = corners_px.min(axis=0), corners_px.max(axis=0)
    grow = max(48.0, float(np.max(hi - lo)))
    x0, y0 = max(0, int(lo[0] - grow)), max(0, int(lo[1] - grow))
    x1, y1 = min(width_px, int(hi[0] + grow) + 1), min(height_px, int(hi[1] + grow) + 1)
    if x1 <= x0 or y1 <= y0 or (x1 - x0) * (y1 - y0) > 0.6 * width_px * height_px:
        return None
    return x0, y0, x1, y1


def normalised(points_px: np.ndarray, k: CameraIntrinsics) -> np.ndarray:
    """Pixels (N, 2) -> normalised camera coordinates x/z, y/z (undistorted when configured)."""
    if k.distortion:
        pts = points_px.reshape(-1, 1, 2).astype(np.float64)
        return cv2.undistortPoints(pts, camera_matrix(k), np.asarray(k.distortion, float)).reshape(-1, 2)
    return np.column_stack([(points_px[:, 0] - k.cx_px) / k.fx_px, (points_px[:, 1] - k.cy_px) / k.fy_px])


def _cross(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    """a x b in plain floats (numpy's cross costs ~80 us of overhead on 3-vectors; same arithmetic)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def diagonal_centre(corners: np.ndarray) -> np.ndarray:
    """Intersection of the quadrilateral's diagonals (0-2 and 1-3): the projected square centre.

    In homogeneous coordinates the line through two points is their cross product, and the
    intersection of two lines is theirs.
    """
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = corners.tolist()
    d1 = _cross((x0, y0, 1.0), (x2, y2, 1.0))
    d2 = _cross((x1, y1, 1.0), (x3, y3, 1.0))
    x = _cross(d1, d2)
    if abs(x[2]) < 1e-12:
        return corners.mean(axis=0)
    return np.array([x[0] / x[2], x[1] / x[2]])


def paper_uv(xy_cam: np.ndarray, r_body_cam: np.ndarray) -> tuple[float, float] | None:
    """Normalised camera coordinates -> the paper's (u, v) with camera axes = body axes, f = 1.

    d_B = R_B^C [x, y, 1]^T; (u, v) = (d_B,x / d_B,z, d_B,y / d_B,z), so that R_B^I [u, v, 1]^T
    is parallel to R_C^I [x, y, 1]^T and (6) applies with R_C^I = R_B^I. None if the ray does
    not point along +z_B (possible only with a strongly tilted mounting).
    """
    d = r_body_cam @ np.array([xy_cam[0], xy_cam[1], 1.0])
    if d[2] <= 1e-9:
        return None
    return float(d[0] / d[2]), float(d[1] / d[2])


def h_uv_of(u: float, v: float, euler_rad: Vec3) -> float:
    """h_uv = e3^T R_B^I [u, v, 1]^T = -u s_theta + v s_phi c_theta + c_phi c_theta (eq. 6)."""
    r = rotation_zyx(*euler_rad)
    return r[6] * u + r[7] * v + r[8]


def interpolate_euler(t0_s: float, e0: Vec3, t1_s: float, e1: Vec3, t_s: float) -> Vec3:
    """Linear interpolation of (roll, pitch, yaw) with yaw unwrapped across +/-pi.

    Between ATTITUDE samples 10 ms apart the angles change by a few milliradians, so this
    equals slerp to well below the attitude noise.
    """
    if t1_s <= t0_s:
        return e1
    a = (t_s - t0_s) / (t1_s - t0_s)
    yaw = e0[2] + a * wrap_pi(e1[2] - e0[2])
    return (e0[0] + a * (e1[0] - e0[0]), e0[1] + a * (e1[1] - e0[1]), wrap_pi(yaw))


def deck_height(h_vertical_m: float, h_pnp_m: float, deck_height_m: float) -> tuple[float, HeightSource]:
    """Vertical height of the camera above the deck top from the rangefinder, deck edge handled.

    The rangefinder returns whatever is below: the deck (h = h_vertical) or, past the deck
    edge, the ground (h = h_vertical - deck_height). The marker's PnP height (good to a few
    per cent, far better than the 1.5 m between the two) picks the hypothesis; if neither is
    within max(0.3 m, 25 %) of it, the range saw something else and the PnP height is used.
    """
    candidates = [(h_vertical_m, HeightSource.RANGE_DECK)]
    if h_vertical_m - deck_height_m > 0:
        candidates.append((h_vertical_m - deck_height_m, HeightSource.RANGE_GROUND))
    h, src = min(candidates, key=lambda c: abs(c[0] - h_pnp_m))
    if abs(h - h_pnp_m) > max(0.3, 0.25 * h_pnp_m):
        return h_pnp_m, HeightSource.PNP
    return h, src


def pnp_height_sigma_m(depth_m: float, size_m: float, f_px: float, corner_sigma_px: float) -> float:
    """Standard deviation of a square marker's PnP depth: Z = f s / L, so sigma_Z = Z^2 sigma_L / (f s)."""
    return depth_m * depth_m * corner_sigma_px / (f_px * size_m)


def fuse_heights(h_range_m: float, sigma_range_m: float, h_pnp_m: float, sigma_pnp_m: float) -> float:
    """Inverse-variance mean of the rangefinder's and the marker's heights above the deck."""
    wr = 1.0 / (sigma_range_m * sigma_range_m)
    wp = 1.0 / max(sigma_pnp_m * sigma_pnp_m, 1e-12)
    return (wr * h_range_m + wp * h_pnp_m) / (wr + wp)


def _yaw_of(forward_ned: np.ndarray) -> float:
    return math.atan2(float(forward_ned[1]), float(forward_ned[0]))


def pnp_pose(det: Detection, k: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray] | None:
    """Marker pose in the camera frame: (R_cam_marker, t_cam_m) by IPPE_SQUARE, or None.

    Marker frame: x to the right of its top edge, y towards its top edge (the deck's forward),
    z out of the face (up); t is the marker centre.
    """
    s = det.size_m / 2.0
    obj = np.array([[-s, s, 0.0], [s, s, 0.0], [s, -s, 0.0], [-s, -s, 0.0]])
    dist = np.asarray(k.distortion, float) if k.distortion else np.zeros(4)
    ok, rvec, tvec = cv2.solvePnP(obj, det.corners_px, camera_matrix(k), dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        return None
    rot, _ = cv2.Rodrigues(rvec)
    return rot, tvec.reshape(3)


def matrix_of_quat(q_wxyz) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z), normalised first."""
    w, x, y, z = (float(c) for c in q_wxyz)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def euler_of(r: np.ndarray) -> Vec3:
    """ZYX (roll, pitch, yaw) of a rotation matrix; at pitch +-90 deg roll is taken 0."""
    pitch = math.asin(min(1.0, max(-1.0, -float(r[2, 0]))))
    if math.hypot(r[2, 1], r[2, 2]) < 1e-9:
        return 0.0, pitch, math.atan2(-float(r[0, 1]), float(r[1, 1]))
    return math.atan2(float(r[2, 1]), float(r[2, 2])), pitch, math.atan2(float(r[1, 0]), float(r[0, 0]))


def rot_z(yaw_rad: float) -> np.ndarray:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, slots=True)
class GimbalSample:
    """One GIMBAL_DEVICE_ATTITUDE_STATUS: q and the yaw that takes it to the earth frame.

    ``delta_yaw_rad`` None: a vehicle-frame q without delta_yaw (the legacy form), to be turned by
    the vehicle's own heading from ATTITUDE."""

    q_wxyz: tuple[float, float, float, float]
    delta_yaw_rad: float | None


def gimbal_sample(msg) -> GimbalSample | None:
    """The status's attitude as the message defines it (q_earth = q_delta_yaw * q_vehicle), or None.

    YAW_IN_EARTH_FRAME: q is in the earth frame. YAW_IN_VEHICLE_FRAME: in the vehicle frame (the
    earth frame turned by the heading), delta_yaw the heading. Neither (legacy): YAW_LOCK says
    earth, else vehicle frame with delta_yaw ignored.
    """
    q = tuple(float(c) for c in msg.q)
    if len(q) != 4 or not all(math.isfinite(c) for c in q) or sum(c * c for c in q) < 0.5:
        return None
    flags = int(msg.flags)
    dy = float(getattr(msg, "delta_yaw", math.nan))
    if flags & _GIMBAL_EARTH_FRAME and not flags & _GIMBAL_VEHICLE_FRAME:
        return GimbalSample((q[0], q[1], q[2], q[3]), 0.0)
    if flags & _GIMBAL_VEHICLE_FRAME and not flags & _GIMBAL_EARTH_FRAME:
        return GimbalSample((q[0], q[1], q[2], q[3]), dy if math.isfinite(dy) else None)
    if flags & (_GIMBAL_EARTH_FRAME | _GIMBAL_VEHICLE_FRAME):
        return None  # both: not allowed
    if flags & mavlink.GIMBAL_DEVICE_FLAGS_YAW_LOCK:
        return GimbalSample((q[0], q[1], q[2], q[3]), 0.0)
    return GimbalSample((q[0], q[1], q[2], q[3]), None)


def interpolate_gimbal(
    t0_s: float, s0: GimbalSample, t1_s: float, s1: GimbalSample, t_s: float
) -> GimbalSample:
    """Normalised linear interpolation of q (sign-aligned) and of delta_yaw across +/-pi.

    Statuses come every 20 ms at 50 Hz, so nlerp equals slerp to far below the attitude noise."""
    if t1_s <= t0_s:
        return s1
    a = (t_s - t0_s) / (t1_s - t0_s)
    q0, q1 = s0.q_wxyz, s1.q_wxyz
    sign = 1.0 if sum(x * y for x, y in zip(q0, q1, strict=True)) >= 0.0 else -1.0
    q = tuple(x + a * (sign * y - x) for x, y in zip(q0, q1, strict=True))
    n = math.sqrt(sum(c * c for c in q))
    dy = None
    if s0.delta_yaw_rad is not None and s1.delta_yaw_rad is not None:
        dy = wrap_pi(s0.delta_yaw_rad + a * wrap_pi(s1.delta_yaw_rad - s0.delta_yaw_rad))
    return GimbalSample((q[0] / n, q[1] / n, q[2] / n, q[3] / n), dy)


def camera_from_gimbal(sample: GimbalSample, vehicle_yaw_rad: float) -> np.ndarray:
    """R_C^I (OpenCV camera axes) of a camera on the gimbal: Rz(delta_yaw) R(q) R_G^C."""
    dy = sample.delta_yaw_rad if sample.delta_yaw_rad is not None else vehicle_yaw_rad
    return rot_z(dy) @ matrix_of_quat(sample.q_wxyz) @ R_GIMBAL_CAM


class Mount(enum.Enum):
    """How the camera is carried, as the wire tells it."""

    FIXED = "fixed"
    GIMBAL = "gimbal"


# ---------------------------------------------------------------------------- time series
@dataclass(slots=True)
class TimeSeries:
    """Samples on the autopilot clock, in time order: the vision histories (attitude, range,
    vertical speed, gimbal status) all kept and looked up the same way.

    ``t_s`` holds the sample times, ``values`` the values. A sample at the time of the last
    replaces it; one before it means the autopilot clock went back (a restart) and starts the
    series afresh. The oldest ``keep`` samples are dropped once there are twice as many.
    """

    t_s: list[float] = field(default_factory=list)
    values: list = field(default_factory=list)
    keep: int = HISTORY

    def add(self, t_s: float, value) -> None:
        if self.t_s and t_s < self.t_s[-1]:
            self.t_s.clear()  # the autopilot clock went back: a restart
            self.values.clear()
        if self.t_s and t_s == self.t_s[-1]:
            self.values[-1] = value
            return
        self.t_s.append(t_s)
        self.values.append(value)
        if len(self.t_s) > 2 * self.keep:
            del self.t_s[: self.keep]
            del self.values[: self.keep]

    @property
    def last_t_s(self) -> float | None:
        """The newest sample's time; None while empty."""
        return self.t_s[-1] if self.t_s else None

    def bracket(self, t_s: float) -> tuple[int, int] | None:
        """Indices (i, j) with t_i <= t <= t_j (i == j on an exact hit); None outside the series.

        None after the newest sample too: a value at t waits for a sample at or after it."""
        if not self.t_s or t_s < self.t_s[0] or t_s > self.t_s[-1]:
            return None
        j = bisect.bisect_left(self.t_s, t_s)
        if self.t_s[j] == t_s:
            return j, j
        return j - 1, j

    def around(self, t_s: float) -> list[int]:
        """The index of the sample at t, else those of its neighbours (one at either end)."""
        j = bisect.bisect_left(self.t_s, t_s)
        if j < len(self.t_s) and self.t_s[j] == t_s:
            return [j]
        return [i for i in (j - 1, j) if 0 <= i < len(self.t_s)]

    def nearest(self, t_s: float, max_age_s: float):
        """The value of the sample nearest t (the earlier on a tie), None if none within max_age_s."""
        ts = self.t_s
        if not ts:
            return None
        j = bisect.bisect_left(ts, t_s)
        j = min((i for i in (j - 1, j) if 0 <= i < len(ts)), key=lambda i: abs(ts[i] - t_s))
        return self.values[j] if abs(ts[j] - t_s) <= max_age_s else None

    def interpolated(self, t_s: float, max_gap_s: float, interpolate: Callable):
        """``interpolate(t_i, v_i, t_j, v_j, t)`` between the samples bracketing t, or None:
        outside the series (not yet covered) or across a gap wider than max_gap_s."""
        b = self.bracket(t_s)
        if b is None:
            return None
        i, j = b
        if self.t_s[j] - self.t_s[i] > max_gap_s:
            return None
        return interpolate(self.t_s[i], self.values[i], self.t_s[j], self.values[j], t_s)


# ---------------------------------------------------------------------------- stages
def attitude_at(attitude: TimeSeries, t_s: float, max_gap_s: float) -> Vec3 | None:
    """ATTITUDE (roll, pitch, yaw) interpolated to t; None until a sample at or after t."""
    return attitude.interpolated(t_s, max_gap_s, interpolate_euler)


def vertical_range_at(
    rng: TimeSeries, attitude: TimeSeries, vz: TimeSeries, t_s: float, cfg: VisionConfig
) -> float | None:
    """Rangefinder height h = r cos(phi) cos(theta) of the body origin at t (any surface).

    Each range sample is levelled at its own attitude (docs/PAPER-MAP.md D16); two samples
    around t on the same surface are interpolated, else the nearest is carried to t."""
    if not rng.t_s:
        return None
    samples: list[tuple[float, float]] = []
    for idx in rng.around(t_s):
        r, t_r = rng.values[idx], rng.t_s[idx]
        if r is None or abs(t_r - t_s) > cfg.range_max_age_s:
            continue
        e = attitude_at(attitude, t_r, cfg.attitude_max_gap_s) or attitude.nearest(
            t_r, cfg.attitude_max_gap_s
        )
        if e is None:
            continue
        samples.append((t_r, r * math.cos(e[0]) * math.cos(e[1])))
    if not samples:
        return None
    if len(samples) == 2:
        (t0, h0), (t1, h1) = samples
        if abs(h1 - h0) < 0.5 * cfg.deck_height_m and t1 > t0:
            return h0 + (t_s - t0) / (t1 - t0) * (h1 - h0)
    t_r, h_r = min(samples, key=lambda s: abs(s[0] - t_s))
    # a lone sample (the range comes at ~10 Hz): carry it to t with the vehicle's vertical
    # speed (LOCAL_POSITION_NED; the deck is taken to move level): h = p_R,z - p_Q,z
    v = vz.nearest(t_s, cfg.range_max_age_s)
    return h_r - v * (t_s - t_r) if v is not None else h_r


def gimbal_camera_at(
    gimbal: TimeSeries, t_s: float, vehicle_yaw_rad: float, max_gap_s: float
) -> np.ndarray | None:
    """R_C^I of the camera on the gimbal at t, interpolated between the statuses around it."""
    sample = gimbal.interpolated(t_s, max_gap_s, interpolate_gimbal)
    return None if sample is None else camera_from_gimbal(sample, vehicle_yaw_rad)


@dataclass(frozen=True, slots=True)
class ExposureAttitude:
    """The attitudes at one exposure: the body's, the camera's R_C^I, and (6)'s frame.

    (6) is evaluated for a body with ``euler_eq6_rad`` carrying the camera in ``r_body_cam_eq6``:
    the body itself and the configured mount for a fixed camera; on a gimbal, the camera as if
    bolted down in the nominal mount (R_C^I R_B^C,nominal^T)."""

    euler_rad: Vec3
    r_ned_body: np.ndarray
    r_ned_cam: np.ndarray
    euler_eq6_rad: Vec3
    r_body_cam_eq6: np.ndarray


def fixed_exposure_attitude(
    euler_rad: Vec3, r_ned_body: np.ndarray, r_body_cam: np.ndarray
) -> ExposureAttitude:
    """A camera bolted to the body: R_C^I = R_B^I R_B^C."""
    return ExposureAttitude(euler_rad, r_ned_body, r_ned_body @ r_body_cam, euler_rad, r_body_cam)


def gimbal_exposure_attitude(
    euler_rad: Vec3, r_ned_body: np.ndarray, r_ned_cam: np.ndarray
) -> ExposureAttitude:
    """A camera on the gimbal: R_C^I from its status, (6) in the nominal mount's frame."""
    r_eq6 = euler_of(r_ned_cam @ R_BODY_CAM_NOMINAL.T)
    return ExposureAttitude(euler_rad, r_ned_body, r_ned_cam, r_eq6, R_BODY_CAM_NOMINAL)


@dataclass(frozen=True, slots=True)
class Height:
    """The height chosen for (6): ``h_body_m`` (None: no fix under the fix source), where it
    came from, and the rangefinder's deck height if it was usable."""

    h_body_m: float | None
    source: HeightSource
    h_range_m: float | None


def choose_height(
    h_vertical_m: float | None, h_pnp_m: float, sigma_pnp_m: float, cfg: VisionConfig
) -> Height:
    """The body origin's height above the deck for (6): the rangefinder's (deck edge handled by
    :func:`deck_height`), the PnP height, or their inverse-variance mean (:func:`fuse_heights`),
    as ``fix_source`` says. ``eq6-range`` without a usable range has none."""
    h_src = HeightSource.PNP
    h_r = None
    if h_vertical_m is not None:
        h_r, h_src = deck_height(h_vertical_m, h_pnp_m, cfg.deck_height_m)
        if h_src is HeightSource.PNP:
            h_r = None
    if cfg.fix_source is FixSource.EQ6_RANGE:
        return Height(h_r, h_src, h_r)
    if h_r is None:
        return Height(h_pnp_m, h_src, None)
    return Height(fuse_heights(h_r, cfg.range_sigma_m, h_pnp_m, sigma_pnp_m), h_src, h_r)


def yaw_eq6(xy_corners: np.ndarray, h_cam_m: float, euler_rad: Vec3, r_body_cam: np.ndarray) -> float | None:
    """Pad heading from its four corners, each put on the deck plane by (6) with the same h."""
    pts = []
    for xy in xy_corners:
        uv = paper_uv(xy, r_body_cam)
        if uv is None:
            return None
        try:
            pts.append(np.array(relative_from_image(uv[0], uv[1], h_cam_m, euler_rad)))
        except MeasurementError:
            return None
    forward = (pts[0] - pts[3]) + (pts[1] - pts[2])
    return _yaw_of(forward)


@dataclass(frozen=True, slots=True)
class Eq6Result:
    """(6) for one detection: (u, v), h_uv (NaN if not evaluated), p and the pad's yaw (None if refused)."""

    uv: tuple[float, float] | None
    h_uv: float
    p_ned_m: Vec3 | None
    yaw_rad: float | None


def eq6_relative(
    xy_centre: np.ndarray,
    xy_corners: np.ndarray,
    h_cam_m: float,
    att: ExposureAttitude,
    offset_ned_m: np.ndarray,
    min_h_uv: float,
) -> Eq6Result:
    """Eq. (6), p = (h/h_uv) R_C^I [u, v, 1]^T, plus the camera's offset from the body origin.

    Refused (p None) if the centre's ray does not point along +z of (6)'s body, the camera is
    not above the deck, or h_uv < min_h_uv (a ray too shallow)."""
    uv = paper_uv(xy_centre, att.r_body_cam_eq6)
    if uv is None or not h_cam_m > 0:
        return Eq6Result(uv, float("nan"), None, None)
    h_uv = h_uv_of(uv[0], uv[1], att.euler_eq6_rad)
    if not h_uv >= min_h_uv:
        return Eq6Result(uv, h_uv, None, None)
    try:
        rel = relative_from_image(uv[0], uv[1], h_cam_m, att.euler_eq6_rad)
    except MeasurementError:
        return Eq6Result(uv, h_uv, None, None)
    p = (rel[0] + offset_ned_m[0], rel[1] + offset_ned_m[1], rel[2] + offset_ned_m[2])
    return Eq6Result(uv, h_uv, p, yaw_eq6(xy_corners, h_cam_m, att.euler_eq6_rad, att.r_body_cam_eq6))


# ---------------------------------------------------------------------------- the front end
@dataclass(slots=True)
class _Pending:
    frame_seq: int
    t_s: float
    det: Detection
    xy_centre: np.ndarray
    xy_corners: np.ndarray
    pnp: tuple[np.ndarray, np.ndarray]


def detect_tracked(
    detector: PadDetector, image: np.ndarray, exposure_t_s: float, track: tuple[float, np.ndarray] | None
) -> Detection | None:
    """The pad in ``image`` (step 2): first in the :func:`search_window` around the marker of an
    earlier frame (``track``: its exposure time and corners) seen within TRACK_MAX_AGE_S, then,
    lost there or not tracked, in the whole frame."""
    h, w = image.shape[:2]
    window = None
    if track is not None and 0.0 <= exposure_t_s - track[0] <= TRACK_MAX_AGE_S:
        window = search_window(track[1], w, h)
    det = detector.detect(image, window)
    if det is None and window is not None:
        det = detector.detect(image)  # lost in the window: the whole frame
    return det


def measure(
    p: _Pending,
    att: ExposureAttitude,
    h_vertical_m: float | None,
    offset_ned_m: np.ndarray,
    f_px: float,
    cfg: VisionConfig,
) -> VisionReport | None:
    """One detection at its exposure attitude: PnP, the height, (6) side by side (a report).

    None when the fix source has no height for (6) (``eq6-range`` without a usable range)."""
    rot_m, t_m = p.pnp
    p_pnp = att.r_ned_cam @ t_m + offset_ned_m
    yaw_pnp = _yaw_of(att.r_ned_cam @ rot_m[:, 1])
    h_pnp = float(p_pnp[2])
    sigma_pnp = pnp_height_sigma_m(float(t_m[2]), p.det.size_m, f_px, cfg.corner_sigma_px)
    height = choose_height(h_vertical_m, h_pnp, sigma_pnp, cfg)
    if height.h_body_m is None:
        return None
    h_cam = height.h_body_m - float(offset_ned_m[2])
    eq6 = eq6_relative(p.xy_centre, p.xy_corners, h_cam, att, offset_ned_m, cfg.min_h_uv)
    centre_px = tuple(float(c) for c in p.det.corners_px.mean(axis=0))
    return VisionReport(
        t_s=p.t_s,
        seq=p.frame_seq,
        marker_id=p.det.marker_id,
        centre_px=(centre_px[0], centre_px[1]),
        uv=eq6.uv if eq6.uv is not None else (float("nan"), float("nan")),
        h_uv=eq6.h_uv,
        h_m=h_cam,
        h_source=height.source,
        h_range_m=height.h_range_m,
        h_pnp_m=h_pnp,
        euler_rad=att.euler_rad,
        p_eq6_ned_m=eq6.p_ned_m,
        yaw_eq6_rad=eq6.yaw_rad,
        p_pnp_ned_m=(float(p_pnp[0]), float(p_pnp[1]), float(p_pnp[2])),
        yaw_pnp_rad=yaw_pnp,
    )


def fix_of(report: VisionReport, fix_source: FixSource) -> VisionFix | None:
    """The supervisor's fix from a report: PnP's position, or (6)'s (None if (6) refused).

    The yaw is the pad's relative to the body's."""
    yaw_body = report.euler_rad[2]
    if fix_source is FixSource.PNP:
        return VisionFix(report.t_s, report.p_pnp_ned_m, wrap_pi(report.yaw_pnp_rad - yaw_body))
    if report.p_eq6_ned_m is None:
        return None
    yaw_rel = wrap_pi(report.yaw_eq6_rad - yaw_body) if report.yaw_eq6_rad is not None else None
    return VisionFix(report.t_s, report.p_eq6_ned_m, yaw_rel)


class VisionFrontEnd:
    """Feed every received MAVLink message; get a VisionFix at the ATTITUDE that completes one.

    ``start_messages()`` gives the stream request and the CAMERA_INFORMATION request (to 1/100).
    Local frames (OpenCV VideoCapture, :mod:`companion.camera_source`) go in by
    :meth:`on_grey_frame`. ``counters``, ``link`` (reassembly counters) and ``last_report``
    (eq. 6 and PnP side by side) are for the logs.

    The state (histories, pending detections, the gimbal's identity) lives here; the work is
    done by the stage functions above (:func:`attitude_at`, :func:`vertical_range_at`,
    :func:`gimbal_camera_at`, :func:`measure`, :func:`fix_of`).
    """

    def __init__(
        self,
        cfg: VisionConfig,
        on_report: Callable[[VisionReport], None] | None = None,
        defer_frames: bool = False,
    ) -> None:
        self.cfg = cfg
        self.on_report = on_report
        self.defer_frames = defer_frames
        self._frames: deque[JpegFrame] = deque()
        self.reassembler = ImageReassembler(
            cfg.max_frame_bytes, cfg.camera_system_id, cfg.camera_component_id
        )
        self.intrinsics: CameraIntrinsics | None = cfg.intrinsics
        self.r_body_cam = body_to_camera_rotation(cfg.mounting_rpy_deg)
        self.offset_frd_m = np.asarray(cfg.offset_frd_m, float)
        self.counters = VisionCounters()
        self.last_report: VisionReport | None = None
        self._attitude = TimeSeries()
        self._range = TimeSeries()
        self._vz = TimeSeries()
        self._pending: deque[_Pending] = deque()
        self._detector = PadDetector(cfg)
        self._track: tuple[float, np.ndarray] | None = None  # last exposure time and marker corners
        self._f_px = 1.0
        # the gimbal carrying the camera: its component from CAMERA_INFORMATION, its HEARTBEAT, its statuses
        self.gimbal_compid: int | None = None
        self.gimbal_heard = False
        self._gimbal = TimeSeries()
        self._routes: dict[str, Callable[[object], VisionFix | None]] = {
            "ATTITUDE": self._on_attitude,
            "GIMBAL_DEVICE_ATTITUDE_STATUS": self._on_gimbal_status,
            "HEARTBEAT": self._on_heartbeat,
            "DISTANCE_SENSOR": self._on_range,
            "LOCAL_POSITION_NED": self._on_local_position,
            "CAMERA_INFORMATION": self._on_camera_information,
            "ENCAPSULATED_DATA": self._on_image_stream,
            "DATA_TRANSMISSION_HANDSHAKE": self._on_image_stream,
            "CAMERA_TRIGGER": self._on_image_stream,
        }

    @property
    def link(self):
        return self.reassembler.stats

    @property
    def mount(self) -> Mount:
        """GIMBAL once the camera has named a gimbal device that has sent a gimbal HEARTBEAT."""
        return Mount.GIMBAL if self.gimbal_compid is not None and self.gimbal_heard else Mount.FIXED

    def stats(self) -> dict[str, int]:
        """Flat counters for the logs: frames ok/dropped (by reason), detections, fixes, refusals."""
        link = self.reassembler.stats
        out = {
            "frames_ok": link.frames_ok,
            "frames_dropped": link.frames_dropped,
            "frames_missing": link.frames_missing,
            "chunks_garbage": link.chunks_garbage,
        }
        out.update({f"dropped_{k}": v for k, v in link.drops.items()})
        out.update(self.counters.as_dict())
        return out

    # ------------------------------------------------------------------ wire
    def start_messages(self) -> list:
        """Ask 1/100 for the image stream and (until known) for CAMERA_INFORMATION."""
        out: list = [
            mavlink.MAVLink_data_transmission_handshake_message(
                mavlink.MAVLINK_DATA_STREAM_IMG_JPEG, 0, 0, 0, 0, 253, 0
            )
        ]
        if self.intrinsics is None:
            out.append(
                mavlink.MAVLink_command_long_message(
                    self.cfg.camera_system_id,
                    self.cfg.camera_component_id,
                    mavlink.MAV_CMD_REQUEST_MESSAGE,
                    0,
                    float(mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION),
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                )
            )
        return out

    def on_message(self, msg) -> VisionFix | None:
        """Consume one message; a fix comes out when its exposure attitude becomes known."""
        route = self._routes.get(msg.get_type())
        return None if route is None else route(msg)

    def _from_gimbal(self, msg) -> bool:
        """Sent by the gimbal device carrying the camera (as CAMERA_INFORMATION named it)?"""
        return self.gimbal_compid is not None and (msg.get_srcSystem(), msg.get_srcComponent()) == (
            self.cfg.camera_system_id,
            self.gimbal_compid,
        )

    def _on_attitude(self, msg) -> VisionFix | None:
        if (msg.get_srcSystem(), msg.get_srcComponent()) != AUTOPILOT:
            return None
        euler = (float(msg.roll), float(msg.pitch), float(msg.yaw))
        if not all(math.isfinite(a) for a in euler):
            return None
        self._attitude.add(msg.time_boot_ms / 1000.0, euler)
        if self.gimbal_compid is None:
            return self._resolve(msg.time_boot_ms / 1000.0)
        return self._resolve_known()

    def _on_gimbal_status(self, msg) -> VisionFix | None:
        if not self._from_gimbal(msg):
            return None
        sample = gimbal_sample(msg)
        if sample is None:
            return None
        self._gimbal.add(msg.time_boot_ms / 1000.0, sample)
        return self._resolve_known()

    def _on_heartbeat(self, msg) -> None:
        if self._from_gimbal(msg) and msg.type == mavlink.MAV_TYPE_GIMBAL:
            self.gimbal_heard = True

    def _on_range(self, msg) -> None:
        if msg.get_srcSystem() != AUTOPILOT[0] or msg.orientation != ORIENTATION_DOWN:
            return
        d, lo, hi = msg.current_distance, msg.min_distance, msg.max_distance
        if not (lo <= d <= hi) or d <= 0:
            self._range.add(msg.time_boot_ms / 1000.0, None)
            return
        self._range.add(msg.time_boot_ms / 1000.0, d / 100.0)

    def _on_local_position(self, msg) -> None:
        if (msg.get_srcSystem(), msg.get_srcComponent()) == AUTOPILOT and math.isfinite(msg.vz):
            self._vz.add(msg.time_boot_ms / 1000.0, float(msg.vz))

    def _on_camera_information(self, msg) -> None:
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (
            self.cfg.camera_system_id,
            self.cfg.camera_component_id,
        ):
            return
        gid = int(getattr(msg, "gimbal_device_id", 0))
        if gid != 0 and gid != self.gimbal_compid:  # the camera rides a gimbal (a MAVLink component)
            self.gimbal_compid, self.gimbal_heard = gid, False
            self._gimbal = TimeSeries()
        if self.cfg.intrinsics is None:
            k = intrinsics_from_camera_information(msg)
            if k is not None:
                self.intrinsics = k

    def _on_image_stream(self, msg) -> VisionFix | None:
        frame = self.reassembler.on_message(msg)
        if frame is None:
            return None
        if self.defer_frames:
            self._frames.append(frame)
            return None
        return self.on_jpeg(frame)

    def process_deferred(self) -> VisionFix | None:
        """Decode and detect the frames completed since the last call (``defer_frames`` mode).

        The daemon calls it right after answering a control tick, so that the image work runs
        while the autopilot integrates the next one; the fix is used at the next tick. The
        point where it runs is fixed by the message order, so runs and replays stay identical.
        """
        fix = None
        while self._frames:
            fix = self.on_jpeg(self._frames.popleft()) or fix
        return fix

    # ------------------------------------------------------------------ frames
    def on_jpeg(self, frame: JpegFrame) -> VisionFix | None:
        """Decode a whole JPEG frame and detect the pad (see :meth:`on_grey_frame`)."""
        img = cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_GRAYSCALE)
        if img is None or img.shape != (frame.height_px, frame.width_px):
            self.counters.decode_failed += 1
            return None
        self.counters.frames_decoded += 1
        return self.on_grey_frame(GreyFrame(frame.seq, frame.exposure_t_s, img))

    def on_grey_frame(self, frame: GreyFrame) -> VisionFix | None:
        """Detect the pad in a grey frame; its fix follows once the exposure attitude is known.

        Returns the fix at once when the attitude history already covers the exposure time
        (the local-camera case); otherwise it comes out of a later :meth:`on_message`.
        """
        k = self.intrinsics
        h, w = frame.image.shape[:2]
        if k is None or (k.width_px, k.height_px) != (w, h):
            self.counters.no_intrinsics += 1
            return None
        det = detect_tracked(self._detector, frame.image, frame.exposure_t_s, self._track)
        self._track = (frame.exposure_t_s, det.corners_px) if det is not None else None
        if det is None:
            self.counters.no_detection += 1
            return None
        self.counters.detections += 1
        pnp = pnp_pose(det, k)
        self._f_px = 0.5 * (k.fx_px + k.fy_px)
        if pnp is None:
            self.counters.rejected += 1
            return None
        xy = normalised(det.corners_px, k)
        if len(self._pending) >= MAX_PENDING:  # no attitude for a while: keep the newest only
            self._pending.popleft()
            self.counters.no_attitude += 1
        self._pending.append(_Pending(frame.seq, frame.exposure_t_s, det, diagonal_centre(xy), xy, pnp))
        if self.gimbal_compid is not None:
            return self._resolve_known()
        if self._attitude.t_s:
            return self._resolve(self._attitude.t_s[-1])
        return None

    def _resolve_known(self) -> VisionFix | None:
        """Resolve the detections whose exposure both the ATTITUDE and the gimbal streams cover."""
        if not self._attitude.t_s or not self._gimbal.t_s:
            return None
        return self._resolve(min(self._attitude.t_s[-1], self._gimbal.t_s[-1]))

    def _resolve(self, now_s: float) -> VisionFix | None:
        fix = None
        while self._pending:
            p = self._pending[0]
            if p.t_s > now_s:
                if p.t_s - now_s > self.cfg.max_wait_s:  # exposure far in the future: clock mismatch
                    self._pending.popleft()
                    self.counters.no_attitude += 1
                    continue
                break
            self._pending.popleft()
            f = self._fix(p)
            if f is not None:
                fix = f
        return fix

    def _exposure_attitude(self, t_s: float) -> ExposureAttitude | None:
        """The attitudes at the exposure (:class:`ExposureAttitude`) for the mount as known now;
        None while a stream does not cover t, or when a named gimbal has not yet been heard."""
        euler = attitude_at(self._attitude, t_s, self.cfg.attitude_max_gap_s)
        if euler is None:
            return None
        r_ned_body = np.array(rotation_zyx(*euler)).reshape(3, 3)
        if self.gimbal_compid is None:
            return fixed_exposure_attitude(euler, r_ned_body, self.r_body_cam)
        if self.mount is not Mount.GIMBAL:
            return None
        cam = gimbal_camera_at(self._gimbal, t_s, euler[2], self.cfg.attitude_max_gap_s)
        return None if cam is None else gimbal_exposure_attitude(euler, r_ned_body, cam)

    def _fix(self, p: _Pending) -> VisionFix | None:
        att = self._exposure_attitude(p.t_s)
        if att is None:
            self.counters.no_attitude += 1
            return None
        offset_ned = att.r_ned_body @ self.offset_frd_m
        h_vertical = vertical_range_at(self._range, self._attitude, self._vz, p.t_s, self.cfg)
        report = measure(p, att, h_vertical, offset_ned, self._f_px, self.cfg)
        if report is None:
            self.counters.no_height += 1
            return None
        self.last_report = report
        if self.on_report is not None:
            self.on_report(report)
        fix = fix_of(report, self.cfg.fix_source)
        if fix is None:
            self.counters.rejected += 1
            return None
        self.counters.fixes += 1
        return fix
