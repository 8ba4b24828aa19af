"""The coordinated-turn acceleration: the centripetal part from the broadcast velocity's heading rate."""

from __future__ import annotations

import math

import pytest

from companion.turnrate import TURN_START, TurnConfig, blend_acceleration, turn_update

CFG = TurnConfig()


def circle(t, v=10.0, r=0.3):
    psi = r * t
    return (v * math.cos(psi), v * math.sin(psi), 0.0)


def test_a_steady_turn_gives_the_exact_centripetal_acceleration():
    st = TURN_START
    for k in range(60):  # 10 Hz GPS velocities, each repeated over ten 100 Hz steps
        for j in range(10):
            st = turn_update(CFG, st, 0.1 * k + 0.01 * j, circle(0.1 * k))
    assert st.omega_rad_s == pytest.approx(0.3, abs=1e-4)
    v = circle(5.9)
    a = blend_acceleration(CFG, st, v, (0.0, 0.0, 0.0))
    assert a[:2] == pytest.approx((-0.3 * v[1], 0.3 * v[0]), abs=1e-3)  # r e3 x v, |a| = 3 m/s^2


def test_below_the_blend_speed_the_observers_estimate_is_kept():
    st = turn_update(CFG, TURN_START, 0.0, (1.0, 0.0, 0.0))
    assert blend_acceleration(CFG, st, (1.0, 0.0, 0.0), (0.1, 0.2, 0.0)) == (0.1, 0.2, 0.0)


def test_the_along_track_part_comes_from_the_observer():
    st = TURN_START
    a = blend_acceleration(CFG, st, (8.0, 0.0, 0.0), (1.5, 0.7, 0.0))
    assert a == pytest.approx((1.5, 0.0, 0.0))  # omega = 0: only the along-track 1.5 m/s^2
