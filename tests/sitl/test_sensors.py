"""sitl.sensors: seeded noise has the configured sigma; the rangefinder sees the deck or the ground."""

import math

import numpy as np
import pytest

from sitl.config import PhysicsConfig, PlatformConfig, SensorConfig, Trajectory
from sitl.dynamics import euler_from_quat, quat_from_euler
from sitl.platform import platform_state
from sitl.sensors import accelerometer, attitude, baro, gps, gyro, rangefinder, specific_force_frd, true_range
from sitl.world import Surface, make_world

pytestmark = pytest.mark.timeout(60)

CFG = SensorConfig()
N = 20000
# sample standard deviation of N normal draws: relative standard error 1/sqrt(2N) = 0.5 %
REL = 0.03
STILL = PlatformConfig(
    trajectory=Trajectory.LINE, speed_m_s=0.0, heading_deg=0.0
)  # deck at the origin, north
WORLD = make_world(PhysicsConfig(platform=STILL))
PLAT = platform_state(STILL, 0.0)
LEVEL = (1.0, 0.0, 0.0, 0.0)


def _check_sigma(samples, truth, sigma):
    err = np.asarray(samples) - np.asarray(truth)
    assert np.all(np.abs(err.mean(axis=0)) < 4.0 * sigma / math.sqrt(len(err)))
    np.testing.assert_allclose(err.std(axis=0, ddof=1), sigma, rtol=REL)


def test_gps_noise_has_the_paper_sigma():
    rng = np.random.default_rng(1)
    p, v = (10.0, -3.0, -2.5), (0.5, 0.2, -0.1)
    fixes = [gps(p, v, rng, CFG) for _ in range(N)]
    _check_sigma([f.p_ned_m for f in fixes], p, 0.02)
    _check_sigma([f.v_ned_m_s for f in fixes], v, 0.02)


def test_attitude_noise_is_per_angle():
    rng = np.random.default_rng(2)
    euler = (0.1, -0.05, 3.1)  # yaw near pi: the noisy yaw wraps, compare on the circle
    q = quat_from_euler(*euler)
    s = [attitude(q, rng, CFG) for _ in range(N)]
    err = np.array(
        [
            [a.roll_rad - euler[0], a.pitch_rad - euler[1], math.remainder(a.yaw_rad - euler[2], 2 * math.pi)]
            for a in s
        ]
    )
    _check_sigma(err, (0.0, 0.0, 0.0), np.array([5.2e-4, 5.2e-4, 1.75e-3]))
    assert euler_from_quat(s[0].q) == pytest.approx((s[0].roll_rad, s[0].pitch_rad, s[0].yaw_rad), abs=1e-12)


def test_gyro_accel_range_and_baro_noise():
    rng = np.random.default_rng(3)
    _check_sigma([gyro((0.1, 0.2, -0.3), rng, CFG) for _ in range(N)], (0.1, 0.2, -0.3), 0.003)
    f0 = specific_force_frd((0.0, 0.0, 0.0), LEVEL, 9.8)
    _check_sigma([accelerometer((0.0, 0.0, 0.0), LEVEL, 9.8, rng, CFG) for _ in range(N)], f0, 0.05)
    p = (20.0, 20.0, -3.5)  # 5 m above the ground, away from the deck
    ranges = [rangefinder(WORLD, p, LEVEL, PLAT, rng, CFG) for _ in range(N)]
    _check_sigma([[r.distance_m] for r in ranges], [5.0], 0.09)
    _check_sigma([[baro(p, 488.0, rng, CFG)] for _ in range(N)], [491.5], 0.1)


def test_same_seed_same_samples():
    a = [gyro((0.0, 0.0, 0.0), np.random.default_rng(7), CFG) for _ in range(3)]
    b = [gyro((0.0, 0.0, 0.0), np.random.default_rng(7), CFG) for _ in range(3)]
    assert a == b


def test_accelerometer_reads_specific_force_in_frd():
    assert specific_force_frd((0.0, 0.0, 0.0), LEVEL, 9.8) == pytest.approx((0.0, 0.0, -9.8))
    rolled = quat_from_euler(math.radians(30.0), 0.0, 0.0)
    f = specific_force_frd((0.0, 0.0, 0.0), rolled, 9.8)
    assert f == pytest.approx((0.0, -9.8 * math.sin(math.radians(30.0)), -9.8 * math.cos(math.radians(30.0))))
    free_fall = specific_force_frd((0.0, 0.0, 9.8), rolled, 9.8)
    assert free_fall == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_rangefinder_sees_the_deck_inside_its_edge_and_the_ground_outside():
    height = 2.0  # CoG 2 m above the deck top (z = 0), 3.5 m above the ground (z = 1.5)
    inside = true_range(WORLD, (1.999, 0.5, -height), LEVEL, PLAT)
    outside = true_range(WORLD, (2.001, 0.5, -height), LEVEL, PLAT)
    assert inside == (pytest.approx(height), Surface.DECK)
    assert outside == (pytest.approx(height + 1.5), Surface.GROUND)


def test_rangefinder_measures_slant_range_when_tilted():
    roll = math.radians(20.0)
    d, surface = true_range(WORLD, (30.0, 0.0, -2.0), quat_from_euler(roll, 0.0, 0.0), PLAT)
    assert surface is Surface.GROUND and d == pytest.approx(3.5 / math.cos(roll))


def test_rangefinder_ray_can_hit_the_side_of_the_box():
    # CoG 0.5 m below the deck top, 1 m in front of the front face, pitched 60 deg nose down: the
    # body z ray points backwards-down at 30 deg below the horizontal into the front face
    pitch = math.radians(-60.0)
    d, surface = true_range(WORLD, (3.0, 0.0, 0.5), quat_from_euler(0.0, pitch, 0.0), PLAT)
    assert surface is Surface.DECK
    assert d == pytest.approx(1.0 / math.sin(-pitch))


def test_rangefinder_limits():
    rng = np.random.default_rng(4)
    far = rangefinder(WORLD, (100.0, 0.0, -60.0), LEVEL, PLAT, rng, CFG)
    assert not far.valid and far.distance_m == CFG.range_max_m
    up = rangefinder(WORLD, (100.0, 0.0, -5.0), quat_from_euler(math.pi, 0.0, 0.0), PLAT, rng, CFG)
    assert not up.valid and up.surface is None and math.isinf(up.true_distance_m)
    resting = rangefinder(WORLD, (-4.0, -2.0, 1.35), LEVEL, PLAT, rng, SensorConfig(range_sigma_m=0.0))
    assert resting.valid and resting.distance_m == pytest.approx(0.15)
    noisy_low = [rangefinder(WORLD, (-4.0, -2.0, 1.35), LEVEL, PLAT, rng, CFG).distance_m for _ in range(200)]
    assert min(noisy_low) == CFG.range_min_m and max(noisy_low) <= CFG.range_max_m
