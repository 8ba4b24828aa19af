"""The local camera source (OpenCV VideoCapture) behind the same front end, tested with a video
file generated here from the SITL renderer at known poses."""

import math

import cv2
import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from scipy.spatial.transform import Rotation

from companion.camera_source import CameraSourceError, VideoCaptureSource, pump
from companion.vision import VisionFrontEnd
from companion.vision_config import CameraIntrinsics, VisionConfig
from sitl.camera import make_scene, render
from sitl.camera_config import CameraConfig

pytestmark = pytest.mark.timeout(60)

FPS = 30.0


def pose(i):
    h = 4.0 - 0.3 * i
    euler = (0.1 * math.sin(i), -0.05, 0.3 + 0.1 * i)
    return (0.2, -0.1 * i, -h), euler


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "descent.avi"
    scene = make_scene(CameraConfig(noise_sigma=1.0), seed=9)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (640, 480), isColor=True)
    assert writer.isOpened()
    for i in range(8):
        p, e = pose(i)
        q = tuple(Rotation.from_euler("ZYX", e[::-1]).as_quat(scalar_first=True))
        writer.write(cv2.cvtColor(render(scene, p, q, (0, 0, 0), 0.0, i), cv2.COLOR_GRAY2BGR))
    writer.release()
    return path


def feed_autopilot(fe, t_s, p, euler, mav, parser):
    r3 = Rotation.from_euler("ZYX", euler[::-1]).as_matrix()[:, 2]
    cm = round(-p[2] / r3[2] * 100)
    ms = round(t_s * 1000)
    for m in (
        mavlink.MAVLink_distance_sensor_message(ms, 10, 4000, cm, 0, 0, 25, 0),
        mavlink.MAVLink_attitude_message(ms, *euler, 0, 0, 0),
        mavlink.MAVLink_attitude_message(ms + 10, *euler, 0, 0, 0),  # the next 100 Hz sample
    ):
        for x in parser.parse_buffer(m.pack(mav)):
            fe.on_message(x)
        mav.seq = (mav.seq + 1) % 256


def test_video_file_frames_give_fixes_on_the_file_clock(video):
    k = CameraIntrinsics(320.0, 320.0, 319.5, 239.5, 640, 480)
    fe = VisionFrontEnd(VisionConfig(intrinsics=k, range_sigma_m=0.01))
    mav, parser = mavlink.MAVLink(None, srcSystem=1, srcComponent=1), mavlink.MAVLink(None)
    fixes = []
    with VideoCaptureSource(str(video), start_t_s=10.0) as src:
        assert src.fps == pytest.approx(FPS)
        for i in range(8):
            t = 10.0 + i / FPS
            p, e = pose(i)
            feed_autopilot(fe, t, p, e, mav, parser)  # attitude samples around the exposure come first
            ok, fix = pump(src, fe)
            assert ok and fix is not None
            assert fix.t_s == pytest.approx(t, abs=1e-6)
            p_true = -np.asarray(p)
            err = np.linalg.norm(np.asarray(fix.p_rel_ned_m) - p_true)
            assert err <= max(0.02 * np.linalg.norm(p_true), 0.05)
            fixes.append(fix)
        assert pump(src, fe) == (False, None)  # end of file
    assert src.frames_read == 8 and fe.counters.fixes == 8


def test_live_clock_stamps_grab_time_minus_latency(video):
    times = iter([5.0, 5.1])
    with VideoCaptureSource(str(video), clock=lambda: next(times), exposure_offset_s=0.04) as src:
        a, b = src.read(), src.read()
    assert (a.exposure_t_s, b.exposure_t_s) == pytest.approx((4.96, 5.06))
    assert a.image.ndim == 2 and a.image.shape == (480, 640)


def test_missing_source_is_a_clear_error(tmp_path):
    with pytest.raises(CameraSourceError, match="cannot open camera source"):
        VideoCaptureSource(str(tmp_path / "nope.avi"))
