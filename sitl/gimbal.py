"""A 2-axis (roll, pitch) stabilised camera gimbal: pure kinematics and joint dynamics.

Frames. The gimbal frame G is MAVLink's: x along the optical axis, y to the camera's right,
z down in the image; the null rotation looks along the body's forward axis. The joints are roll
``a`` about the body's forward axis (outer) and pitch ``b`` about the rolled right axis (inner),
so the camera's attitude is R_G^I = R_B^I Rx(a) Ry(b), and in OpenCV camera axes (x right,
y down, z along the optical axis) R_C^I = R_G^I M with M's columns the camera axes in G
(:data:`R_GIMBAL_CAM`). At a = 0, b = -90 deg the camera looks straight down with the image top
forward: exactly the fixed mount's nominal R_B^C (sitl/camera.py).

Command. An earth-frame roll and pitch (the ZYX Euler roll and pitch of R_G^I, relative to the
horizon; default 0 and -90 deg, straight down); yaw follows the vehicle (no yaw axis). The joint
target solves that exactly (:func:`joint_target`): with R_B^I's third row r and the command's
e3^T R_G^I = t = (-sin pitch, cos pitch sin roll, cos pitch cos roll), the roll joint a makes
(r Rx(a))_y = t_y, and the pitch joint b rotates the remaining (x, z) pair onto (t_x, t_z); the
camera's yaw is then whatever the two joints give (a 2-axis gimbal cannot choose it; looking
straight down it is exactly the vehicle's, as the joints undo the ZYX attitude's roll and pitch in
order). A target beyond the joint limits saturates there.

Dynamics. Each joint follows its target with a first-order response (``tau_s``, exact
discretisation over the step) and a slew-rate cap (``rate_limit_deg_s``), inside its hardware
limits (sitl/gimbal_config.py). :func:`step` is pure over :class:`GimbalState`.

What PX4's gimbal (the ``gimbal`` module as manager, a MAVLink gimbal device) does that this
one does not: no yaw axis (a yaw is reached, near the nadir, through the roll joint instead);
no angular-rate control (the rate fields of the commands are ignored); no ROI / point-at-location
(MAV_CMD_DO_SET_ROI_*); no control arbitration (MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
primary / secondary control: every source is obeyed); no GIMBAL_MANAGER_STATUS stream and no
GIMBAL_MANAGER_SET_ATTITUDE (the manager answers PITCHYAW and its information only); no RC
input, retract or neutral modes; no gimbal-internal attitude estimator (the joints are driven
from the true vehicle attitude, with no estimation error or drift); and the joints are
independent first-order systems rather than motors with inertia, friction and a PID.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.gimbal_config import GimbalConfig

#: columns: the OpenCV camera axes (x right, y down, z optical) written in gimbal axes (x optical, y right, z down)
R_GIMBAL_CAM = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
DOWN_PITCH_RAD = -math.pi / 2.0


@dataclass(frozen=True, slots=True)
class GimbalCommand:
    """The commanded camera attitude: earth-frame (horizon-relative) roll and pitch, rad.

    With ``yaw_rad`` (relative to the vehicle's heading) the command is a pointing direction
    instead: the optical axis along Rz(psi + yaw) (cos pitch, 0, -sin pitch), reached through the
    roll joint (:func:`pointing_target`); the camera's roll about its axis is then what follows."""

    roll_rad: float = 0.0
    pitch_rad: float = DOWN_PITCH_RAD
    yaw_rad: float | None = None


@dataclass(frozen=True, slots=True)
class GimbalState:
    """The joint angles (rad, relative to the body): roll (outer) and pitch (inner)."""

    roll_joint_rad: float = 0.0
    pitch_joint_rad: float = DOWN_PITCH_RAD


def _wrap(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def rot_x(a_rad: float) -> np.ndarray:
    c, s = math.cos(a_rad), math.sin(a_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(b_rad: float) -> np.ndarray:
    c, s = math.cos(b_rad), math.sin(b_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def r_body_gimbal(state: GimbalState) -> np.ndarray:
    """R_G^B = Rx(a) Ry(b): the gimbal frame in body FRD axes."""
    return rot_x(state.roll_joint_rad) @ rot_y(state.pitch_joint_rad)


def r_ned_gimbal(r_ned_frd: np.ndarray, state: GimbalState) -> np.ndarray:
    """R_G^I = R_B^I R_G^B."""
    return np.asarray(r_ned_frd, float) @ r_body_gimbal(state)


def r_ned_cam(r_ned_frd: np.ndarray, state: GimbalState) -> np.ndarray:
    """R_C^I of the camera on the gimbal, in OpenCV camera axes (the renderer's and eq. (4)'s R_C^I)."""
    return r_ned_gimbal(r_ned_frd, state) @ R_GIMBAL_CAM


def clamp_joints(cfg: GimbalConfig, roll_rad: float, pitch_rad: float) -> tuple[float, float]:
    lo_r, hi_r = cfg.roll_limits_rad
    lo_p, hi_p = cfg.pitch_limits_rad
    return min(hi_r, max(lo_r, roll_rad)), min(hi_p, max(lo_p, pitch_rad))


def pointing_target(cfg: GimbalConfig, cmd: GimbalCommand, r_ned_frd: np.ndarray) -> tuple[float, float]:
    """The joints that put the optical axis along the commanded direction (pitch, yaw), clamped.

    d_B = R_B^I^T d = (cos b, sin a sin b, -cos a sin b) for b in [-pi, 0], so
    a = atan2(-d_y, d_z) and b = -atan2(hypot(d_y, d_z), d_x)."""
    r = np.asarray(r_ned_frd, float)
    psi = math.atan2(r[1, 0], r[0, 0]) + (cmd.yaw_rad or 0.0)
    cp = math.cos(cmd.pitch_rad)
    d = np.array([cp * math.cos(psi), cp * math.sin(psi), -math.sin(cmd.pitch_rad)])
    db = r.T @ d
    s = math.hypot(db[1], db[2])
    a = math.atan2(-db[1], db[2]) if s > 1e-9 else 0.0
    return clamp_joints(cfg, a, -math.atan2(s, db[0]))


def joint_target(cfg: GimbalConfig, cmd: GimbalCommand, r_ned_frd: np.ndarray) -> tuple[float, float]:
    """The joint angles (roll, pitch) that give the commanded earth-frame roll and pitch, clamped.

    See the module docstring; of the two roll solutions the one nearer 0 is taken. A command the
    vehicle's attitude makes unreachable (|t_y| > |r_yz|) is approached as closely as the roll
    joint allows.
    """
    if cmd.yaw_rad is not None:
        return pointing_target(cfg, cmd, r_ned_frd)
    r = np.asarray(r_ned_frd, float)[2]  # third row: e3^T R_B^I
    sp, cp = math.sin(cmd.pitch_rad), math.cos(cmd.pitch_rad)
    t = (-sp, cp * math.sin(cmd.roll_rad), cp * math.cos(cmd.roll_rad))
    rho = math.hypot(r[1], r[2])
    alpha = math.atan2(r[2], r[1])
    c = min(1.0, max(-1.0, t[1] / rho)) if rho > 1e-9 else 0.0
    a = min((_wrap(alpha - math.acos(c)), _wrap(alpha + math.acos(c))), key=abs)
    w = -r[1] * math.sin(a) + r[2] * math.cos(a)
    b = _wrap(math.atan2(t[2], t[0]) - math.atan2(w, r[0]))
    return clamp_joints(cfg, a, b)


def _follow(x: float, target: float, gain: float, max_step: float) -> float:
    d = gain * (target - x)
    return x + min(max_step, max(-max_step, d))


def step(
    cfg: GimbalConfig, state: GimbalState, cmd: GimbalCommand, r_ned_frd: np.ndarray, dt_s: float
) -> GimbalState:
    """Advance the joints by dt_s towards the target for the vehicle attitude R_B^I (rate-capped, clamped)."""
    if dt_s <= 0.0:
        return state
    a_t, b_t = joint_target(cfg, cmd, r_ned_frd)
    gain = 1.0 if cfg.tau_s <= 0.0 else 1.0 - math.exp(-dt_s / cfg.tau_s)
    max_step = cfg.rate_limit_rad_s * dt_s
    a = _follow(state.roll_joint_rad, a_t, gain, max_step)
    b = _follow(state.pitch_joint_rad, b_t, gain, max_step)
    a, b = clamp_joints(cfg, a, b)
    return GimbalState(a, b)


def euler_zyx(r: np.ndarray) -> tuple[float, float, float]:
    """ZYX (roll, pitch, yaw) of a rotation matrix (degenerate at pitch +-90 deg: roll taken 0 there)."""
    s = -float(r[2, 0])
    pitch = math.asin(min(1.0, max(-1.0, s)))
    if math.hypot(r[2, 1], r[2, 2]) < 1e-9:  # looking straight up or down: roll and yaw share an axis
        return 0.0, pitch, math.atan2(-r[0, 1], r[1, 1])
    return math.atan2(r[2, 1], r[2, 2]), pitch, math.atan2(r[1, 0], r[0, 0])


def quat_from_matrix(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation matrix, w >= 0 (Shepperd's method, any attitude)."""
    m = np.asarray(r, float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    n = math.sqrt(sum(c * c for c in q))
    sign = 1.0 if q[0] >= 0.0 else -1.0
    w, x, y, z = (float(sign * c / n) for c in q)
    return (w, x, y, z)


def vehicle_frame_status(
    r_ned_frd: np.ndarray, state: GimbalState
) -> tuple[tuple[float, float, float, float], float]:
    """GIMBAL_DEVICE_ATTITUDE_STATUS's q in the vehicle frame and its delta_yaw.

    The vehicle frame is the earth frame turned by the vehicle's heading psi
    (GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME), so q_earth = q_delta_yaw * q_vehicle with
    delta_yaw = psi: q_vehicle is the quaternion of Rz(-psi) R_G^I.
    """
    r_b = np.asarray(r_ned_frd, float)
    psi = math.atan2(r_b[1, 0], r_b[0, 0])
    c, s = math.cos(psi), math.sin(psi)
    rz_t = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    return quat_from_matrix(rz_t @ r_ned_gimbal(r_b, state)), psi
