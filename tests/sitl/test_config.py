"""sitl.config: the five physical tables bind from the mission file; defaults are paper.toml."""

from pathlib import Path

import pytest

from missionfile import MissionFileError, load, loads
from sitl.config import (
    DisturbanceKind,
    PhysicsConfig,
    PlatformConfig,
    Trajectory,
    VehicleConfig,
    WorldConfig,
    load_physics,
)

PAPER = Path(__file__).resolve().parents[2] / "missions" / "paper.toml"

pytestmark = pytest.mark.timeout(30)


def test_defaults_are_the_paper_mission():
    assert load_physics(load(PAPER)) == PhysicsConfig()
    assert load_physics(None) == PhysicsConfig()


def test_paper_values_are_bound_with_types():
    cfg = load_physics(load(PAPER))
    assert cfg.vehicle.mass_kg == 1.1
    assert cfg.vehicle.inertia_kg_m2 == (0.013, 0.024, 0.037)
    assert cfg.world.ground_z_m == 1.5
    assert cfg.platform.trajectory is Trajectory.PAPER
    assert cfg.platform.auth_schedule == ((0.0, 0), (15.0, 1))
    assert cfg.disturbances.kind is DisturbanceKind.CONSTANT
    assert cfg.sensors.gyro_sigma_rad_s == 0.003


def test_other_tables_are_not_read():
    cfg = load_physics(loads('[camera]\nrate_hz = 5.0\n[autopilot]\nrate_controller = "paper46"\n'))
    assert cfg == PhysicsConfig()


@pytest.mark.parametrize(
    ("text", "key", "reason"),
    [
        ("[vehicle]\nmass_kg = -1.0", "[vehicle]", "mass_kg must be > 0"),
        ("[vehicle]\ninertia_kg_m2 = [0.013, 0.024, 7.8187e5]", "[vehicle]", "triangle inequality"),
        ("[vehicle]\nthrust_to_weight = 0.9", "[vehicle]", "thrust_to_weight must be > 1"),
        ("[vehicle]\nmass = 1.0", "[vehicle] mass", "unknown key"),
        ("[world]\ngravity_m_s2 = 0.0", "[world]", "gravity_m_s2 must be > 0"),
        ("[world]\ntouchdown_max_tilt_deg = 95.0", "[world]", "touchdown_max_tilt_deg must be < 90"),
        ('[platform]\ntrajectory = "zigzag"', "[platform] trajectory", "must be one of"),
        ("[platform]\nauth_schedule = [[15.0, 1], [0.0, 0]]", "[platform]", "sorted by time"),
        ("[platform]\nauth_schedule = [[0.0, 2]]", "[platform]", "chi must be 0 or 1"),
        ('[platform]\ntrajectory = "segments"', "[platform]", "segments must not be empty"),
        ("[platform]\nsegments = [[0.0, 1.0, 0.0]]", "[platform]", "duration_s must be > 0"),
        ("[platform]\ndeck_width_m = 0.0", "[platform]", "deck_width_m must be > 0"),
        ('[disturbances]\nkind = "gusty"', "[disturbances] kind", "must be one of"),
        ("[disturbances]\nforce_frd_n = [0.1, 0.1]", "[disturbances] force_frd_n", "must have 3"),
        ("[sensors]\ngyro_sigma_rad_s = -0.1", "[sensors]", "gyro_sigma_rad_s must be >= 0"),
        ("[sensors]\nrange_min_m = 50.0", "[sensors]", "range_max_m (40.0) must be > range_min_m"),
    ],
)
def test_bad_values_name_file_table_key_and_reason(text, key, reason):
    with pytest.raises(MissionFileError) as info:
        load_physics(loads(text, "bad.toml"))
    message = str(info.value)
    assert message.startswith(f"bad.toml: {key}")
    assert reason in message


def test_direct_construction_validates_too():
    with pytest.raises(ValueError, match="feet_below_cog_m"):
        VehicleConfig(feet_below_cog_m=-0.1)
    with pytest.raises(ValueError, match="wind_ned_m_s"):
        WorldConfig(wind_ned_m_s=(float("nan"), 0.0, 0.0))
    assert PlatformConfig(trajectory=Trajectory.SEGMENTS, segments=((1.0, 2.0, 0.1),)).segments[0][1] == 2.0
