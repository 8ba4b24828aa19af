"""sitl.platform: trajectories against their closed forms and their own derivatives; chi schedule."""

import math

import pytest

from sitl.config import PlatformConfig, Trajectory
from sitl.platform import auth_at, platform_state

pytestmark = pytest.mark.timeout(30)

H = 1e-4
CONFIGS = {
    "paper": PlatformConfig(),
    "line": PlatformConfig(
        trajectory=Trajectory.LINE, heading_deg=30.0, speed_m_s=5.0, start_ned_m=(1.0, 2.0, 0.0)
    ),
    "turn": PlatformConfig(trajectory=Trajectory.TURN, heading_deg=-20.0, speed_m_s=5.0, yaw_rate_rad_s=0.3),
    "stop_and_go": PlatformConfig(
        trajectory=Trajectory.STOP_AND_GO,
        heading_deg=30.0,
        speed_m_s=3.0,
        move_s=8.0,
        stop_s=4.0,
        accel_max_m_s2=1.0,
    ),
    "segments": PlatformConfig(
        trajectory=Trajectory.SEGMENTS, segments=((10.0, 1.0, 0.0), (math.pi, 2.0, 0.5), (5.0, 3.0, -0.2))
    ),
    "accelerate": PlatformConfig(
        trajectory=Trajectory.ACCELERATE,
        heading_deg=40.0,
        speed_m_s=12.0,
        accel_max_m_s2=1.5,
        accel_start_s=3.0,
    ),
    "figure8": PlatformConfig(
        trajectory=Trajectory.FIGURE8,
        heading_deg=-30.0,
        speed_m_s=6.0,
        figure8_length_m=40.0,
        start_ned_m=(5.0, 1.0, 0.0),
    ),
}
TIMES = [0.37 + 1.713 * k for k in range(24)]  # 0.4 .. 39.8 s, off the phase boundaries


def _diff(f, t):
    a, b = f(t + H), f(t - H)
    return tuple((x - y) / (2 * H) for x, y in zip(a, b))


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_velocity_and_acceleration_are_the_derivatives(name):
    cfg = CONFIGS[name]
    for t in TIMES:
        s = platform_state(cfg, t)
        assert _diff(lambda u: platform_state(cfg, u).p_ned_m, t) == pytest.approx(s.v_ned_m_s, abs=1e-6)
        assert _diff(lambda u: platform_state(cfg, u).v_ned_m_s, t) == pytest.approx(s.a_ned_m_s2, abs=1e-5)
        yaw_rate = (platform_state(cfg, t + H).yaw_rad - platform_state(cfg, t - H).yaw_rad) / (2 * H)
        assert yaw_rate == pytest.approx(s.yaw_rate_rad_s, abs=1e-6)
        speed = math.hypot(s.v_ned_m_s[0], s.v_ned_m_s[1])
        if speed > 1e-9:
            heading = math.atan2(s.v_ned_m_s[1], s.v_ned_m_s[0])
            assert math.remainder(heading - s.yaw_rad, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_paper_trajectory_is_the_section_iv_formula():
    for t in TIMES:
        s = platform_state(CONFIGS["paper"], t)
        expected = (0.5 * t, 2 * math.sin(0.2 * t) + 2 * math.cos(0.2 * t), 0.0)
        assert s.p_ned_m == pytest.approx(expected, abs=1e-12)
    assert platform_state(CONFIGS["paper"], 0.0).p_ned_m == pytest.approx((0.0, 2.0, 0.0))


def test_line_covers_speed_times_time_along_its_heading():
    s = platform_state(CONFIGS["line"], 4.0)
    h = math.radians(30.0)
    assert s.p_ned_m == pytest.approx((1.0 + 20.0 * math.cos(h), 2.0 + 20.0 * math.sin(h), 0.0))
    assert s.a_ned_m_s2 == (0.0, 0.0, 0.0)


def test_turn_is_a_circle_of_radius_v_over_r_turning_right():
    cfg = CONFIGS["turn"]
    radius = 5.0 / 0.3
    psi0 = math.radians(-20.0)
    centre = (-radius * math.sin(psi0), radius * math.cos(psi0))  # to the right of the heading
    for t in TIMES:
        p = platform_state(cfg, t).p_ned_m
        assert math.hypot(p[0] - centre[0], p[1] - centre[1]) == pytest.approx(radius, rel=1e-12)
        a = platform_state(cfg, t).a_ned_m_s2
        assert math.hypot(a[0], a[1]) == pytest.approx(5.0 * 0.3, rel=1e-12)


def test_stop_and_go_ramps_within_the_acceleration_bound_and_stops():
    cfg = CONFIGS["stop_and_go"]
    t_r = math.pi * 3.0 / 2.0
    period = 2 * t_r + 8.0 + 4.0
    peak = max(math.hypot(*platform_state(cfg, 0.01 * k).a_ned_m_s2[:2]) for k in range(int(period * 100)))
    assert peak == pytest.approx(1.0, abs=1e-3) and peak <= 1.0 + 1e-12
    standing = platform_state(cfg, 2 * t_r + 8.0 + 2.0)
    assert standing.v_ned_m_s == (0.0, 0.0, 0.0)
    one_cycle = platform_state(cfg, period).p_ned_m
    assert math.hypot(one_cycle[0], one_cycle[1]) == pytest.approx(3.0 * (t_r + 8.0), rel=1e-12)
    assert platform_state(cfg, t_r + 3.0).v_ned_m_s[0] == pytest.approx(3.0 * math.cos(math.radians(30.0)))


def test_segments_chain_exactly_and_stop_after_the_last():
    cfg = CONFIGS["segments"]
    after_quarter_turn = platform_state(cfg, 10.0 + math.pi)
    assert after_quarter_turn.p_ned_m == pytest.approx((14.0, 4.0, 0.0), abs=1e-9)
    assert after_quarter_turn.yaw_rad == pytest.approx(math.pi / 2)
    for boundary in (10.0, 10.0 + math.pi):
        a = platform_state(cfg, boundary - 1e-9).p_ned_m
        b = platform_state(cfg, boundary + 1e-9).p_ned_m
        assert a == pytest.approx(b, abs=1e-7)
    end = platform_state(cfg, 100.0)
    assert end.v_ned_m_s == (0.0, 0.0, 0.0)
    assert end.p_ned_m == platform_state(cfg, 200.0).p_ned_m
    assert end.yaw_rad == pytest.approx(math.pi / 2 - 1.0)


def test_auth_schedule_holds_the_last_entry():
    paper = PlatformConfig()
    assert not auth_at(paper, 14.999)
    assert auth_at(paper, 15.0) and auth_at(paper, 40.0)
    withdrawn = PlatformConfig(auth_schedule=((5.0, 1), (17.0, 0), (24.0, 1)))
    assert [auth_at(withdrawn, t) for t in (0.0, 5.0, 16.0, 17.0, 23.9, 24.0)] == [
        False,
        True,
        True,
        False,
        False,
        True,
    ]
    assert not auth_at(PlatformConfig(auth_schedule=()), 100.0)


def test_accelerate_stands_then_ramps_at_the_set_acceleration_to_the_cruise_speed():
    cfg = CONFIGS["accelerate"]
    assert platform_state(cfg, 2.9).v_ned_m_s == (0.0, 0.0, 0.0)
    assert platform_state(cfg, 2.9).p_ned_m == cfg.start_ned_m
    mid = platform_state(cfg, 3.0 + 4.0)
    assert math.hypot(*mid.v_ned_m_s[:2]) == pytest.approx(6.0)
    assert math.hypot(*mid.a_ned_m_s2[:2]) == pytest.approx(1.5)
    assert math.hypot(*mid.p_ned_m[:2]) == pytest.approx(0.5 * 1.5 * 16.0)
    cruise = platform_state(cfg, 3.0 + 8.0 + 5.0)  # 12 / 1.5 = 8 s of ramp, then 5 s at 12 m/s
    assert math.hypot(*cruise.v_ned_m_s[:2]) == pytest.approx(12.0)
    assert math.hypot(*cruise.p_ned_m[:2]) == pytest.approx(0.5 * 12.0 * 8.0 + 12.0 * 5.0)
    assert cruise.yaw_rad == pytest.approx(math.radians(40.0))


def test_figure8_is_closed_with_its_top_speed_at_the_crossing_and_its_tips_at_half_length():
    cfg = CONFIGS["figure8"]
    big_a = 20.0
    period = 2 * math.pi * math.sqrt(2.0) * big_a / 6.0
    assert platform_state(cfg, period).p_ned_m == pytest.approx(platform_state(cfg, 0.0).p_ned_m, abs=1e-9)
    speeds = [math.hypot(*platform_state(cfg, period * k / 400).v_ned_m_s[:2]) for k in range(400)]
    assert max(speeds) == pytest.approx(6.0) and speeds[0] == pytest.approx(6.0)
    assert speeds[100] == pytest.approx(6.0 / math.sqrt(2.0))  # at the tip
    assert min(speeds) == pytest.approx(
        math.sqrt(7.0 / 32.0) * 6.0, rel=1e-4
    )  # sampled; min of (cos^2 x + cos^2 2x) / 2 at cos^2 x = 3/8
    tip = platform_state(cfg, period / 4).p_ned_m
    assert math.dist(tip, cfg.start_ned_m) == pytest.approx(big_a)
    psi = math.radians(-30.0)
    assert (tip[0] - 5.0, tip[1] - 1.0) == pytest.approx((big_a * math.cos(psi), big_a * math.sin(psi)))
    yaw_rates = [platform_state(cfg, period * k / 400).yaw_rate_rad_s for k in range(400)]
    assert min(yaw_rates) < 0.0 < max(yaw_rates)  # it turns both ways
