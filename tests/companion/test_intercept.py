"""Intercept on GPS: the airframe's top speed, the meeting point and the collision course."""

from __future__ import annotations

import math

import pytest

from companion.intercept import (
    InterceptConfig,
    drag_acceleration,
    intercept_velocity,
    lead_limited,
    meeting_time_s,
    top_speed_m_s,
)

CFG = InterceptConfig()


def test_top_speed_balances_the_drag_with_the_thrust_at_the_tilt_limit():
    v = top_speed_m_s(CFG, 1.1)
    assert v == pytest.approx(15.05, abs=0.01)  # the bundled airframe (issue 10's table)
    drag = 0.05 * v + 0.03 * v * v
    assert drag == pytest.approx(1.1 * 9.8 * math.tan(math.radians(35.0)))


def test_a_weak_airframe_is_limited_by_its_thrust_not_its_tilt():
    weak = InterceptConfig(thrust_to_weight=1.1)  # acos(1/1.1) = 24.6 deg < 35
    f = 1.1 * 9.8 * math.tan(math.acos(1 / 1.1))
    v = top_speed_m_s(weak, 1.1)
    assert 0.05 * v + 0.03 * v * v == pytest.approx(f)


def test_drag_acceleration_is_the_drag_force_over_the_mass():
    a = drag_acceleration(CFG, 1.1, (10.0, 0.0, 0.0))
    assert a == pytest.approx(((0.05 * 10 + 0.03 * 100) / 1.1, 0.0, 0.0))


def test_a_platform_ahead_on_a_line_is_met_when_the_gap_closes_at_the_speed_difference():
    tau = meeting_time_s(CFG, (30.0, 0.0), (10.0, 0.0), (0.0, 0.0), 13.0)
    assert tau == pytest.approx(30.0 / 3.0, rel=1e-6)


def test_a_platform_crossing_is_met_on_a_collision_course():
    ic = intercept_velocity(CFG, 1.1, (0.0, 30.0), (10.0, 0.0), (0.0, 0.0))
    v = ic.v_cmd_h_m_s
    assert math.hypot(*v) == pytest.approx(ic.cruise_m_s)  # at the cruise speed
    # the relative velocity points along the line of sight: the bearing stays constant
    rel = (v[0] - 10.0, v[1])
    assert rel[0] == pytest.approx(0.0, abs=1e-9) and rel[1] > 0
    assert ic.meet_in_s == pytest.approx(30.0 / rel[1], rel=1e-6)


def test_close_in_the_closing_speed_follows_the_braking_profile():
    ic = intercept_velocity(CFG, 1.1, (2.0, 0.0), (5.0, 0.0), (0.0, 0.0))
    assert ic.v_cmd_h_m_s[0] == pytest.approx(5.0 + math.sqrt(2 * 1.5 * 2.0))


def test_a_platform_faster_than_the_airframe_is_followed_at_the_cruise_speed():
    ic = intercept_velocity(CFG, 1.1, (30.0, 0.0), (16.0, 0.0), (0.0, 0.0))
    assert ic.meet_in_s is None
    assert ic.v_cmd_h_m_s == pytest.approx((ic.cruise_m_s, 0.0))


def test_an_accelerating_platform_is_met_later_than_its_velocity_alone_says():
    still = meeting_time_s(CFG, (20.0, 0.0), (4.0, 0.0), (0.0, 0.0), 13.0)
    faster = meeting_time_s(CFG, (20.0, 0.0), (4.0, 0.0), (1.5, 0.0), 13.0)
    assert faster > still
    # at the meeting time the platform's travel (acceleration for 3 s at most) closes the gap exactly
    ta = min(faster, 3.0)
    travel = 4.0 * faster + 1.5 * ta * (faster - 0.5 * ta)
    assert 20.0 + travel == pytest.approx(13.0 * faster, rel=1e-6)


def test_the_command_leads_the_vehicle_by_a_bounded_step():
    assert lead_limited(CFG, (13.0, 0.0), (1.0, 0.0)) == pytest.approx((3.0, 0.0))
    assert lead_limited(CFG, (2.0, 1.0), (1.0, 0.5)) == (2.0, 1.0)
