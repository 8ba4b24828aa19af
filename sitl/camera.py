"""The SITL's downward camera: a pure renderer of the deck, its fiducial pad and the ground.

Geometry is exact projective: every visible surface is a plane (the deck top at the platform's
height, the ground at ``z = ground_z_m``), so each is drawn with one homography
(:func:`plane_homography`) of its texture into the image, and the truth of any deck point is
known to the pixel (:func:`project_ned`). Camera model: pinhole, intrinsics from the
``[camera]`` table, no distortion; camera frame x right, y down, z along the optical axis
(OpenCV), R_C^I = R_B^I R_B^C with R_B^C from the mounting (docs/PAPER-MAP.md, section 1), or,
on the gimbal (``[camera] mount = "gimbal"``), the gimbal's R_C^I at the exposure (sitl/gimbal.py).

Textures are mip-mapped (``cv2.pyrDown``) and the level is chosen from the ground sample
distance at the image centre, so distant markers do not alias. The ground is a periodic
low-frequency texture, sampled from a 3x3 tiling. Sky (rays at or above the horizon) is flat
grey. Image noise is additive Gaussian, drawn once into a seeded bank and offset per frame,
so rendering is a deterministic function of (scene, pose, frame number).

Texture convention: deck texel (col c, row r) at mip level k has its centre at deck
coordinates x_d = L/2 - (2^k r + 0.5) s, y_d = (2^k c + 0.5) s - W/2 (x_d forward along the
platform heading, y_d to its right, s the level-0 texel size), which is exactly where
``pyrDown`` puts it. Seen from above with the vehicle aligned to the deck, the texture looks
as the image does (image top = forward), so the marker's top edge points along the heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from sitl.camera_config import CameraConfig, PadConfig
from sitl.dynamics import quat_from_euler

#: R_B^C of the nominal mounting: columns are the camera axes written in FRD body axes.
R_BODY_CAM_NOMINAL = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

DECK_TEXEL_M = 0.002
GROUND_TEXEL_M = 0.025
GROUND_TILE_PX = 1024
DECK_GREY = 95
PAD_WHITE = 235
MARKER_BLACK = 20
SKY_GREY = 200
NOISE_BANK = 3
NOISE_MARGIN_PX = 64
DECK_EDGE_GREY = 160
#: half-resolution pixel coordinates from full-resolution ones as ``cv2.pyrUp`` places them
#: (full pixel 2i sits on half pixel i)
_HALF_FROM_FULL = np.array([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, slots=True)
class SceneGeometry:
    """The planes the camera can see: the deck (length along heading x width) and the ground."""

    deck_length_m: float = 4.0
    deck_width_m: float = 2.0
    ground_z_m: float = 1.5
    deck_height_m: float = 1.5

    def __post_init__(self) -> None:
        if not (
            self.deck_length_m > 0
            and self.deck_width_m > 0
            and self.ground_z_m > 0
            and self.deck_height_m > 0
        ):
            raise ValueError(f"deck dimensions, ground_z_m and deck_height_m must be > 0 (got {self})")

    def deck_top_ned_m(self, platform_p_ned_m) -> tuple[float, float, float]:
        """The deck top centre: the platform's reference point, its z from the ground and deck height."""
        x, y, z = (float(c) for c in platform_p_ned_m)
        return (x, y, self.ground_z_m - self.deck_height_m + z)


@dataclass(frozen=True, slots=True)
class Intrinsics:
    """Pinhole intrinsics in OpenCV pixel coordinates (pixel centres at integers)."""

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int

    @property
    def k(self) -> np.ndarray:
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, slots=True)
class CameraPose:
    """Where the camera is: R_C^I (camera axes in NED, columns) and its centre in NED (m)."""

    r_ned_cam: np.ndarray
    p_cam_ned_m: np.ndarray


@dataclass(frozen=True, slots=True)
class Scene:
    """Everything the renderer precomputes once: textures (mip pyramids), noise bank, geometry."""

    cfg: CameraConfig
    geometry: SceneGeometry
    intrinsics: Intrinsics
    r_body_cam: np.ndarray
    deck_levels: tuple[np.ndarray, ...]
    ground_levels: tuple[np.ndarray, ...]
    noise_pos: tuple[np.ndarray, ...]
    noise_neg: tuple[np.ndarray, ...]


def intrinsics_of(cfg: CameraConfig) -> Intrinsics:
    """fx = fy = (w/2)/tan(hfov/2); principal point at the image centre."""
    f = cfg.fx_px
    return Intrinsics(f, f, (cfg.width_px - 1) / 2.0, (cfg.height_px - 1) / 2.0, cfg.width_px, cfg.height_px)


def body_to_camera_rotation(cfg: CameraConfig) -> np.ndarray:
    """R_B^C: the nominal down-looking mount turned by ``mounting_rpy_deg`` (ZYX, body axes).

    Plain math, not ``scipy.spatial.transform.Rotation``: importing scipy.spatial costs each
    SITL start ~0.4 s of CPU for this one matrix (tests/sitl/test_camera.py checks it against
    scipy's Rotation to 1e-12)."""
    roll, pitch, yaw = (math.radians(a) for a in cfg.mounting_rpy_deg)
    return quat_to_matrix(quat_from_euler(roll, pitch, yaw)) @ R_BODY_CAM_NOMINAL


def aruco_dictionary(name: str):
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def pad_texture(pad: PadConfig, texel_m: float) -> np.ndarray:
    """The pad (quiet zone + outer marker with the inner marker in its centre cell), square."""
    d = aruco_dictionary(pad.dictionary)
    cells = d.markerSize + 2
    outer_px = round(pad.outer_size_m / texel_m)
    inner_px = round(pad.inner_size_m / texel_m)
    quiet_px = round(pad.quiet_zone_cells * pad.outer_size_m / cells / texel_m)
    outer = cv2.aruco.generateImageMarker(d, pad.outer_id, outer_px, borderBits=1)
    inner = cv2.aruco.generateImageMarker(d, pad.inner_id, inner_px, borderBits=1)
    # centre cell of the outer marker: white, with the inner marker in its middle
    c0 = (outer_px - round(outer_px / cells)) // 2
    c1 = outer_px - c0
    outer[c0:c1, c0:c1] = 255
    i0 = (outer_px - inner_px) // 2
    outer[i0 : i0 + inner_px, i0 : i0 + inner_px] = inner
    side = outer_px + 2 * quiet_px
    tex = np.full((side, side), 255, np.uint8)
    tex[quiet_px : quiet_px + outer_px, quiet_px : quiet_px + outer_px] = outer
    # map the 0/255 marker onto the paint's grey levels
    return np.where(tex > 127, PAD_WHITE, MARKER_BLACK).astype(np.uint8)


def deck_texture(pad: PadConfig, geometry: SceneGeometry, texel_m: float = DECK_TEXEL_M) -> np.ndarray:
    """Deck top: grey, a thin painted edge, the pad centred. Rows run aft, columns to the right."""
    rows = round(geometry.deck_length_m / texel_m)
    cols = round(geometry.deck_width_m / texel_m)
    tex = np.full((rows, cols), DECK_GREY, np.uint8)
    edge = max(1, round(0.05 / texel_m))
    tex[:edge, :] = tex[-edge:, :] = tex[:, :edge] = tex[:, -edge:] = DECK_EDGE_GREY
    pad_img = pad_texture(pad, texel_m)
    side = pad_img.shape[0]
    if side > min(rows, cols):
        raise ValueError(f"the pad ({side * texel_m:.2f} m with its quiet zone) does not fit on the deck")
    r0 = (rows - side) // 2
    c0 = (cols - side) // 2
    tex[r0 : r0 + side, c0 : c0 + side] = pad_img
    return tex


def ground_texture(rng: np.random.Generator, size_px: int = GROUND_TILE_PX) -> np.ndarray:
    """A periodic grass/earth-like texture: low-pass filtered noise (so it tiles seamlessly)."""
    white = rng.standard_normal((size_px, size_px))
    fy = np.fft.fftfreq(size_px)[:, None]
    fx = np.fft.rfftfreq(size_px)[None, :]  # a real field: half the spectrum (half the FFT work)
    k = np.sqrt(fx * fx + fy * fy) * size_px
    spectrum = np.fft.rfft2(white) / (1.0 + (k / 6.0) ** 2) ** 1.5
    field = np.fft.irfft2(spectrum, s=white.shape)
    field = (field - field.mean()) / (field.std() + 1e-12)
    return np.clip(120.0 + 25.0 * field, 30, 220).astype(np.uint8)


def _pyramid(img: np.ndarray, levels: int, border: int) -> tuple[np.ndarray, ...]:
    out = [img]
    for _ in range(levels - 1):
        if min(out[-1].shape) < 16:
            break
        out.append(cv2.pyrDown(out[-1], borderType=border))
    return tuple(out)


def make_scene(cfg: CameraConfig, geometry: SceneGeometry | None = None, seed: int = 0) -> Scene:
    """Precompute the textures and the noise bank (deterministic in ``seed``)."""
    geometry = geometry or SceneGeometry()
    rng = np.random.default_rng(seed)
    deck = deck_texture(cfg.pad, geometry)
    ground = ground_texture(rng)
    h, w = cfg.height_px + NOISE_MARGIN_PX, cfg.width_px + NOISE_MARGIN_PX
    pos, neg = [], []
    for _ in range(NOISE_BANK if cfg.noise_sigma > 0 else 0):
        n = np.rint(rng.normal(0.0, cfg.noise_sigma, (h, w)))
        pos.append(np.clip(n, 0, 255).astype(np.uint8))
        neg.append(np.clip(-n, 0, 255).astype(np.uint8))
    return Scene(
        cfg=cfg,
        geometry=geometry,
        intrinsics=intrinsics_of(cfg),
        r_body_cam=body_to_camera_rotation(cfg),
        deck_levels=_pyramid(deck, 6, cv2.BORDER_REPLICATE),
        ground_levels=tuple(np.tile(g, (3, 3)) for g in _pyramid(ground, 7, cv2.BORDER_WRAP)),
        noise_pos=tuple(pos),
        noise_neg=tuple(neg),
    )


def quat_to_matrix(q_wxyz) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z); here body FRD -> NED."""
    w, x, y, z = (float(c) for c in q_wxyz)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (n > 0 and math.isfinite(n)):
        raise ValueError(f"not a usable quaternion: {q_wxyz!r}")
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def camera_pose(scene: Scene, p_body_ned_m, q_wxyz, r_ned_cam: np.ndarray | None = None) -> CameraPose:
    """R_C^I = R_B^I R_B^C (or the gimbal's ``r_ned_cam``) and the camera centre p_Q + R_B^I offset."""
    r_ned_body = quat_to_matrix(q_wxyz)
    p = np.asarray(p_body_ned_m, dtype=float) + r_ned_body @ np.asarray(scene.cfg.offset_frd_m, dtype=float)
    if r_ned_cam is not None:
        return CameraPose(np.asarray(r_ned_cam, dtype=float), p)
    return CameraPose(r_ned_body @ scene.r_body_cam, p)


def plane_homography(intr: Intrinsics, pose: CameraPose, origin_ned_m, axis_a_ned, axis_b_ned) -> np.ndarray:
    """H with pixel ~ H [a, b, 1]^T for the plane point origin + a axis_a + b axis_b (metres).

    pixel ~ K R_C^I^T (P - c) = K R_C^I^T [axis_a, axis_b, origin - c] [a, b, 1]^T: the camera
    frame of eq. (4), p_C = R_C^I^T p, and the projection of eq. (5), u = x_c/z_c, v = y_c/z_c,
    taken to pixels by the intrinsics K.
    """
    m = np.column_stack([axis_a_ned, axis_b_ned, np.asarray(origin_ned_m, float) - pose.p_cam_ned_m])
    return intr.k @ pose.r_ned_cam.T @ m


def deck_axes(yaw_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Deck forward (x_d) and right (y_d) unit vectors in NED for a platform heading."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([c, s, 0.0]), np.array([-s, c, 0.0])


def deck_homography(scene: Scene, pose: CameraPose, platform_p_ned_m, platform_yaw_rad: float) -> np.ndarray:
    """The exact homography from deck-plane coordinates (x_d, y_d) in metres to image pixels."""
    ax, ay = deck_axes(platform_yaw_rad)
    return plane_homography(scene.intrinsics, pose, platform_p_ned_m, ax, ay)


def project_ned(scene: Scene, pose: CameraPose, points_ned_m) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) of NED points, and their depth z_c (N,) (> 0 in front of the camera)."""
    pts = np.atleast_2d(np.asarray(points_ned_m, float))
    pc = (pts - pose.p_cam_ned_m) @ pose.r_ned_cam
    k = scene.intrinsics
    with np.errstate(divide="ignore", invalid="ignore"):
        px = np.column_stack(
            [k.fx_px * pc[:, 0] / pc[:, 2] + k.cx_px, k.fy_px * pc[:, 1] / pc[:, 2] + k.cy_px]
        )
    return px, pc[:, 2]


def pad_corners_ned(scene: Scene, platform_p_ned_m, platform_yaw_rad: float, size_m: float) -> np.ndarray:
    """A pad marker's corners in NED, in ArUco order (top-left, top-right, bottom-right, bottom-left)."""
    ax, ay = deck_axes(platform_yaw_rad)
    hs = size_m / 2.0
    o = np.asarray(platform_p_ned_m, float)
    return np.array(
        [o + hs * ax - hs * ay, o + hs * ax + hs * ay, o - hs * ax + hs * ay, o - hs * ax - hs * ay]
    )


def _texture_map(texel_m: float, level: int, x0_m: float, y0_m: float, row_sign: float) -> np.ndarray:
    """[a, b, 1]^T = M [col, row, 1]^T for a mip level (see the module docstring)."""
    s = texel_m * (1 << level)
    # a (first plane axis) runs with rows times row_sign; b with columns
    return np.array(
        [
            [0.0, row_sign * s, x0_m + row_sign * 0.5 * texel_m],
            [s, 0.0, y0_m + 0.5 * texel_m],
            [0.0, 0.0, 1.0],
        ]
    )


def _centre_tile(h_tex: np.ndarray, tile_px: int, k: Intrinsics) -> np.ndarray:
    """Shift a periodic texture's homography so the image centre samples the middle of a 3x3 tiling.

    The ground is periodic with ``tile_px``; the renderer samples a 3x3 tiling of it (fast
    in-bounds warps instead of ``BORDER_WRAP``'s slow path), so only the texel offset modulo the
    tile matters. Pixels beyond the tiling (far towards the horizon) replicate its edge.
    """
    c = np.linalg.solve(h_tex, np.array([k.cx_px, k.cy_px, 1.0]))
    if abs(c[2]) < 1e-12:
        return h_tex
    cx, cy = c[0] / c[2], c[1] / c[2]
    if not (math.isfinite(cx) and math.isfinite(cy)):
        return h_tex
    dx = (math.floor(cx / tile_px) - 1) * tile_px
    dy = (math.floor(cy / tile_px) - 1) * tile_px
    return h_tex @ np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


def _mip_level(texel_m: float, depth_m: float, f_px: float, n_levels: int) -> int:
    if not (depth_m > 0 and math.isfinite(depth_m)):
        return n_levels - 1
    ratio = depth_m / (f_px * texel_m)
    if ratio <= 1.0:
        return 0
    return min(n_levels - 1, math.floor(math.log2(ratio)))


def _centre_depth(pose: CameraPose, plane_z_m: float) -> float:
    axis = pose.r_ned_cam[:, 2]
    if axis[2] <= 1e-6:
        return math.inf
    return (plane_z_m - pose.p_cam_ned_m[2]) / axis[2]


NEAR_M = 0.01


def _visible_polygon_px(scene: Scene, pose: CameraPose, polygon_ned_m: np.ndarray) -> np.ndarray | None:
    """Pixels of a convex planar polygon's part in front of the camera (clipped at z_c = 1 cm).

    The part behind the camera is invisible; clipping it first keeps the projected polygon
    exact (an unclipped vertex behind the camera would project to the wrong side), so the
    deck's bounding box and its covering test stay tight at low height and high tilt.
    """
    pc = (np.asarray(polygon_ned_m, float) - pose.p_cam_ned_m) @ pose.r_ned_cam
    out = []
    n = len(pc)
    for i in range(n):
        a, b = pc[i], pc[(i + 1) % n]
        a_in, b_in = a[2] >= NEAR_M, b[2] >= NEAR_M
        if a_in:
            out.append(a)
        if a_in != b_in:
            t = (NEAR_M - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    if len(out) < 3:
        return None
    q = np.array(out)
    k = scene.intrinsics
    return np.column_stack([k.fx_px * q[:, 0] / q[:, 2] + k.cx_px, k.fy_px * q[:, 1] / q[:, 2] + k.cy_px])


def _sky_polygon(scene: Scene, pose: CameraPose) -> np.ndarray | None:
    """The image region whose rays point at or above the horizon (a clipped half-plane), or None."""
    k = scene.intrinsics
    r3 = pose.r_ned_cam[2]  # down component of R_C^I x for camera vector x
    # down(x_px, y_px) = r3 . K^-1 [x, y, 1] = a x + b y + c
    a = r3[0] / k.fx_px
    b = r3[1] / k.fy_px
    c = r3[2] - a * k.cx_px - b * k.cy_px
    w, h = k.width_px, k.height_px
    rect = [(-1.0, -1.0), (w + 0.0, -1.0), (w + 0.0, h + 0.0), (-1.0, h + 0.0)]
    eps = 1e-3 * math.hypot(r3[0], r3[1]) + 1e-9

    def down(p):
        return a * p[0] + b * p[1] + c - eps

    poly = []
    for i, p in enumerate(rect):
        q = rect[(i + 1) % 4]
        dp, dq = down(p), down(q)
        if dp <= 0:
            poly.append(p)
        if (dp <= 0) != (dq <= 0):
            t = dp / (dp - dq)
            poly.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
    if len(poly) < 3:
        return None
    return np.array(poly, dtype=np.float64)


def render(
    scene: Scene,
    p_body_ned_m,
    q_wxyz,
    platform_p_ned_m,
    platform_yaw_rad: float,
    frame_index: int = 0,
    r_ned_cam: np.ndarray | None = None,
) -> np.ndarray:
    """The grey image (H x W uint8) the camera sees from the vehicle's true pose.

    ``r_ned_cam``: the camera's R_C^I when it is not the body mounting's (a gimbal, sitl/gimbal.py)."""
    k, geo = scene.intrinsics, scene.geometry
    size = (k.width_px, k.height_px)
    pose = camera_pose(scene, p_body_ned_m, q_wxyz, r_ned_cam)
    cam_z = float(pose.p_cam_ned_m[2])
    img = np.full((k.height_px, k.width_px), SKY_GREY, np.uint8)
    deck_z = float(platform_p_ned_m[2])
    deck_covers_all = False
    deck_visible = True
    corners_px: np.ndarray | None = None
    if cam_z < deck_z - 1e-4:
        hd = deck_homography(scene, pose, platform_p_ned_m, platform_yaw_rad)
        ax, ay = deck_axes(platform_yaw_rad)
        hl, hw = geo.deck_length_m / 2, geo.deck_width_m / 2
        o = np.asarray(platform_p_ned_m, float)
        corners = np.array(
            [o + hl * ax - hw * ay, o + hl * ax + hw * ay, o - hl * ax + hw * ay, o - hl * ax - hw * ay]
        )
        corners_px = _visible_polygon_px(scene, pose, corners)
        if corners_px is not None:
            poly = corners_px.astype(np.float32).reshape(-1, 1, 2)
            img_corners = [
                (0, 0),
                (k.width_px - 1, 0),
                (k.width_px - 1, k.height_px - 1),
                (0, k.height_px - 1),
            ]
            deck_covers_all = all(cv2.pointPolygonTest(poly, pt, False) >= 0 for pt in img_corners)
        else:
            deck_visible = False  # wholly behind the camera
    if not deck_covers_all and cam_z < geo.ground_z_m - 1e-4:
        # the ground is low-frequency: drawn at half resolution, then scaled up by pyrUp (a quarter
        # of the warp; pyrUp's 5-tap kernel costs a third of a bilinear resize)
        level = _mip_level(
            GROUND_TEXEL_M, _centre_depth(pose, geo.ground_z_m), k.fx_px / 2, len(scene.ground_levels)
        )
        north, east = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
        hg = plane_homography(k, pose, (0.0, 0.0, geo.ground_z_m), north, east)
        tex = scene.ground_levels[level]
        h_tex = _centre_tile(hg @ _texture_map(GROUND_TEXEL_M, level, 0.0, 0.0, -1.0), tex.shape[0] // 3, k)
        half = (k.width_px // 2, k.height_px // 2)
        small = cv2.warpPerspective(
            tex, _HALF_FROM_FULL @ h_tex, half, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        cv2.pyrUp(small, dst=img, dstsize=size)
    if cam_z < deck_z - 1e-4 and deck_visible:
        level = _mip_level(DECK_TEXEL_M, _centre_depth(pose, deck_z), k.fx_px, len(scene.deck_levels))
        m = _texture_map(DECK_TEXEL_M, level, geo.deck_length_m / 2, -geo.deck_width_m / 2, -1.0)
        h_tex = hd @ m
        if corners_px is not None:
            x0 = max(0, math.floor(corners_px[:, 0].min()) - 1)
            y0 = max(0, math.floor(corners_px[:, 1].min()) - 1)
            x1 = min(k.width_px, math.ceil(corners_px[:, 0].max()) + 2)
            y1 = min(k.height_px, math.ceil(corners_px[:, 1].max()) + 2)
        else:
            x0, y0, x1, y1 = 0, 0, k.width_px, k.height_px
        if x1 > x0 and y1 > y0:
            shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
            roi = img[y0:y1, x0:x1]  # a view: OpenCV writes into it in place
            # outside the texture the warp gives the deck's edge paint (a constant border costs
            # two thirds of a transparent one); the deck's outline then masks what is deck
            warp: dict[str, Any] = dict(
                flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=DECK_EDGE_GREY
            )
            if deck_covers_all:
                out = cv2.warpPerspective(
                    scene.deck_levels[level], shift @ h_tex, (x1 - x0, y1 - y0), dst=roi, **warp
                )
            else:
                deck = cv2.warpPerspective(
                    scene.deck_levels[level], shift @ h_tex, (x1 - x0, y1 - y0), **warp
                )
                mask = np.zeros_like(deck)
                assert corners_px is not None  # (the deck does not fill the view: its outline is known)
                outline = np.rint((corners_px - (x0, y0)) * 16.0).astype(np.int32)
                cv2.fillConvexPoly(mask, outline, 255, shift=4)
                out = cv2.copyTo(deck, mask, roi)
            if out is not roi:  # (should OpenCV ever hand back a new array)
                img[y0:y1, x0:x1] = out
    sky = _sky_polygon(scene, pose)
    if sky is not None:
        cv2.fillConvexPoly(img, np.rint(sky).astype(np.int32), SKY_GREY)
    if scene.noise_pos:
        i = frame_index % len(scene.noise_pos)
        ox = (frame_index * 37) % NOISE_MARGIN_PX
        oy = (frame_index * 53) % NOISE_MARGIN_PX
        sl = np.s_[oy : oy + k.height_px, ox : ox + k.width_px]
        cv2.add(img, scene.noise_pos[i][sl], dst=img)
        cv2.subtract(img, scene.noise_neg[i][sl], dst=img)
    return img


def truth_pad_centre_px(
    scene: Scene, p_body_ned_m, q_wxyz, platform_p_ned_m, r_ned_cam: np.ndarray | None = None
) -> tuple[np.ndarray, float]:
    """Where the pad centre (p_R) lands in the image, and its depth z_c (m)."""
    pose = camera_pose(scene, p_body_ned_m, q_wxyz, r_ned_cam)
    px, depth = project_ned(scene, pose, [platform_p_ned_m])
    return px[0], float(depth[0])
