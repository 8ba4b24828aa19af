"""The 2-axis gimbal's kinematics and joint dynamics against analytic results (sitl/gimbal.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sitl import gimbal as g
from sitl.camera import R_BODY_CAM_NOMINAL, quat_to_matrix
from sitl.gimbal_config import GimbalConfig

CFG = GimbalConfig()
DOWN = np.array([0.0, 0.0, 1.0])


def r_b(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    return Rotation.from_euler("ZYX", [yaw_deg, pitch_deg, roll_deg], degrees=True).as_matrix()


def settle(cmd: g.GimbalCommand, r: np.ndarray, state: g.GimbalState | None = None, cfg=CFG) -> g.GimbalState:
    s = state or g.GimbalState()
    for _ in range(2000):
        s = g.step(cfg, s, cmd, r, 0.001)
    return s


def test_level_vehicle_down_is_the_fixed_mount():
    s = settle(g.GimbalCommand(), r_b(0, 0, 30))
    assert s.roll_joint_rad == pytest.approx(0.0, abs=1e-12)
    assert s.pitch_joint_rad == pytest.approx(-math.pi / 2, abs=1e-12)
    np.testing.assert_allclose(g.r_ned_cam(r_b(0, 0, 30), s), r_b(0, 0, 30) @ R_BODY_CAM_NOMINAL, atol=1e-12)


@pytest.mark.parametrize("att", [(20, 0, 0), (0, -25, 40), (15, 30, -120), (-35, 20, 170)])
def test_tilted_vehicle_within_limits_camera_stays_down(att):
    r = r_b(*att)
    s = settle(g.GimbalCommand(), r)
    np.testing.assert_allclose(g.r_ned_gimbal(r, s)[:, 0], DOWN, atol=1e-9)  # the optical axis
    # analytic joints: a = -phi for a pure roll; b = -90 deg - theta for a pure pitch
    if att[1] == 0:
        assert s.roll_joint_rad == pytest.approx(-math.radians(att[0]), abs=1e-9)
    if att[0] == 0:
        assert s.pitch_joint_rad == pytest.approx(-math.pi / 2 - math.radians(att[1]), abs=1e-9)


def test_earth_frame_roll_and_pitch_command_are_met():
    r = r_b(10, -15, 50)
    cmd = g.GimbalCommand(math.radians(5), math.radians(-40))
    s = settle(cmd, r)
    roll, pitch, _ = g.euler_zyx(g.r_ned_gimbal(r, s))
    assert roll == pytest.approx(cmd.roll_rad, abs=1e-9)
    assert pitch == pytest.approx(cmd.pitch_rad, abs=1e-9)


def test_beyond_the_limits_it_saturates():
    r = r_b(60, 0, 0)  # the roll joint would need -60 deg, it has -45
    s = settle(g.GimbalCommand(), r)
    assert s.roll_joint_rad == pytest.approx(math.radians(CFG.roll_min_deg), abs=1e-12)
    axis = g.r_ned_gimbal(r, s)[:, 0]
    # the optical axis is 15 deg off the vertical, towards the vehicle's roll
    assert math.degrees(math.acos(axis[2])) == pytest.approx(15.0, abs=1e-9)
    s2 = settle(g.GimbalCommand(pitch_rad=math.radians(-90)), r_b(0, -60, 0))  # b would be -30: fine
    assert s2.pitch_joint_rad == pytest.approx(math.radians(-30), abs=1e-9)
    s3 = settle(g.GimbalCommand(pitch_rad=math.radians(-90)), r_b(0, 60, 0))  # b would be -150, limit -135
    assert s3.pitch_joint_rad == pytest.approx(math.radians(CFG.pitch_min_deg), abs=1e-12)


def test_rate_limit_and_first_order_response():
    cfg = GimbalConfig(rate_limit_deg_s=90.0, tau_s=0.05)
    r = r_b(0, 0, 0)
    cmd = g.GimbalCommand(pitch_rad=0.0)  # from straight down to the horizon: 90 deg
    s = g.GimbalState()
    dt = 0.01
    prev = s.pitch_joint_rad
    for _ in range(400):
        s = g.step(cfg, s, cmd, r, dt)
        assert abs(s.pitch_joint_rad - prev) <= math.radians(90.0) * dt + 1e-12
        prev = s.pitch_joint_rad
    assert s.pitch_joint_rad == pytest.approx(0.0, abs=1e-9)
    # a small step is first order: after one tau, 1 - 1/e of the way
    fast = GimbalConfig(rate_limit_deg_s=2000.0, tau_s=0.05)
    s = g.GimbalState()
    cmd = g.GimbalCommand(pitch_rad=-math.pi / 2 + 0.01)
    for _ in range(5):
        s = g.step(fast, s, cmd, r, 0.01)
    assert s.pitch_joint_rad + math.pi / 2 == pytest.approx(0.01 * (1 - math.exp(-1)), rel=1e-9)


def test_quaternion_helpers_match_scipy():
    rng = np.random.default_rng(3)
    for _ in range(50):
        rot = Rotation.random(random_state=rng)
        q = g.quat_from_matrix(rot.as_matrix())
        x, y, z, w = rot.as_quat()
        ref = np.array([w, x, y, z]) * (1 if w >= 0 else -1)
        np.testing.assert_allclose(q, ref, atol=1e-12)
        np.testing.assert_allclose(quat_to_matrix(q), rot.as_matrix(), atol=1e-12)


def test_vehicle_frame_status_composes_back_to_earth():
    r = r_b(12, -8, 135)
    s = settle(g.GimbalCommand(pitch_rad=math.radians(-60)), r)
    q_v, delta_yaw = g.vehicle_frame_status(r, s)
    assert delta_yaw == pytest.approx(math.radians(135), abs=1e-12)
    c, sn = math.cos(delta_yaw), math.sin(delta_yaw)
    rz = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(rz @ quat_to_matrix(q_v), g.r_ned_gimbal(r, s), atol=1e-12)


def test_config_refuses_bad_limits():
    with pytest.raises(ValueError, match="-90"):
        GimbalConfig(pitch_max_deg=-100.0)
    with pytest.raises(ValueError, match="status_rate_hz"):
        GimbalConfig(status_rate_hz=10.0)


def test_the_camera_on_the_gimbal_renders_a_tilted_vehicle_as_a_level_one():
    """Rolled 20 deg and pitched -10 deg, the gimbal holds the image a level vehicle's fixed camera
    takes. Looking straight down, the roll-then-pitch joints undo the ZYX attitude's roll and pitch
    exactly, so the camera's yaw is the vehicle's (no 2-axis residual at the nadir)."""
    from sitl.camera import make_scene, render, truth_pad_centre_px
    from sitl.camera_config import CameraConfig

    scene = make_scene(CameraConfig(noise_sigma=0.0), seed=1)
    p_body, pad = (0.4, -0.3, -3.0), (0.0, 0.0, 0.0)
    q_level = g.quat_from_matrix(r_b(0, 0, 30))
    r_tilt = r_b(20, -10, 30)
    s = settle(g.GimbalCommand(), r_tilt)
    r_cam = g.r_ned_cam(r_tilt, s)
    np.testing.assert_allclose(r_cam, r_b(0, 0, 30) @ R_BODY_CAM_NOMINAL, atol=1e-9)
    px_fixed, _ = truth_pad_centre_px(scene, p_body, q_level, pad)
    px_gimbal, _ = truth_pad_centre_px(scene, p_body, g.quat_from_matrix(r_tilt), pad, r_cam)
    np.testing.assert_allclose(px_gimbal, px_fixed, atol=1e-6)
    img = render(scene, p_body, g.quat_from_matrix(r_tilt), pad, 0.0, 0, r_cam)
    ref = render(scene, p_body, q_level, pad, 0.0, 0)
    assert np.mean(np.abs(img.astype(int) - ref.astype(int))) < 0.5


@pytest.mark.parametrize("att", [(0, 0, 0), (20, -10, 40), (-15, 25, -100)])
def test_a_pointing_direction_is_reached_through_the_roll_joint(att):
    """pitch -60 deg, 30 deg right of the heading: the optical axis along Rz(psi + yaw)(cos p, 0, -sin p)."""
    r = r_b(*att)
    s = settle(g.GimbalCommand(0.0, math.radians(-60), math.radians(30)), r)
    psi, p = math.radians(att[2] + 30), math.radians(-60)
    want = [math.cos(p) * math.cos(psi), math.cos(p) * math.sin(psi), -math.sin(p)]
    np.testing.assert_allclose(g.r_ned_gimbal(r, s)[:, 0], want, atol=1e-9)
