"""The coordinated-turn acceleration: the centripetal part from the broadcast velocity's heading rate."""

from __future__ import annotations

import math

import pytest

from companion.turnrate import TURN_START, TurnConfig, blend_acceleration, turn_rate, turn_update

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


HEADING_30_RAD = math.radians(30.0)


def speeding_up(t, a=1.0, heading_rad=HEADING_30_RAD):
    return (a * t * math.cos(heading_rad), a * t * math.sin(heading_rad), 0.0)


def test_a_deck_speeding_up_from_rest_is_read_from_its_broadcast_velocity_not_the_lagging_observer():
    """1 m/s^2 from rest: from the second 10 Hz broadcast on, the blend gives the deck's acceleration
    (the difference of successive velocities), whatever the observer's a_hat says (here: nothing)."""
    st = TURN_START
    for k in range(3):
        st = turn_update(CFG, st, 0.1 * k, speeding_up(0.1 * k))
    a = blend_acceleration(CFG, st, speeding_up(0.2), (0.0, 0.0, 0.0))
    assert math.hypot(a[0], a[1]) == pytest.approx(1.0, rel=1e-9)
    assert math.atan2(a[1], a[0]) == pytest.approx(math.radians(30.0), abs=1e-9)


def test_the_broadcast_acceleration_is_low_passed_with_the_turn_rates_time_constant():
    """The deck's acceleration steps from 1 to 2 m/s^2 (at low speed): one tau later the estimate
    has 1 - 1/e of the step (the exact discretisation of the first-order low-pass)."""
    n = round(CFG.tau_s / 0.1)
    accel = [1.0] * 5 + [2.0] * n  # m/s^2 over each 0.1 s between broadcasts
    st, v = turn_update(CFG, TURN_START, 0.0, (0.0, 0.0, 0.0)), 0.0
    for k, a_k in enumerate(accel, start=1):
        v += 0.1 * a_k
        st = turn_update(CFG, st, 0.1 * k, (v, 0.0, 0.0))
    a = blend_acceleration(CFG, st, (0.5, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert a[0] == pytest.approx(1.0 + (1.0 - math.exp(-1.0)), rel=1e-6)


def test_above_the_blend_speed_the_along_track_part_is_the_broadcast_speeds_change():
    st = TURN_START
    for k in range(40):  # 5 m/s and speeding up at 1 m/s^2, straight north
        st = turn_update(CFG, st, 0.1 * k, (5.0 + 0.1 * k, 0.0, 0.0))
    a = blend_acceleration(CFG, st, (8.9, 0.0, 0.0), (0.2, 0.0, 0.0))
    assert a[0] == pytest.approx(1.0, rel=1e-3)
    assert a[1] == pytest.approx(0.0, abs=1e-9)


def test_after_a_broadcast_gap_the_observers_estimate_is_used_until_two_new_velocities_came():
    st = TURN_START
    for k in range(10):
        st = turn_update(CFG, st, 0.1 * k, speeding_up(0.1 * k))
    st = turn_update(CFG, st, 0.9 + 2.0 * CFG.max_gap_s, speeding_up(2.0))
    assert blend_acceleration(CFG, st, speeding_up(2.0), (0.3, 0.1, 0.0)) == (0.3, 0.1, 0.0)


def test_the_turn_rate_is_trusted_only_at_speed():
    st = TURN_START
    for k in range(60):
        st = turn_update(CFG, st, 0.1 * k, circle(0.1 * k))
    assert turn_rate(CFG, st, circle(5.9)) == pytest.approx(0.3, abs=1e-4)  # 10 m/s: all of omega
    mid = 0.5 * (CFG.min_speed_m_s + CFG.full_speed_m_s)
    assert turn_rate(CFG, st, (mid, 0.0, 0.0)) == pytest.approx(0.5 * st.omega_rad_s)
    assert turn_rate(CFG, st, (CFG.min_speed_m_s, 0.0, 0.0)) == 0.0  # slow: the heading is noise
