"""sitl.world: touchdown on the deck, crashes (too fast, tilted, side of the box), the ground, riding."""

import dataclasses
import math

import pytest

from sitl.config import DisturbanceConfig, DisturbanceKind, PhysicsConfig, PlatformConfig, Trajectory
from sitl.dynamics import ZERO_WRENCH, VehicleState, body_z_ned, initial_state, quat_from_euler
from sitl.platform import platform_state
from sitl.world import (
    ContactOutcome,
    Surface,
    advance,
    deck_top_z_m,
    initial_landed,
    lowest_deck_top_z_m,
    make_world,
    resolve_contact,
    to_deck_frame,
)

pytestmark = pytest.mark.timeout(60)

FEET = 0.15
LINE = PlatformConfig(trajectory=Trajectory.LINE, heading_deg=90.0, speed_m_s=2.0)
TURN = PlatformConfig(trajectory=Trajectory.TURN, heading_deg=0.0, speed_m_s=5.0, yaw_rate_rad_s=0.3)
CALM = DisturbanceConfig(kind=DisturbanceKind.OFF)
WORLD = make_world(PhysicsConfig(platform=LINE, disturbances=CALM))
IDLE = (0.0, 0.0, 0.0, 0.0)
LOW = (0.5, 0.5, 0.5, 0.5)  # well below hover (2.7 N per rotor)


def above_deck(world, t_s, offset_deck_m, v_rel_ned, q=(1.0, 0.0, 0.0, 0.0)):
    """A free vehicle whose feet are at ``offset_deck_m`` (deck frame, z up is negative) at t_s."""
    plat = platform_state(world.cfg.platform, t_s)
    c, s = math.cos(plat.yaw_rad), math.sin(plat.yaw_rad)
    x, y, z = offset_deck_m
    bz = body_z_ned(q)
    p = (
        plat.p_ned_m[0] + c * x - s * y - FEET * bz[0],
        plat.p_ned_m[1] + s * x + c * y - FEET * bz[1],
        deck_top_z_m(world, plat) + z - FEET * bz[2],
    )
    v = tuple(pv + dv for pv, dv in zip(plat.v_ned_m_s, v_rel_ned))
    return VehicleState(p, v, q, (0.0, 0.0, 0.0), (0.5, 0.5, 0.5, 0.5))


def first_event(result):
    assert result.events, "expected a contact event"
    return result.events[0][1]


def test_gentle_touchdown_on_the_deck_then_rides_along():
    s = above_deck(WORLD, 3.0, (0.5, -0.3, -0.002), (0.0, 0.0, 0.3))
    r = advance(WORLD, s, None, LOW, 3.0, n=20)
    ev = first_event(r)
    assert ev.outcome is ContactOutcome.TOUCHDOWN and ev.surface is Surface.DECK
    assert ev.p_surface_m == pytest.approx((0.5, -0.3), abs=0.01)
    assert 0.3 < ev.v_rel_ned_m_s[2] < 0.37  # 0.3 m/s plus up to 2 mm of free-ish fall
    assert ev.tilt_rad == pytest.approx(0.0, abs=1e-9)
    assert r.landed is not None and r.landed.surface is Surface.DECK
    later = advance(WORLD, r.state, r.landed, LOW, r.t_s, n=2000)
    plat = platform_state(WORLD.cfg.platform, later.t_s)
    assert later.events == ()
    assert to_deck_frame(plat, later.state.p_ned_m) == pytest.approx((0.5, -0.3, -FEET), abs=0.01)
    assert later.state.v_ned_m_s == pytest.approx(plat.v_ned_m_s, abs=1e-12)


@pytest.mark.parametrize(
    ("v_rel", "q", "reason"),
    [
        ((0.0, 0.0, 2.0), (1.0, 0.0, 0.0, 0.0), "vertical speed"),
        ((1.5, 0.0, 0.3), (1.0, 0.0, 0.0, 0.0), "horizontal speed"),
        ((0.0, 0.0, 0.3), quat_from_euler(math.radians(45.0), 0.0, 0.0), "tilt"),
    ],
)
def test_deck_contact_beyond_the_limits_is_a_crash(v_rel, q, reason):
    s = above_deck(WORLD, 2.0, (0.0, 0.0, -0.001), v_rel, q)
    ev = first_event(advance(WORLD, s, None, LOW, 2.0, n=30))
    assert ev.outcome is ContactOutcome.CRASH and ev.surface is Surface.DECK
    assert reason in ev.reason


def test_flying_into_the_side_of_the_box_is_a_crash():
    plat = platform_state(LINE, 1.0)
    # half a metre below the deck top, 5 cm in front of the box's front face, closing at 3 m/s
    s = above_deck(
        WORLD,
        1.0,
        (2.05, 0.0, 0.5),
        (3.0 * math.cos(plat.yaw_rad + math.pi), 3.0 * math.sin(plat.yaw_rad + math.pi), 0.0),
    )
    s = dataclasses.replace(s, rotor_thrust_n=(2.695,) * 4, v_ned_m_s=(s.v_ned_m_s[0], s.v_ned_m_s[1], 0.0))
    ev = first_event(advance(WORLD, s, None, (2.695,) * 4, 1.0, n=100))
    assert ev.outcome is ContactOutcome.CRASH
    assert "side of the platform" in ev.reason


def test_boots_resting_on_the_ground_without_events():
    s0 = initial_state(WORLD.cfg.vehicle)
    landed = initial_landed(WORLD, s0)
    assert landed.surface is Surface.GROUND
    r = advance(WORLD, s0, landed, IDLE, 0.0, n=1000)
    assert r.events == ()
    assert r.state.p_ned_m == pytest.approx((-4.0, -2.0, 1.35), abs=1e-12)
    assert r.state.v_ned_m_s == (0.0, 0.0, 0.0)


def test_lift_off_when_thrust_exceeds_weight():
    s0 = initial_state(WORLD.cfg.vehicle)
    landed = initial_landed(WORLD, s0)
    r = advance(WORLD, s0, landed, (4.0,) * 4, 0.0, n=500)
    kinds = [ev.outcome for _, ev in r.events]
    assert kinds == [ContactOutcome.LIFTOFF]
    hover_n = WORLD.params.weight_n / 4.0
    t_lift = r.events[0][0]
    # first-order lag: 4 (1 - exp(-t/tau)) > hover per rotor at t = -tau ln(1 - hover/4)
    assert t_lift == pytest.approx(-0.015 * math.log(1.0 - hover_n / 4.0), abs=0.0015)
    assert r.landed is None and r.state.p_ned_m[2] < 1.35 and r.state.v_ned_m_s[2] < 0.0


def test_landing_on_the_ground_is_normal_and_hitting_it_hard_is_a_crash():
    def falling(vz):
        return VehicleState(
            (-10.0, -10.0, 1.5 - FEET - 0.001), (0.2, 0.0, vz), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), LOW
        )

    ev = first_event(advance(WORLD, falling(0.7), None, LOW, 0.0, n=20))
    assert ev.outcome is ContactOutcome.TOUCHDOWN and ev.surface is Surface.GROUND
    ev = first_event(advance(WORLD, falling(4.0), None, LOW, 0.0, n=20))
    assert ev.outcome is ContactOutcome.CRASH and ev.surface is Surface.GROUND
    assert "vertical speed" in ev.reason


def test_touchdown_on_a_turning_deck_uses_the_deck_point_velocity_and_rides_with_it():
    world = make_world(PhysicsConfig(platform=TURN, disturbances=CALM))
    plat = platform_state(TURN, 2.0)
    # feet 1.5 m ahead of the centre: the deck point moves at v_R + r x (1.5 along heading)
    c, s = math.cos(plat.yaw_rad), math.sin(plat.yaw_rad)
    point_v = (-0.3 * 1.5 * s, 0.3 * 1.5 * c, 0.0)
    st = above_deck(world, 2.0, (1.5, 0.0, -0.001), (point_v[0], point_v[1], 0.3))
    r = advance(world, st, None, LOW, 2.0, n=10)
    ev = first_event(r)
    assert ev.outcome is ContactOutcome.TOUCHDOWN
    assert math.hypot(ev.v_rel_ned_m_s[0], ev.v_rel_ned_m_s[1]) < 0.02
    ride = advance(world, r.state, r.landed, LOW, r.t_s, n=3000)
    plat = platform_state(TURN, ride.t_s)
    assert to_deck_frame(plat, ride.state.p_ned_m) == pytest.approx((1.5, 0.0, -FEET), abs=0.01)
    nxt = advance(world, ride.state, ride.landed, LOW, ride.t_s, n=1)
    numeric_v = tuple((a - b) / 0.001 for a, b in zip(nxt.state.p_ned_m, ride.state.p_ned_m))
    assert numeric_v == pytest.approx(ride.state.v_ned_m_s, abs=0.01)


def test_resolve_contact_leaves_a_vehicle_in_the_air_alone():
    s = above_deck(WORLD, 0.0, (0.0, 0.0, -1.0), (0.0, 0.0, 0.5))
    out, ev, landed = resolve_contact(WORLD, s, platform_state(LINE, 0.0), None)
    assert out is s and ev is None and landed is None


def test_advance_equals_checking_contact_after_every_single_step():
    from sitl.dynamics import step

    s0 = above_deck(WORLD, 1.0, (0.2, 0.1, -0.1), (0.0, 0.0, 0.3))
    cmd = (2.0, 2.0, 2.0, 2.0)
    fast = advance(WORLD, s0, None, cmd, 1.0, n=600)
    s, landed, events = s0, None, []
    for k in range(600):
        s = step(s, cmd, ZERO_WRENCH, WORLD.params, 0.001)
        t1 = 1.0 + (k + 1) * 0.001
        s, ev, landed = resolve_contact(WORLD, s, platform_state(LINE, t1), landed, 0.001)
        if ev is not None:
            events.append((t1, ev))
    assert fast.state == s and fast.landed == landed
    assert [(round(t, 9), e) for t, e in fast.events] == [(round(t, 9), e) for t, e in events]
    assert [e.outcome for _, e in events] == [ContactOutcome.TOUCHDOWN]
    assert lowest_deck_top_z_m(WORLD) == 0.0
