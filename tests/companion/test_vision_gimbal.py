"""Vision (6) with the camera on the gimbal: the camera attitude at exposure from the
GIMBAL_DEVICE_ATTITUDE_STATUS stream, the mount learnt from the wire.

In process, the whole chain: the SITL gimbal device (sitl/gimbal_device.py) and the camera it
carries render and frame each image, pymavlink packs and parses every message, the front end
learns the mount from CAMERA_INFORMATION's gimbal_device_id and the gimbal's HEARTBEAT, and
applies (6). The truth is the poses' relative position, computed here.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from scipy.spatial.transform import Rotation

from companion.measurements import relative_from_image
from companion.vision import (
    Mount,
    VisionFrontEnd,
    camera_from_gimbal,
    gimbal_sample,
    interpolate_gimbal,
)
from sitl.camera_config import CameraConfig
from sitl.gimbal import GimbalCommand
from sitl.gimbal_config import GimbalConfig
from sitl.gimbal_config import Mount as SitlMount
from sitl.gimbal_device import GimbalDevice
from sitl.imagestream import CameraParticipant
from tests.companion.test_vision import EXACT_RANGE, bound_m, slant_range_m

pytestmark = pytest.mark.timeout(120)

CAM_CFG = CameraConfig(noise_sigma=2.0, latency_s=0.03, mount=SitlMount.GIMBAL)


class GimbalChain:
    """SITL gimbal + camera -> pymavlink -> VisionFrontEnd, with ATTITUDE and DISTANCE_SENSOR from truth."""

    def __init__(self, gimbal_cfg: GimbalConfig | None = None, heartbeat: bool = True):
        self.dev = GimbalDevice(gimbal_cfg or GimbalConfig())
        self.cam = CameraParticipant(CAM_CFG, seed=2, gimbal=self.dev)
        self.fe = VisionFrontEnd(EXACT_RANGE)
        self.mavs = {(1, c): mavlink.MAVLink(None, srcSystem=1, srcComponent=c) for c in (1, 100, 154)}
        self.parser = mavlink.MAVLink(None)
        self.heartbeat = heartbeat
        self.fixes: list = []
        for m in self.fe.start_messages():
            self._wire(self.cam.handle(m) or [], 100)

    def _wire(self, msgs, comp):
        mav = self.mavs[(1, comp)]
        for m in msgs:
            if m.get_type() == "HEARTBEAT" and comp == 154 and not self.heartbeat:
                continue
            for parsed in self.parser.parse_buffer(m.pack(mav)) or []:
                f = self.fe.on_message(parsed)
                if f is not None:
                    self.fixes.append(f)
            mav.seq = (mav.seq + 1) % 256

    def tick(self, t_s, p_body, euler, plat_p=(0.0, 0.0, 0.0), plat_yaw=0.0):
        roll, pitch, yaw = euler
        rot = Rotation.from_euler("ZYX", [yaw, pitch, roll])
        w = SimpleNamespace(
            vehicle=SimpleNamespace(p_ned_m=tuple(p_body), q_wxyz=tuple(rot.as_quat(scalar_first=True))),
            platform=SimpleNamespace(p_ned_m=tuple(plat_p), yaw_rad=plat_yaw),
        )
        self._wire(self.dev.on_tick(t_s, w), 154)
        self._wire(self.cam.on_tick(t_s, w), 100)
        r = slant_range_m(p_body, rot.as_matrix(), plat_p, plat_yaw)
        ms = round(t_s * 1000)
        out = []
        if r is not None:
            out.append(
                mavlink.MAVLink_distance_sensor_message(ms, 10, 4000, min(4000, round(r * 100)), 0, 0, 25, 0)
            )
        out.append(mavlink.MAVLink_attitude_message(ms, roll, pitch, yaw, 0, 0, 0))
        self._wire(out, 1)

    def close(self):
        self.cam.close()


def fly(chain, t_end, p_body, euler, plat_p=(0.0, 0.0, 0.0), plat_yaw=0.0, t0=0.0):
    t = t0
    while t <= t_end + 1e-9:
        chain.tick(t, p_body, euler, plat_p, plat_yaw)
        t = round(t + 0.01, 6)


@pytest.mark.parametrize(
    "euler, p_body",
    [
        ((0.45, 0.0, 0.4), (0.3, -0.5, -4.0)),
        ((-0.2, -0.4, -2.0), (-0.8, 0.4, -3.0)),
        ((0.0, 0.0, 1.0), (0.5, 0.5, -6.0)),
    ],
)
def test_a_tilted_vehicle_with_the_camera_held_down(euler, p_body):
    """Rolled 26 deg or pitched 23 deg, the pad beside the vehicle: (6) with the gimbal's attitude
    within 2 % of range; the body attitude (a fixed camera's) would be far off."""
    chain = GimbalChain()
    fly(chain, 0.6, p_body, euler)
    chain.close()
    assert chain.fe.gimbal_compid == 154 and chain.fe.mount is Mount.GIMBAL
    assert chain.fixes, chain.fe.stats()
    p_true = -np.asarray(p_body)
    for fix in chain.fixes:
        assert np.linalg.norm(np.asarray(fix.p_rel_ned_m) - p_true) <= bound_m(p_true), chain.fe.last_report
    rep = chain.fe.last_report
    assert rep is not None and rep.euler_rad == pytest.approx(euler, abs=1e-6)  # the body's, for the logs
    # the same image ray read with the body's attitude, as a fixed camera's would be: far off
    wrong = relative_from_image(rep.uv[0], rep.uv[1], rep.h_m, rep.euler_rad)
    if max(abs(euler[0]), abs(euler[1])) > 0.1:
        assert np.linalg.norm(np.asarray(wrong) - p_true) > 5 * bound_m(p_true)


def test_the_exposure_attitude_is_interpolated_while_the_gimbal_moves():
    """The gimbal slewing from -90 to -60 deg pitch at 60 deg/s (the pad ahead): each fix uses
    the camera's attitude at its own exposure; the status at the frame's arrival, 30 ms later, is
    1.8 deg off (13 cm at 4 m, beyond the 8 cm bound)."""
    chain = GimbalChain(GimbalConfig(rate_limit_deg_s=60.0, tau_s=0.0))
    p_body, euler = (-1.0, 0.0, -4.0), (0.0, 0.0, 0.0)
    fly(chain, 0.3, p_body, euler)
    n0 = len(chain.fixes)
    chain.dev.set_command(GimbalCommand(0.0, math.radians(-60.0)))
    fly(chain, 0.8, p_body, euler, t0=0.31)
    chain.close()
    p_true = -np.asarray(p_body)
    moving = chain.fixes[n0:]
    assert len(moving) >= 10
    for fix in moving:
        assert np.linalg.norm(np.asarray(fix.p_rel_ned_m) - p_true) <= bound_m(p_true)


def test_no_gimbal_heartbeat_no_fix():
    """CAMERA_INFORMATION names a gimbal that never said it is one: no camera attitude, no fix."""
    chain = GimbalChain(heartbeat=False)
    fly(chain, 0.5, (0.2, 0.1, -3.0), (0.1, 0.0, 0.0))
    chain.close()
    assert chain.fe.gimbal_compid == 154 and chain.fe.mount is Mount.FIXED
    assert not chain.fixes and chain.fe.counters.no_attitude > 0


def test_status_frames_and_interpolation():
    def status(flags, q, dy):
        return mavlink.MAVLink_gimbal_device_attitude_status_message(0, 0, 0, flags, q, 0, 0, 0, 0, dy, 0, 0)

    s = math.sqrt(0.5)
    down = [s, 0.0, -s, 0.0]
    veh = gimbal_sample(status(mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, down, 0.5))
    assert veh is not None and veh.delta_yaw_rad == 0.5
    r = camera_from_gimbal(veh, 99.0)
    np.testing.assert_allclose(r[:, 2], [0, 0, 1], atol=1e-7)  # optical axis down
    np.testing.assert_allclose(r[:, 1], [-math.cos(0.5), -math.sin(0.5), 0], atol=1e-7)  # image down = aft
    earth = gimbal_sample(status(mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME, down, math.nan))
    assert earth is not None and earth.delta_yaw_rad == 0.0
    legacy = gimbal_sample(status(0, down, 0.5))  # vehicle frame, delta_yaw to be ignored
    assert legacy is not None and legacy.delta_yaw_rad is None
    np.testing.assert_allclose(camera_from_gimbal(legacy, 0.5), r, atol=1e-7)
    both = _GIMBAL_BOTH = (
        mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME | mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
    )
    assert gimbal_sample(status(both, down, 0.0)) is None and _GIMBAL_BOTH
    assert (
        gimbal_sample(status(mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, [math.nan, 0, 0, 0], 0.0))
        is None
    )
    # halfway between yaw 3.1 and -3.1 (across +-pi) and between -q and q (the same rotation)
    a = gimbal_sample(status(mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, down, 3.1))
    b = gimbal_sample(status(mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, [-c for c in down], -3.1))
    assert a is not None and b is not None
    mid = interpolate_gimbal(0.0, a, 1.0, b, 0.5)
    assert abs(abs(mid.delta_yaw_rad) - math.pi) < 1e-9
    np.testing.assert_allclose(mid.q_wxyz, down, atol=1e-9)
