"""What the flight core is told about the world: the vision fix, and the measurement model (5)/(6).

``VisionFix`` is the contract between the vision pipeline and the flight core: the relative
position p = p_R - p_Q of the pad centre (deck top) from the vehicle, in NED metres, measured at
the camera's exposure time ``t_s`` (autopilot clock). It arrives 30-50 ms after exposure; the
observer compensates the delay (observer.py).

The measurement model is written in the paper's convention R_C^I = R_B^I (camera axes equal the
FRD body axes, optical axis z_B) with normalised image coordinates (f = 1, K = I). A real camera's
mounting and intrinsics are the vision pipeline's business: it converts to this convention first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.mathutil import Vec3, rotation_zyx


@dataclass(frozen=True, slots=True)
class VisionFix:
    """Relative position of the pad from (6), p = p_R - p_Q in NED (m), at exposure time t_s (s).

    ``yaw_rel_rad`` is the pad's heading relative to the vehicle's when the marker gives it (else
    None). The flight core currently uses only the position.
    """

    t_s: float
    p_rel_ned_m: Vec3
    yaw_rel_rad: float | None = None


class MeasurementError(ValueError):
    """The measurement model cannot be evaluated (platform behind the camera, h_uv <= 0)."""


def image_from_relative(p_rel_ned_m: Vec3, euler_rad: Vec3) -> tuple[float, float, float]:
    """Eq. (5): (u, v, h) of the platform seen from the vehicle at attitude (roll, pitch, yaw).

    p_C = R_C^I^T p with R_C^I = R_B^I; u = x_c/z_c, v = y_c/z_c (f = 1) and
    h = e3^T p = -x_c s_theta + y_c s_phi c_theta + z_c c_phi c_theta (vertical distance, >0 below).
    Raises MeasurementError when the platform is not in front of the camera (z_c <= 0).
    """
    r = rotation_zyx(*euler_rad)
    px, py, pz = p_rel_ned_m
    xc = r[0] * px + r[3] * py + r[6] * pz
    yc = r[1] * px + r[4] * py + r[7] * pz
    zc = r[2] * px + r[5] * py + r[8] * pz
    if not zc > 0.0:
        raise MeasurementError(f"platform is not in front of the camera (z_c = {zc:.3g} m <= 0)")
    h = r[6] * xc + r[7] * yc + r[8] * zc
    return xc / zc, yc / zc, h


def relative_from_image(u: float, v: float, h_m: float, euler_rad: Vec3) -> Vec3:
    """Eq. (6): p = (h / h_uv) R_C^I [u, v, 1]^T, h_uv = e3^T R_C^I [u, v, 1]^T.

    ``h_m`` is the *vertical* relative height (a rangefinder's slant range must be converted
    first, docs/PAPER-MAP.md D16). Raises MeasurementError unless h_uv > 0 and h > 0.
    """
    if not (math.isfinite(u) and math.isfinite(v) and math.isfinite(h_m)):
        raise MeasurementError(f"non-finite image measurement (u={u}, v={v}, h={h_m})")
    r = rotation_zyx(*euler_rad)
    dx = r[0] * u + r[1] * v + r[2]
    dy = r[3] * u + r[4] * v + r[5]
    h_uv = r[6] * u + r[7] * v + r[8]
    if not h_uv > 0.0:
        raise MeasurementError(f"ray does not point below the horizon (h_uv = {h_uv:.3g} <= 0)")
    if not h_m > 0.0:
        raise MeasurementError(f"relative height must be > 0 (got {h_m:.3g} m)")
    s = h_m / h_uv
    return (s * dx, s * dy, s * h_uv)
