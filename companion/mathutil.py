"""Tiny scalar helpers for the hot control path: plain floats, no numpy.

The flight core runs ~100 times a second in Python; numpy's per-call overhead on 3-vectors costs
ten times the arithmetic (PAPER-NOTES section 7: 72 us numpy against 7 us plain floats), so the
controller works on tuples of floats and these helpers.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]

_TWO_PI = 2.0 * math.pi


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % _TWO_PI - math.pi


def sat_d(x: float, width: float) -> float:
    """The paper's smooth saturation sat_D(x) = x / sqrt(x^2 + D^2), |sat_D| < 1 (used in (52)-(54))."""
    return x / math.sqrt(x * x + width * width)


def clamp(x: float, lo: float, hi: float) -> float:
    """Clamp x into [lo, hi]."""
    return lo if x < lo else hi if x > hi else x


def norm3(x: float, y: float, z: float) -> float:
    """Euclidean norm of a 3-vector given by components."""
    return math.sqrt(x * x + y * y + z * z)


def cap_norm3(v: Vec3, limit: float) -> tuple[Vec3, bool]:
    """Scale v down to norm ``limit`` if it is longer; returns (vector, was_capped)."""
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if n <= limit:
        return v, False
    s = limit / n
    return (v[0] * s, v[1] * s, v[2] * s), True


def lowpass_gain(dt_s: float, tau_s: float) -> float:
    """Exact discretisation of tau dy/dt + y = u under a zero-order hold: y += (u - y) * gain."""
    if tau_s <= 0.0:
        return 1.0
    return 1.0 - math.exp(-dt_s / tau_s)


def rotation_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, ...]:
    """R_B^I = Rz(psi) Ry(theta) Rx(phi) as a row-major 9-tuple (R11, R12, ..., R33).

    Maps FRD body vectors into NED (PAPER-NOTES section 1). Its third column is R3, the body
    down-axis in NED; its third row is the h_c row of (5).
    """
    sf, cf = math.sin(roll_rad), math.cos(roll_rad)
    st, ct = math.sin(pitch_rad), math.cos(pitch_rad)
    sp, cp = math.sin(yaw_rad), math.cos(yaw_rad)
    return (
        cp * ct,
        cp * st * sf - sp * cf,
        cp * st * cf + sp * sf,
        sp * ct,
        sp * st * sf + cp * cf,
        sp * st * cf - cp * sf,
        -st,
        ct * sf,
        ct * cf,
    )


def all_finite(values: tuple[float, ...]) -> bool:
    """True when every element is a finite float (NaN/inf refuse the input)."""
    return all(math.isfinite(v) for v in values)
