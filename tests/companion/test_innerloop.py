"""The gain rule (G1)-(G5): outer-loop gains from the autopilot's inner-loop bandwidth (docs/GAINS.md)."""

import math

import pytest

from companion.baseline import BaselineConfig
from companion.entry import EntryConfig, envelope
from companion.homing import HomingConfig
from companion.innerloop import (
    C_ATT,
    InnerLoopConfig,
    latency_from_round_trips,
    loop_lags,
    scheduled_baseline,
    scheduled_homing,
)

PX4 = InnerLoopConfig()  # PX4 1.16 SIH's measured rate response


def test_the_attitude_loop_keeps_58_degrees_of_phase_margin_against_the_equivalent_lag():
    h = scheduled_homing(HomingConfig(), PX4, 0.0)
    lag = PX4.rate_delay_s + PX4.rate_lag_s + HomingConfig().kappa2_s + 0.005
    assert h.k3_1_s == pytest.approx(C_ATT / lag)
    margin_deg = 90.0 - math.degrees(h.k3_1_s * lag)
    assert margin_deg == pytest.approx(58.5, abs=0.1)


def test_each_loop_sits_below_the_one_it_drives():
    h = scheduled_homing(HomingConfig(), PX4, 0.0)
    assert h.k_mu_1_s[0] == pytest.approx(h.k3_1_s / 2) and h.k1_1_s == pytest.approx(h.k_mu_1_s[0] / 3)


def test_link_latency_counts_twice_and_lowers_every_gain():
    h0 = scheduled_homing(HomingConfig(), PX4, 0.0)
    h50 = scheduled_homing(HomingConfig(), PX4, 0.05)
    lags0, lags50 = loop_lags(PX4, 0.0, 0.02, 0.02), loop_lags(PX4, 0.05, 0.02, 0.02)
    assert lags50.roll_pitch_s - lags0.roll_pitch_s == pytest.approx(0.1)
    assert h50.k3_1_s == pytest.approx(2.52, abs=0.01) and h0.k3_1_s == pytest.approx(4.66, abs=0.01)
    assert h50.k_mu_1_s[2] < h0.k_mu_1_s[2] and h50.k4_1_s < h0.k4_1_s and h50.k1_1_s < h0.k1_1_s


def test_a_fast_inner_loop_keeps_the_configured_gains_and_the_rule_never_raises_them():
    fast = InnerLoopConfig(
        rate_delay_s=0.0, rate_lag_s=0.01, yaw_delay_s=0.0, yaw_lag_s=0.02, thrust_lag_s=0.01
    )
    cfg = HomingConfig()
    h = scheduled_homing(cfg, fast, 0.0)
    assert (h.k3_1_s, h.k_mu_1_s, h.k1_1_s, h.k4_1_s) == (cfg.k3_1_s, cfg.k_mu_1_s, cfg.k1_1_s, cfg.k4_1_s)
    assert scheduled_homing(cfg, InnerLoopConfig(schedule=False), 0.1) == cfg


def test_the_baseline_cascade_follows_the_same_rule():
    b = scheduled_baseline(BaselineConfig(), PX4, 0.05)
    lag = PX4.rate_delay_s + PX4.rate_lag_s + 0.1 + 0.005
    assert b.att_p_rp_1_s == pytest.approx(C_ATT / lag) and b.vel_p_xy_1_s == pytest.approx(
        b.att_p_rp_1_s / 2
    )


def test_latency_is_half_the_median_round_trip_less_half_a_tick():
    assert latency_from_round_trips((), 0.01) is None
    assert latency_from_round_trips((0.01, 0.01, 0.02), 0.01) == pytest.approx(0.0025)
    assert latency_from_round_trips((0.11, 0.11, 0.5, 0.10), 0.01) == pytest.approx(0.0525)


def test_the_entry_envelope_opens_from_the_start_tilt_to_the_full_one():
    cfg = EntryConfig(ramp_s=3.0, tilt_start_deg=10.0)
    e0 = envelope(cfg, 35.0, 0.0)
    assert math.degrees(math.atan(e0 * math.tan(math.radians(35.0)))) == pytest.approx(10.0)
    assert envelope(cfg, 35.0, 1.5) == pytest.approx(e0 + (1 - e0) / 2)
    assert envelope(cfg, 35.0, 3.0) == 1.0 and envelope(cfg, 35.0, 99.0) == 1.0
    assert envelope(EntryConfig(ramp_s=0.0), 35.0, 0.0) == 1.0


def test_schedule_gains_leads_the_contact_test_by_the_round_trip():
    """schedule_gains sets the supervisor's contact lead to twice the one-way latency (the height is
    one latency old, the thrust cut one more in flight); configured latency wins over the measured."""
    from companion.flight import FlightConfig, schedule_gains

    assert schedule_gains(FlightConfig(), 0.05).supervisor.contact_lead_s == pytest.approx(0.10)
    assert schedule_gains(FlightConfig(), None).supervisor.contact_lead_s == 0.0
    fixed = FlightConfig(inner_loop=InnerLoopConfig(link_latency_s=0.1))
    assert schedule_gains(fixed, 0.02).supervisor.contact_lead_s == pytest.approx(0.2)
    off = FlightConfig(inner_loop=InnerLoopConfig(schedule=False))
    assert schedule_gains(off, 0.05).supervisor.contact_lead_s == 0.0
