"""sitl.poscontrol: PX4-like cascade in closed loop with the real dynamics, mixer and rate loop."""

import math

import numpy as np
import pytest

from sitl.config import PhysicsConfig
from sitl.dynamics import euler_from_quat, initial_state, quat_from_euler, tilt_rad
from sitl.poscontrol import (
    Estimate,
    LandDetectorState,
    PosControlConfig,
    PosControlState,
    PositionSetpoint,
    PosMode,
    attitude_from_body_z,
    attitude_rates,
    detect_landed,
    thrust_setpoint_ned,
    update,
    velocity_setpoint,
)
from sitl.ratecontrol import make_rate_controller
from sitl.sensors import attitude, gps
from sitl.world import ContactOutcome, Surface, advance_rate_controlled, initial_landed, make_world

pytestmark = pytest.mark.timeout(60)

WORLD = make_world(PhysicsConfig())  # paper mission: constant disturbance, paper sensor noise
PARAMS = WORLD.params
CFG = PosControlConfig()
TICK_S = 0.01
LEVEL = (1.0, 0.0, 0.0, 0.0)


def closed_loop(schedule, seconds, seed=1):
    """Fly from the boot pose with ``schedule(t) -> PositionSetpoint``; noisy GPS and AHRS."""
    rng = np.random.default_rng(seed)
    ctl = make_rate_controller("pid", PARAMS.inertia_kg_m2)
    cs = ctl.initial_state()
    s = initial_state(WORLD.cfg.vehicle)
    landed = initial_landed(WORLD, s)
    ps, ld = PosControlState(), LandDetectorState()
    t, deficit = 0.0, (0.0, 0.0, 0.0)
    rows, events = [], []
    for _ in range(round(seconds / TICK_S)):
        fix = gps(s.p_ned_m, s.v_ned_m_s, rng, WORLD.cfg.sensors)
        est = Estimate(fix.p_ned_m, fix.v_ned_m_s, attitude(s.q, rng, WORLD.cfg.sensors).q)
        ps, rate_sp, thrust = update(CFG, PARAMS, est, schedule(t), ps, TICK_S)
        ld = detect_landed(CFG, PARAMS, ld, thrust, est.v_ned_m_s, TICK_S)
        r = advance_rate_controlled(
            WORLD,
            s,
            landed,
            ctl,
            cs,
            rate_sp,
            thrust * PARAMS.thrust_max_n,
            t,
            rng,
            10,
            deficit_frd_n_m=deficit,
        )
        s, landed, t, cs, deficit = r.state, r.landed, r.t_s, r.ctl_state, r.mixer.torque_deficit_frd_n_m
        events += r.events
        rows.append((t, *s.p_ned_m, *s.v_ned_m_s, tilt_rad(s.q), thrust, ld.landed))
    return np.array(rows), events


START = initial_state(WORLD.cfg.vehicle).p_ned_m
HOVER_4M = (START[0], START[1], START[2] - 4.0)


def test_takes_off_from_the_ground_to_4_m_and_holds_within_0_1_m():
    log, events = closed_loop(lambda t: PositionSetpoint(PosMode.TAKEOFF, HOVER_4M, 0.0), 14.0)
    assert [ev.outcome for _, ev in events] == [ContactOutcome.LIFTOFF]
    climb = log[(log[:, 0] > 0.5) & (log[:, 0] < 2.0), 6]
    assert -CFG.takeoff_speed_m_s - 0.1 < climb.min() < -1.0  # climbs at about the takeoff speed
    hold = log[log[:, 0] > 7.0]
    err = np.linalg.norm(hold[:, 1:4] - np.array(HOVER_4M), axis=1)
    assert err.max() < 0.1
    assert hold[:, 7].max() < math.radians(5.0)


def test_land_descends_at_the_landing_speed_touches_down_and_detects_landed():
    def schedule(t):
        mode = PosMode.HOLD if t < 6.0 else PosMode.LAND
        return PositionSetpoint(mode, HOVER_4M, 0.0)

    log, events = closed_loop(schedule, 14.0)
    kinds = [(ev.outcome, ev.surface) for _, ev in events]
    assert kinds == [(ContactOutcome.LIFTOFF, Surface.GROUND), (ContactOutcome.TOUCHDOWN, Surface.GROUND)]
    t_touch = events[1][0]
    descending = log[(log[:, 0] > 7.5) & (log[:, 0] < t_touch - 0.3), 6]
    assert descending.mean() == pytest.approx(CFG.land_speed_m_s, abs=0.05)
    assert events[1][1].v_rel_ned_m_s[2] == pytest.approx(CFG.land_speed_m_s, abs=0.1)
    landed_at = log[log[:, 9] > 0, 0]
    assert len(landed_at) and t_touch + CFG.land_detect_s <= landed_at[0] < t_touch + 3.0


def test_tilt_stays_within_the_limit_on_a_long_dash():
    far = (START[0] + 60.0, START[1], START[2] - 4.0)
    log, _ = closed_loop(lambda t: PositionSetpoint(PosMode.HOLD, far, 0.0), 8.0)
    assert log[:, 7].max() < math.radians(CFG.tilt_max_deg + 3.0)
    assert np.hypot(log[:, 4], log[:, 5]).max() < 1.1 * CFG.xy_vel_max_m_s  # integral overshoot vs drag


def test_velocity_setpoint_limits_and_landing_speed_schedule():
    est = Estimate((0.0, 0.0, -20.0), (0.0, 0.0, 0.0), LEVEL)
    v = velocity_setpoint(CFG, est, PositionSetpoint(PosMode.HOLD, (100.0, 0.0, -20.0), 0.0))
    assert v == pytest.approx((CFG.xy_vel_max_m_s, 0.0, 0.0))
    v = velocity_setpoint(CFG, est, PositionSetpoint(PosMode.TAKEOFF, (0.0, 0.0, -40.0), 0.0))
    assert v[2] == -CFG.takeoff_speed_m_s
    land = PositionSetpoint(PosMode.LAND, (0.0, 0.0, 0.0), 0.0)
    assert velocity_setpoint(CFG, est, land)[2] == CFG.land_speed_m_s
    high = Estimate(est.p_ned_m, est.v_ned_m_s, LEVEL, dist_bottom_m=20.0)
    mid = Estimate(est.p_ned_m, est.v_ned_m_s, LEVEL, dist_bottom_m=7.5)
    assert velocity_setpoint(CFG, high, land)[2] == CFG.z_vel_max_dn_m_s
    assert velocity_setpoint(CFG, mid, land)[2] == pytest.approx(
        0.5 * (CFG.land_speed_m_s + CFG.z_vel_max_dn_m_s)
    )


def test_thrust_vector_keeps_the_vertical_and_caps_the_tilt():
    m, g = PARAMS.mass_kg, PARAMS.gravity_m_s2
    (fx, fy, fz), sat = thrust_setpoint_ned(CFG, PARAMS, (30.0, -40.0, 0.0))
    assert fz == pytest.approx(-m * g) and sat == 0.0
    assert math.atan2(math.hypot(fx, fy), -fz) == pytest.approx(math.radians(CFG.tilt_max_deg))
    assert fy / fx == pytest.approx(-40.0 / 30.0)
    (fx, fy, fz), sat = thrust_setpoint_ned(CFG, PARAMS, (0.0, 0.0, -30.0))  # climb beyond T_max
    assert fz == pytest.approx(-PARAMS.thrust_max_n) and sat == 1.0 and fx == fy == 0.0
    (_, _, fz), sat = thrust_setpoint_ned(CFG, PARAMS, (0.0, 0.0, 30.0))  # dive: minimum thrust
    assert fz == pytest.approx(-CFG.thrust_min_norm * PARAMS.thrust_max_n) and sat == -1.0


@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.5])
def test_attitude_from_body_z_keeps_the_heading(yaw):
    assert attitude_from_body_z((0.0, 0.0, 1.0), yaw) == pytest.approx(
        quat_from_euler(0.0, 0.0, yaw), abs=1e-12
    )
    z = np.array([0.3, -0.2, 0.9])
    z /= np.linalg.norm(z)
    q = attitude_from_body_z(tuple(z), yaw)
    w, x, y, qz = q
    body_z = (2 * (x * qz + w * y), 2 * (y * qz - w * x), 1 - 2 * (x * x + y * y))
    assert body_z == pytest.approx(tuple(z), abs=1e-12)


def test_attitude_rates_are_tilt_first_with_weighted_yaw():
    roll_err = 0.1
    r = attitude_rates(CFG, LEVEL, quat_from_euler(roll_err, 0.0, 0.0))
    assert r[0] == pytest.approx(2.0 * math.sin(roll_err / 2.0) * CFG.roll_p, rel=1e-12)
    assert r[1] == pytest.approx(0.0, abs=1e-12) and r[2] == pytest.approx(0.0, abs=1e-12)
    yaw_err = 0.4
    r = attitude_rates(CFG, LEVEL, quat_from_euler(0.0, 0.0, yaw_err))
    yaw_w = CFG.yaw_p / CFG.roll_p
    assert r[2] == pytest.approx(2.0 * math.sin(yaw_w * yaw_err / 2.0) * CFG.yaw_p, rel=1e-9)
    # a big yaw error does not change the tilt correction
    both = attitude_rates(CFG, LEVEL, quat_from_euler(roll_err, 0.0, 2.0))
    assert math.hypot(both[0], both[1]) == pytest.approx(
        2.0 * math.sin(roll_err / 2.0) * CFG.roll_p, rel=1e-6
    )
    assert abs(euler_from_quat(quat_from_euler(0.0, 0.0, 2.0))[2] - 2.0) < 1e-12
    limited = attitude_rates(CFG, LEVEL, quat_from_euler(2.5, 0.0, 0.0))
    assert limited[0] == CFG.rate_max_rad_s[0]


def test_land_detector_needs_low_thrust_and_no_vertical_motion_for_a_second():
    st = LandDetectorState()
    for _ in range(99):
        st = detect_landed(CFG, PARAMS, st, 0.1, (0.0, 0.0, 0.05), TICK_S)
    assert not st.landed
    st = detect_landed(CFG, PARAMS, st, 0.1, (0.0, 0.0, 0.05), TICK_S)
    st = detect_landed(CFG, PARAMS, st, 0.1, (0.0, 0.0, 0.05), TICK_S)
    assert st.landed
    assert not detect_landed(CFG, PARAMS, st, 0.5, (0.0, 0.0, 0.0), TICK_S).landed  # hover thrust
    assert not detect_landed(CFG, PARAMS, st, 0.1, (0.0, 0.0, 0.6), TICK_S).landed  # sinking


def test_bad_inputs_are_refused():
    est = Estimate((0.0, 0.0, math.nan), (0.0, 0.0, 0.0), LEVEL)
    with pytest.raises(ValueError, match="not finite"):
        update(
            CFG, PARAMS, est, PositionSetpoint(PosMode.HOLD, (0.0, 0.0, 0.0), 0.0), PosControlState(), TICK_S
        )
    with pytest.raises(ValueError, match="tilt_max_deg"):
        PosControlConfig(tilt_max_deg=95.0)
