"""What the companion does with a gimbal-stabilised camera (issue 10.2): geometry and pointing.

The vision front end learns the mount from the wire (companion/vision.py: CAMERA_INFORMATION's
``gimbal_device_id`` and the gimbal's HEARTBEAT) and evaluates (6) with the camera's own
attitude at the exposure. Two things follow here, both pure:

- the sphere's geometry (:func:`flight_config_for_mount`). The view pole of
  companion/guidance.py leans the sphere with the thrust so that a camera bolted to the body
  keeps the pad in the image while the vehicle leans. On the gimbal the camera is held looking
  straight down whatever the lean, so the pole is the paper's vertical again
  (``align_with_thrust = false``): the pad is in the image centre from above it, as in the
  paper's Section III. Everything else (the view range and orbit inclination from the field of
  view) is unchanged: the half field of view is measured from the vertical instead of the pole.
- with ``[companion.vision] gimbal_pointing = "pole"`` instead, the thrust-aligned pole is kept
  and the camera is pointed down it (:func:`pole_pitch_yaw`: pitch and a yaw off the heading,
  which the 2-axis gimbal reaches through its roll joint), so it sees what a fixed camera on a
  vehicle holding the needed tilt would, without the vehicle's attitude transients;
- the look-ahead (:func:`look_ahead_pitch_rad`, optional, ``[companion.vision] gimbal_look_ahead``):
  while searching (no fix yet, the platform known by GPS), the camera pitches up towards the
  platform along the vehicle's heading, at most ``look_ahead_max_deg`` from the vertical (the
  ray inclination (6) accepts, ``min_h_uv``, bounds it), so that the pad enters the image
  earlier; once the vision has the pad the camera goes back to straight down for homing. The
  command is GIMBAL_MANAGER_SET_PITCHYAW to the autopilot's gimbal manager (1/1), the
  high-rate form without acknowledgement, sent when the wanted pitch moves by more than
  ``look_ahead_step_deg`` or every second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import common as mavlink

from companion.flight import FlightConfig
from companion.mathutil import Vec3, clamp
from companion.vision import Mount
from companion.vision_config import GimbalPointing, VisionConfig

DOWN_PITCH_RAD = -math.pi / 2.0
RESEND_S = 1.0


@dataclass(frozen=True, slots=True)
class PointingState:
    """The last pitch sent to the gimbal manager and when (None: nothing sent yet)."""

    pitch_rad: float | None = None
    t_s: float = -math.inf
    yaw_rad: float = 0.0


def flight_config_for_mount(
    cfg: FlightConfig, mount: Mount, pointing: GimbalPointing = GimbalPointing.DOWN
) -> FlightConfig:
    """The flight config for the camera's mount: the view pole vertical on a gimbal held down."""
    if mount is not Mount.GIMBAL or pointing is GimbalPointing.POLE or not cfg.guidance.align_with_thrust:
        return cfg
    return replace(cfg, guidance=replace(cfg.guidance, align_with_thrust=False))


def look_ahead_pitch_rad(p_rel_ned_m: Vec3, yaw_rad: float, max_from_vertical_rad: float) -> float:
    """The earth-frame camera pitch that looks at the platform along the vehicle's heading.

    The platform at p = p_R - p_Q (NED), d its horizontal distance ahead along the heading and h
    its depth below: pitch = -atan2(h, d), clamped to within ``max_from_vertical_rad`` of
    straight down (-90 deg); straight down when it is behind or beside the vehicle or not below it.
    """
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    ahead = c * p_rel_ned_m[0] + s * p_rel_ned_m[1]
    below = p_rel_ned_m[2]
    if not (ahead > 0.0 and below > 0.0):
        return DOWN_PITCH_RAD
    pitch = -math.atan2(below, ahead)
    return clamp(pitch, DOWN_PITCH_RAD, DOWN_PITCH_RAD + max_from_vertical_rad)


def pitch_message(
    pitch_rad: float, gimbal_compid: int, yaw_rad: float = 0.0
) -> mavlink.MAVLink_gimbal_manager_set_pitchyaw_message:
    """GIMBAL_MANAGER_SET_PITCHYAW to the autopilot's manager: pitch (rad, horizon-relative) and
    yaw (rad, relative to the vehicle's heading)."""
    nan = float("nan")
    return mavlink.MAVLink_gimbal_manager_set_pitchyaw_message(
        1, 1, 0, gimbal_compid, pitch_rad, yaw_rad, nan, nan
    )


def pole_pitch_yaw(pole_ned: Vec3, yaw_rad: float) -> tuple[float, float]:
    """Pitch (horizon-relative) and yaw (from the heading) of the direction -pole, down the view pole."""
    dx, dy, dz = -pole_ned[0], -pole_ned[1], -pole_ned[2]
    h = math.hypot(dx, dy)
    pitch = -math.atan2(dz, h)
    yaw = 0.0 if h < 1e-6 else (math.atan2(dy, dx) - yaw_rad + math.pi) % (2.0 * math.pi) - math.pi
    return pitch, yaw


def pointing_step(
    cfg: VisionConfig,
    state: PointingState,
    t_s: float,
    searching: bool,
    p_rel_gps_ned_m: Vec3 | None,
    yaw_rad: float,
    gimbal_compid: int,
    pole_ned: Vec3 | None = None,
) -> tuple[PointingState, list]:
    """The look-ahead: the pitch wanted now and the message to send, if any (module docstring).

    ``searching``: no vision fix yet in this attempt (the flight core's SEARCH); otherwise, or
    without the platform's GPS, the camera looks straight down.
    """
    want, want_yaw = DOWN_PITCH_RAD, 0.0
    if cfg.gimbal_pointing is GimbalPointing.POLE and pole_ned is not None:
        want, want_yaw = pole_pitch_yaw(pole_ned, yaw_rad)
    if cfg.gimbal_look_ahead and searching and p_rel_gps_ned_m is not None:
        want = look_ahead_pitch_rad(p_rel_gps_ned_m, yaw_rad, math.radians(cfg.look_ahead_max_deg))
        want_yaw = 0.0
    step = math.radians(cfg.look_ahead_step_deg)
    moved = (
        state.pitch_rad is None
        or abs(want - state.pitch_rad) > step
        or abs(math.remainder(want_yaw - state.yaw_rad, 2.0 * math.pi)) > step
    )
    if not moved and t_s - state.t_s < RESEND_S - 1e-9:
        return state, []
    return PointingState(want, t_s, want_yaw), [pitch_message(want, gimbal_compid, want_yaw)]
