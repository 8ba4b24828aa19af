"""The companion's use of the gimbal (companion/gimbal_pointing.py): geometry and look-ahead."""

from __future__ import annotations

import math

import pytest

from companion.flight import FlightConfig
from companion.gimbal_pointing import (
    DOWN_PITCH_RAD,
    PointingState,
    flight_config_for_mount,
    look_ahead_pitch_rad,
    pointing_step,
    pole_pitch_yaw,
)
from companion.vision import Mount
from companion.vision_config import VisionConfig

CFG = VisionConfig(gimbal_look_ahead=True, look_ahead_max_deg=45.0, look_ahead_step_deg=1.0)


def test_the_view_pole_is_vertical_on_the_gimbal_only():
    cfg = FlightConfig()
    assert cfg.guidance.align_with_thrust
    assert flight_config_for_mount(cfg, Mount.FIXED) is cfg
    g = flight_config_for_mount(cfg, Mount.GIMBAL)
    assert not g.guidance.align_with_thrust
    assert g.guidance.camera_half_fov_deg == cfg.guidance.camera_half_fov_deg and g.homing == cfg.homing


def test_look_ahead_pitch_is_the_elevation_of_the_platform_along_the_heading():
    # 10 m ahead (heading 90 deg: east), 5 m below: atan(5/10) = 26.6 deg below the horizon,
    # beyond 45 deg from the vertical: clamped to -45 deg
    assert look_ahead_pitch_rad((0.0, 10.0, 5.0), math.pi / 2, math.radians(45)) == pytest.approx(
        math.radians(-45)
    )
    # 3 m ahead, 4 m below: atan2(4, 3) = 53.1 deg below the horizon
    assert look_ahead_pitch_rad((3.0, 0.0, 4.0), 0.0, math.radians(45)) == pytest.approx(-math.atan2(4, 3))
    # behind, or above: straight down
    assert look_ahead_pitch_rad((-3.0, 0.0, 4.0), 0.0, math.radians(45)) == DOWN_PITCH_RAD
    assert look_ahead_pitch_rad((3.0, 0.0, -1.0), 0.0, math.radians(45)) == DOWN_PITCH_RAD


def test_pointing_sends_on_change_and_once_a_second_then_back_down():
    s = PointingState()
    s, msgs = pointing_step(CFG, s, 0.0, True, (3.0, 0.0, 4.0), 0.0, 154)
    assert len(msgs) == 1 and msgs[0].get_type() == "GIMBAL_MANAGER_SET_PITCHYAW"
    m = msgs[0]
    assert (m.target_system, m.target_component, m.gimbal_device_id) == (1, 1, 154)
    assert m.pitch == pytest.approx(-math.atan2(4, 3)) and m.yaw == 0.0 and math.isnan(m.pitch_rate)
    s, msgs = pointing_step(CFG, s, 0.01, True, (3.0, 0.0, 4.01), 0.0, 154)
    assert msgs == []  # under a degree of change
    s, msgs = pointing_step(CFG, s, 1.0, True, (3.0, 0.0, 4.01), 0.0, 154)
    assert len(msgs) == 1  # the once-a-second repeat
    s, msgs = pointing_step(CFG, s, 1.01, False, (3.0, 0.0, 4.0), 0.0, 154)
    assert len(msgs) == 1 and msgs[0].pitch == pytest.approx(DOWN_PITCH_RAD)


def test_pointing_along_the_view_pole():
    # a pole leaning 30 deg towards the east (the thrust of a turn to the right, heading north): the
    # camera looks down the pole, 60 deg below the horizon to the west, as a body camera would
    lean = math.radians(30)
    pole = (0.0, math.sin(lean), -math.cos(lean))
    pitch, yaw = pole_pitch_yaw(pole, 0.0)
    assert pitch == pytest.approx(-math.radians(60)) and yaw == pytest.approx(-math.pi / 2)
    assert pole_pitch_yaw((0.0, 0.0, -1.0), 1.0) == (pytest.approx(DOWN_PITCH_RAD), 0.0)
    assert pole_pitch_yaw(pole, -math.pi / 2)[1] == pytest.approx(0.0)  # heading west: straight ahead
    # the fixed mount's flight config is kept when the camera is pointed along the pole
    from companion.vision_config import GimbalPointing

    cfg = FlightConfig()
    assert flight_config_for_mount(cfg, Mount.GIMBAL, GimbalPointing.POLE) is cfg
    vc = VisionConfig(gimbal_pointing=GimbalPointing.POLE)
    _, msgs = pointing_step(vc, PointingState(), 0.0, False, None, 0.0, 154, pole)
    assert msgs[0].pitch == pytest.approx(-math.radians(60)) and msgs[0].yaw == pytest.approx(-math.pi / 2)
