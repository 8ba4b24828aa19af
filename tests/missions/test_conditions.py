"""The ``[campaign]`` table: distributions drawn per seed, written into the mission, bad tables refused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from missionfile import MissionFileError, loads
from missions.conditions import (
    CONDITIONS,
    Choice,
    Normal,
    Uniform,
    apply_conditions,
    campaign_spec,
    draw,
    overlay,
)


def spec_of(text: str, source: str = "m.toml"):
    return campaign_spec(loads(text, source))


SPEC = spec_of(
    """
[campaign]
wind_speed_m_s = { uniform = [0.0, 4.0] }
disturbance_force_n = { normal = [0.1, 0.05], min = 0.0, max = 0.3 }
camera_drop_probability = { choice = [0.0, 0.2, 0.5] }
sensor_noise_scale = 1.5
"""
)
SEEDS = range(1, 2001)


def test_the_table_binds_to_one_distribution_per_condition_sorted_by_name():
    assert SPEC.names == (
        "camera_drop_probability",
        "disturbance_force_n",
        "sensor_noise_scale",
        "wind_speed_m_s",
    )
    d = dict(SPEC.distributions)
    assert d["wind_speed_m_s"] == Uniform(0.0, 4.0)
    assert d["disturbance_force_n"] == Normal(0.1, 0.05, 0.0, 0.3)
    assert d["camera_drop_probability"] == Choice((0.0, 0.2, 0.5))
    assert draw(SPEC, 7)["sensor_noise_scale"] == 1.5


def test_a_seed_always_draws_the_same_conditions_and_seeds_differ():
    assert draw(SPEC, 5) == draw(SPEC, 5)
    assert draw(SPEC, 5)["wind_speed_m_s"] != draw(SPEC, 6)["wind_speed_m_s"]


def test_a_condition_draws_the_same_whatever_other_conditions_exist():
    alone = spec_of("[campaign]\nwind_speed_m_s = { uniform = [0.0, 4.0] }\n")
    for seed in (1, 2, 99):
        assert draw(alone, seed)["wind_speed_m_s"] == draw(SPEC, seed)["wind_speed_m_s"]


def test_uniform_draws_follow_the_uniform_law():
    v = np.array([draw(SPEC, s)["wind_speed_m_s"] for s in SEEDS])
    assert v.min() >= 0.0 and v.max() <= 4.0
    assert stats.kstest(v, stats.uniform(loc=0.0, scale=4.0).cdf).pvalue > 0.01


def test_normal_draws_follow_the_normal_law_clipped_to_min_max():
    v = np.array([draw(SPEC, s)["disturbance_force_n"] for s in SEEDS])
    assert v.min() >= 0.0 and v.max() <= 0.3
    inside = v[(v > 0.0) & (v < 0.3)]
    ref = stats.truncnorm((0.0 - 0.1) / 0.05, (0.3 - 0.1) / 0.05, loc=0.1, scale=0.05)
    assert stats.kstest(inside, ref.cdf).pvalue > 0.01
    # the clipped mass sits on the bound: P(X < 0) = Phi(-2) = 2.3 %
    assert abs(np.mean(v == 0.0) - stats.norm.cdf(-2.0)) < 0.01


def test_choice_draws_every_option_equally_often():
    choice = spec_of("[campaign]\ncamera_drop_probability = { choice = [0.0, 0.2, 0.5] }\n")
    seeds = range(1, 10001)
    v = [draw(choice, s)["camera_drop_probability"] for s in seeds]
    counts = [v.count(o) for o in (0.0, 0.2, 0.5)]
    assert sum(counts) == len(seeds)
    assert v[:50] == [draw(SPEC, s)["camera_drop_probability"] for s in range(1, 51)], "same draws in SPEC"
    assert stats.chisquare(counts).pvalue > 0.01


def test_wind_from_north_blows_south():
    doc = apply_conditions({}, {"wind_speed_m_s": 3.0, "wind_from_deg": 0.0})
    assert doc["world"]["wind_ned_m_s"] == pytest.approx([-3.0, 0.0, 0.0])
    doc = apply_conditions({}, {"wind_speed_m_s": 2.0, "wind_from_deg": 90.0})
    assert doc["world"]["wind_ned_m_s"] == pytest.approx([0.0, -2.0, 0.0], abs=1e-12)


def test_conditions_land_in_the_tables_the_sitl_binds():
    from sitl.camera_config import load_camera_config
    from sitl.config import SensorConfig, load_physics

    base = loads(
        '[sensors]\ngps_sigma_m = 0.1\n[platform]\ntrajectory = "line"\n[campaign]\nx = 1\n', "m.toml"
    )
    doc = apply_conditions(
        base.doc,
        {
            "sensor_noise_scale": 2.0,
            "range_sigma_m": 0.3,
            "disturbance_force_n": 0.2,
            "disturbance_torque_n_m": 0.05,
            "platform_speed_m_s": 4.0,
            "camera_drop_probability": 0.5,
            "initial_offset_n_m": 1.0,
            "initial_offset_e_m": -0.5,
        },
    )
    assert "campaign" not in doc
    m = loads("", "flown.toml")
    m = type(m)("flown.toml", doc)
    phys = load_physics(m)
    assert phys.sensors.gps_sigma_m == pytest.approx(0.2)  # the mission's 0.1, scaled
    assert phys.sensors.gyro_sigma_rad_s == pytest.approx(2.0 * SensorConfig().gyro_sigma_rad_s)
    assert phys.sensors.range_sigma_m == 0.3  # set after the scale
    assert phys.disturbances.force_frd_n == (0.2, 0.2, 0.2)
    assert phys.disturbances.sin_torque_amplitude_n_m == 0.05
    assert phys.platform.speed_m_s == 4.0
    assert phys.vehicle.initial_position_ned_m == pytest.approx((-3.0, -2.5, 1.35))
    assert load_camera_config(m).drop_probability == 0.5


def test_overlay_merges_tables_deeply_and_leaves_the_original_alone():
    doc = {"link": {"host": "127.0.0.1"}, "mission": {"name": "x"}}
    out = overlay(doc, {"link": {"loss_probability": 0.1}, "camera": {"drop_probability": 0.5}})
    assert out == {"link": {"host": "127.0.0.1", "loss_probability": 0.1}, "mission": {"name": "x"},
                   "camera": {"drop_probability": 0.5}}  # fmt: skip
    assert doc == {"link": {"host": "127.0.0.1"}, "mission": {"name": "x"}}


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("wind_sped_m_s = 1.0", r"m.toml: \[campaign\] wind_sped_m_s: unknown condition \(known: "),
        ("wind_speed_m_s = { gamma = [1, 2] }", r"\[campaign\] wind_speed_m_s: must be a number or one of"),
        (
            "wind_speed_m_s = { uniform = [3.0, 1.0] }",
            r"\[campaign\] wind_speed_m_s.uniform: low must be <= high",
        ),
        ("wind_speed_m_s = { uniform = [1.0] }", r"wind_speed_m_s.uniform: must be \[low, high\]"),
        (
            "wind_speed_m_s = { uniform = [-1.0, 1.0] }",
            r"wind_speed_m_s: values must be numbers in \[0, 50\]",
        ),
        ("disturbance_force_n = { normal = [0.1, -1.0] }", r"disturbance_force_n.normal: sigma must be >= 0"),
        ("camera_drop_probability = { choice = [] }", r"camera_drop_probability.choice: must not be empty"),
        ("camera_drop_probability = { choice = [0.5, 2.0] }", r"values must be numbers in \[0, 1\]"),
        ('camera_drop_probability = "often"', r"camera_drop_probability: must be a finite number"),
        ("wind_speed_m_s = { uniform = [0, 1], min = 0 }", r"min/max clip only a normal distribution"),
        (
            "platform_speed_m_s = { uniform = [1, 2] }",
            r'platform_speed_m_s: has no effect on \[platform\] trajectory = "paper"',
        ),
    ],
)
def test_bad_campaign_tables_are_refused_with_the_file_and_the_key(body, message):
    with pytest.raises(MissionFileError, match=message):
        spec_of(f"[campaign]\n{body}\n")


def test_every_condition_has_a_range_and_a_unit_in_its_name():
    units = ("_m_s", "_deg", "_n", "_n_m", "_m", "_s", "_rad_s", "_probability", "_scale", "_sigma")
    for name, ((lo, hi), _) in CONDITIONS.items():
        assert lo < hi and math.isfinite(lo) and math.isfinite(hi)
        assert name.endswith(units), name
