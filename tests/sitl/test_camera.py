"""SITL camera renderer: exact pinhole geometry of the deck plane, the nested pad, occlusion.

The reference for "where a deck point lands in the image" is OpenCV's own projectPoints with
the camera pose written independently here (rvec/tvec from R_C^I and the camera centre), not
the renderer's functions.
"""

import dataclasses
import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from missionfile import MissionFileError, loads
from sitl.camera import (
    SKY_GREY,
    SceneGeometry,
    body_to_camera_rotation,
    camera_pose,
    deck_homography,
    make_scene,
    pad_corners_ned,
    render,
)
from sitl.camera_config import CameraConfig, load_camera_config

pytestmark = pytest.mark.timeout(60)

CFG = CameraConfig(noise_sigma=0.0)
SCENE = make_scene(CFG, SceneGeometry(), seed=3)
K = np.array([[320.0, 0, 319.5], [0, 320.0, 239.5], [0, 0, 1]])
R_B_C = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])


def q_of(roll, pitch, yaw):
    return tuple(Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat(scalar_first=True))


def reference_pixels(points_ned, p_body, q):
    """Independent pinhole: R_C^I = R_B^I R_B^C, x_c = R_C^I^T (P - c), via cv2.projectPoints."""
    r_ned_cam = Rotation.from_quat(q, scalar_first=True).as_matrix() @ R_B_C
    rvec, _ = cv2.Rodrigues(r_ned_cam.T)
    tvec = -r_ned_cam.T @ np.asarray(p_body, float)
    px, _ = cv2.projectPoints(np.asarray(points_ned, float), rvec, tvec, K, None)
    return px.reshape(-1, 2)


def detector():
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_50)
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    p.minMarkerPerimeterRate = 0.1
    return cv2.aruco.ArucoDetector(d, p)


def test_intrinsics_follow_the_fov():
    assert CFG.fx_px == pytest.approx(320.0)  # 640 px, 90 deg: f = 320 / tan 45
    k = SCENE.intrinsics
    assert (k.cx_px, k.cy_px) == (319.5, 239.5)


def test_deck_homography_is_the_pinhole_projection():
    p_body, q = (0.4, -0.3, -2.2), q_of(0.1, -0.15, 0.7)
    plat, yaw = (0.2, 0.1, 0.0), -0.4
    pose = camera_pose(SCENE, p_body, q)
    h = deck_homography(SCENE, pose, plat, yaw)
    rng = np.random.default_rng(0)
    pts_deck = rng.uniform([-2, -1], [2, 1], size=(20, 2))
    c, s = math.cos(yaw), math.sin(yaw)
    pts_ned = np.array([[plat[0] + c * x - s * y, plat[1] + s * x + c * y, plat[2]] for x, y in pts_deck])
    got = (h @ np.column_stack([pts_deck, np.ones(20)]).T).T
    got = got[:, :2] / got[:, 2:]
    np.testing.assert_allclose(got, reference_pixels(pts_ned, p_body, q), atol=1e-9)


@pytest.mark.parametrize(
    ("height_m", "marker_id"),
    [(0.35, 3), (1.0, 3), (4.0, 0), (9.5, 0)],
)
def test_pad_corners_render_where_the_pinhole_puts_them(height_m, marker_id):
    """The detected marker's corners match the true projection to a fraction of a pixel."""
    p_body = (0.05 * height_m, -0.04 * height_m, -height_m)
    q = q_of(0.05, -0.08, 0.3)
    yaw = 0.25
    img = render(SCENE, p_body, q, (0.0, 0.0, 0.0), yaw, 0)
    corners, ids, _ = detector().detectMarkers(img)
    assert ids is not None and marker_id in ids.ravel()
    found = corners[list(ids.ravel()).index(marker_id)].reshape(4, 2)
    size = CFG.pad.inner_size_m if marker_id == 3 else CFG.pad.outer_size_m
    truth = reference_pixels(pad_corners_ned(SCENE, (0, 0, 0), yaw, size), p_body, q)
    assert np.max(np.linalg.norm(found - truth, axis=1)) < 0.6


def test_marker_top_edge_points_along_the_platform_heading():
    """Vehicle aligned with the deck: the marker appears upright (corner 0 top-left)."""
    img = render(SCENE, (0, 0, -3.0), q_of(0, 0, 0.5), (0, 0, 0), 0.5, 0)
    corners, _ids, _ = detector().detectMarkers(img)
    c = corners[0].reshape(4, 2)
    assert c[0, 1] < c[3, 1] and c[0, 0] < c[1, 0]  # top-left above bottom-left, left of top-right


def test_pad_out_of_view_gives_no_marker():
    # 12 m to the side of the deck, looking straight down: ground only
    img = render(SCENE, (12.0, 0.0, -3.0), q_of(0, 0, 0), (0, 0, 0), 0.0, 0)
    _, ids, _ = detector().detectMarkers(img)
    assert ids is None or len(ids) == 0
    assert 60 < float(img.mean()) < 180  # textured ground, not a blank frame


def test_the_deck_edge_occludes_the_ground_exactly():
    """A pixel just inside the deck's projected edge is deck grey, just outside it ground."""
    p_body, q = (1.6, 0.0, -1.5), q_of(0, 0, 0)
    img = render(SCENE, p_body, q, (0, 0, 0), 0.0, 0)
    corner_px = reference_pixels([[2.0, 0.5, 0.0], [2.0, -0.5, 0.0]], p_body, q)
    # the deck's front edge (x_d = 2) is a horizontal image line; 2 cm painted edge is 160 grey
    row = corner_px[0, 1]
    col = round(corner_px[:, 0].mean())
    assert img[math.ceil(row) + 2, col] == 160
    below = img[: math.floor(row) - 2, col]
    assert not np.any(below == 160)


def test_rendering_is_deterministic_and_noise_varies_per_frame():
    scene = make_scene(CameraConfig(noise_sigma=2.0), seed=5)
    args = ((0.0, 0.0, -2.0), q_of(0, 0, 0), (0, 0, 0), 0.0)
    a = render(scene, *args, frame_index=4)
    b = render(make_scene(CameraConfig(noise_sigma=2.0), seed=5), *args, frame_index=4)
    c = render(scene, *args, frame_index=5)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    clean = render(make_scene(CameraConfig(noise_sigma=0.0), seed=5), *args, frame_index=4)
    diff = a.astype(float) - clean.astype(float)
    assert 1.5 < diff.std() < 2.5


def test_sky_above_the_horizon_and_below_the_deck():
    # pitched up 80 deg: the top of the image (forward) looks above the horizon
    img = render(SCENE, (0, 0, -2.0), q_of(0, math.radians(80), 0), (0, 0, 0), 0.0, 0)
    assert np.all(img[:20] == SKY_GREY)
    # camera under the deck top (standing on the ground beside the platform): ground only, no crash
    img = render(SCENE, (-4.0, -2.0, 1.35), q_of(0, 0, 0), (0, 0, 0), 0.0, 0)
    assert img.shape == (480, 640)


def test_bad_quaternion_is_refused():
    with pytest.raises(ValueError, match="quaternion"):
        render(SCENE, (0, 0, -2.0), (0.0, 0.0, 0.0, 0.0), (0, 0, 0), 0.0, 0)


def test_camera_table_binds_and_refuses_bad_keys():
    cfg = load_camera_config(loads("[camera]\njpeg_quality = 70\n[camera.pad]\nouter_id = 7\n", "m.toml"))
    assert cfg.jpeg_quality == 70 and cfg.pad.outer_id == 7
    with pytest.raises(MissionFileError, match=r"m.toml: \[camera\] jpg_quality: unknown key"):
        load_camera_config(loads("[camera]\njpg_quality = 70\n", "m.toml"))
    with pytest.raises(MissionFileError, match="drop_probability"):
        load_camera_config(loads("[camera]\ndrop_probability = 1.5\n", "m.toml"))
    with pytest.raises(MissionFileError, match="inner_size_m"):
        load_camera_config(loads("[camera.pad]\ninner_size_m = 0.5\n", "m.toml"))


def test_mounting_rotation_turns_the_image():
    """A camera yawed 90 deg on its mount sees the pad rotated by 90 deg in the image."""
    scene = make_scene(dataclasses.replace(CFG, mounting_rpy_deg=(0.0, 0.0, 90.0)), seed=3)
    p_body, q = (0.0, 0.0, -3.0), q_of(0, 0, 0)
    img = render(scene, p_body, q, (0, 0, 0), 0.0, 0)
    corners, _ids, _ = detector().detectMarkers(img)
    c = corners[0].reshape(4, 2)
    top = c[1] - c[0]  # the marker's top edge, along the deck's y
    assert abs(top[0]) < 1.0 and abs(top[1]) > 100  # vertical in the turned image


def test_deck_partly_behind_the_camera_is_still_exact():
    """Low and pitched 35 deg: the deck's far corners lie behind the camera (clipped at the near
    plane); the pad still lands where the pinhole puts it."""
    p_body, q = (-0.15, 0.0, -0.4), q_of(0.0, math.radians(35), 0.0)
    pose = camera_pose(SCENE, p_body, q)
    corners = pad_corners_ned(SCENE, (0, 0, 0), 0.0, 4.0)  # a 4 m square around p_R: beyond the deck
    depth = (corners - pose.p_cam_ned_m) @ pose.r_ned_cam[:, 2]
    assert np.any(depth < 0)
    img = render(SCENE, p_body, q, (0, 0, 0), 0.0, 0)
    corners_px, ids, _ = detector().detectMarkers(img)
    assert ids is not None and 3 in ids.ravel()
    found = corners_px[list(ids.ravel()).index(3)].reshape(4, 2)
    truth = reference_pixels(pad_corners_ned(SCENE, (0, 0, 0), 0.0, 0.14), p_body, q)
    assert np.max(np.linalg.norm(found - truth, axis=1)) < 0.6


ANGLE_DEG = st.floats(-180.0, 180.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(ANGLE_DEG, ANGLE_DEG, ANGLE_DEG)
def test_mounting_rotation_is_scipys_intrinsic_zyx(roll, pitch, yaw):
    """R_B^C = Rz(yaw) Ry(pitch) Rx(roll) R_B^C_nominal, against scipy's Rotation to 1e-12."""
    cfg = dataclasses.replace(CFG, mounting_rpy_deg=(roll, pitch, yaw))
    ref = Rotation.from_euler("ZYX", [yaw, pitch, roll], degrees=True).as_matrix() @ R_B_C
    assert np.allclose(body_to_camera_rotation(cfg), ref, rtol=0.0, atol=1e-12)
