"""The battery (pure): a pack that drains linearly in sim time, as PX4 SITL's simulated one.

Nothing in the SITL draws on it: the flight is the same at any charge.  It exists because
ground stations and MAVSDK read SYS_STATUS and BATTERY_STATUS (sitl/telemetry.py) and expect a
battery that is neither missing nor empty.  From full at boot the charge falls by the same
amount per second of sim time, armed or not, and stays at 0 from ``endurance_s`` on; the pack
voltage follows the charge linearly from ``empty_voltage_v`` to ``empty_voltage_v +
voltage_span_v`` (the defaults are a 4S LiPo: 3.7 V per cell empty, 4.2 V full).

``[battery]`` in a mission file sets :class:`BatteryConfig`; the defaults need none.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class BatteryConfig:
    """``[battery]``: how the simulated pack drains and what voltage it shows."""

    #: Sim time from full (100 %) to empty (0 %), s.
    endurance_s: float = 1800.0
    #: Pack voltage at 0 % charge, V.
    empty_voltage_v: float = 14.8
    #: Pack voltage at 100 % minus that at 0 %, V (16.8 V full with the defaults).
    voltage_span_v: float = 2.0

    def __post_init__(self) -> None:
        if not self.endurance_s > 0.0:
            raise ValueError(f"endurance_s = {self.endurance_s}: must be > 0 s")
        if not self.empty_voltage_v >= 0.0 or not self.voltage_span_v >= 0.0:
            raise ValueError(
                f"empty_voltage_v = {self.empty_voltage_v}, voltage_span_v = {self.voltage_span_v}: "
                "must both be >= 0 V"
            )


@dataclass(frozen=True, slots=True)
class BatteryReading:
    """What the battery reports: remaining charge (whole percent, as MAVLink) and voltage."""

    remaining_pct: int
    voltage_v: float


def battery_at(cfg: BatteryConfig, t_s: float) -> BatteryReading:
    """The battery at sim time ``t_s`` (s since boot); the voltage follows the unrounded charge."""
    charge_pct = max(0.0, 100.0 - 100.0 * t_s / cfg.endurance_s)
    return BatteryReading(round(charge_pct), cfg.empty_voltage_v + cfg.voltage_span_v * charge_pct / 100.0)
