"""The simulated battery: linear in sim time, bound from ``[battery]``."""

from __future__ import annotations

import pytest

from missionfile import MissionFileError, loads
from sitl.battery import BatteryConfig, BatteryReading, battery_at
from sitl.config import load_physics


def test_full_at_boot_half_at_half_endurance_and_empty_after() -> None:
    cfg = BatteryConfig()
    assert battery_at(cfg, 0.0) == BatteryReading(100, pytest.approx(16.8))
    assert battery_at(cfg, 900.0) == BatteryReading(50, pytest.approx(15.8))
    assert battery_at(cfg, 1800.0) == BatteryReading(0, pytest.approx(14.8))
    assert battery_at(cfg, 5000.0) == BatteryReading(0, pytest.approx(14.8))  # stays empty


def test_the_voltage_follows_the_unrounded_charge() -> None:
    cfg = BatteryConfig(endurance_s=100.0, empty_voltage_v=10.0, voltage_span_v=1.0)
    reading = battery_at(cfg, 0.4)  # 99.6 %: reported as 100 %
    assert reading.remaining_pct == 100
    assert reading.voltage_v == pytest.approx(10.996)


def test_a_mission_sets_it_and_bad_values_are_named() -> None:
    mission = loads("[battery]\nendurance_s = 600.0\n", "m.toml")
    assert load_physics(mission).battery == BatteryConfig(endurance_s=600.0)
    assert load_physics(None).battery == BatteryConfig()
    with pytest.raises(MissionFileError, match="endurance_s"):
        load_physics(loads("[battery]\nendurance_s = 0.0\n", "m.toml"))
