"""Every flight-core config refuses a bad value with its key named (one table for all of them).

The checks live in each config's ``__post_init__`` (most through missionfile.checks); a mission
file's value reaches them through ``missionfile.bind``, which adds the file and the table.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from companion.baseline import BaselineConfig
from companion.guards import GuardConfig
from companion.guidance import GuidanceConfig
from companion.homing import HomingConfig
from companion.innerloop import InnerLoopConfig
from companion.intercept import InterceptConfig
from companion.observer import ObserverConfig
from companion.supervisor import SupervisorConfig

CASES = [
    (BaselineConfig, {"tilt_max_deg": 0.0}, "tilt_max_deg"),
    (BaselineConfig, {"vel_p_xy_1_s": -1.0}, "vel_p_xy_1_s"),
    (GuardConfig, {"tilt_max_deg": 0.0}, r"tilt_max_deg must be in \(0, 180\) \(got 0.0\)"),
    (GuardConfig, {"tracking_hold_s": -1.0}, r"tracking_hold_s must be >= 0 \(got -1.0\)"),
    (GuardConfig, {"descent_hold_s": math.inf}, "descent_hold_s must be >= 0"),
    (GuardConfig, {"tracking_error_max_m": 0.0}, r"tracking_error_max_m must be > 0 \(got 0.0\)"),
    (GuidanceConfig, {"sphere_radius_m": 0.0}, "sphere_radius_m"),
    (GuidanceConfig, {"docking_range_m": 1.5}, "docking_range_m"),
    (GuidanceConfig, {"docking_range_m": -0.6}, "docking_range_m"),
    (GuidanceConfig, {"max_homing_inclination_deg": 95.0}, "max_homing_inclination_deg"),
    (GuidanceConfig, {"v_l_m_s": -1.0}, "v_l_m_s"),
    (HomingConfig, {"k1_1_s": 0.0}, "k1_1_s"),
    (HomingConfig, {"kappa2_s": -0.1}, "kappa2_s"),
    (HomingConfig, {"k_mu_1_s": (4.0, 0.0, 4.0)}, r"k_mu_1_s\[1\]"),
    (HomingConfig, {"tilt_max_deg": 90.0}, "tilt_max_deg"),
    (HomingConfig, {"thrust_min_g": 2.0}, "thrust_min_g"),
    (HomingConfig, {"gamma": -1.0}, "gamma"),
    (InnerLoopConfig, {"rate_lag_s": -0.1}, "rate_lag_s"),
    (InnerLoopConfig, {"link_latency_s": math.nan}, "link_latency_s"),
    (InterceptConfig, {"thrust_to_weight": 1.0}, "thrust_to_weight"),
    (InterceptConfig, {"tilt_max_deg": 90.0}, r"tilt_max_deg must be in \(0, 90\) \(got 90.0\)"),
    (InterceptConfig, {"cruise_fraction": 1.5}, r"cruise_fraction must be in \(0, 1\] \(got 1.5\)"),
    (InterceptConfig, {"drag_linear_n_per_m_s": 0.0, "drag_quadratic_n_per_m2_s2": 0.0}, "drag"),
    (InterceptConfig, {"drag_linear_n_per_m_s": -0.1}, "drag_linear_n_per_m_s must be >= 0"),
    (InterceptConfig, {"slew_accel_m_s2": 0.0}, "slew_accel_m_s2 must be > 0"),
    (InterceptConfig, {"accel_horizon_s": math.nan}, "accel_horizon_s must be >= 0"),
    (ObserverConfig, {"k_p_1_s": 0.0}, "k_p_1_s"),
    (ObserverConfig, {"k_p_1_s": 1.0, "k_v_1_s2": 1.0, "k_a_1_s3": 2.0}, "unstable"),
    (ObserverConfig, {"max_latency_s": 2.0}, "max_latency_s"),
    (ObserverConfig, {"platform_velocity_tau_s": -1.0}, "platform_velocity_tau_s"),
    (SupervisorConfig, {"vision_frames_to_acquire": 0}, "vision_frames_to_acquire"),
    (SupervisorConfig, {"touchdown_ramp_s": 0.0}, "touchdown_ramp_s"),
    (SupervisorConfig, {"descent_entry_error_m": 0.6, "descent_abort_error_m": 0.5}, "descent_entry_error_m"),
    (SupervisorConfig, {"max_reacquire_retries": -1}, "max_reacquire_retries"),
    (SupervisorConfig, {"contact_margin_m": -0.1}, "contact_margin_m"),
    (SupervisorConfig, {"landing_budget_s": 0.0}, "landing_budget_s"),
    (SupervisorConfig, {"steady_view_s": -1.0}, "steady_view_s"),
]


@pytest.mark.parametrize(("cls", "kwargs", "message"), CASES, ids=lambda x: getattr(x, "__name__", None))
def test_a_bad_value_is_refused_naming_its_key(cls, kwargs, message):
    with pytest.raises(ValueError, match=message):
        cls(**kwargs)
    with pytest.raises(ValueError, match=message):  # replace() runs the same checks
        replace(cls(), **kwargs)


@pytest.mark.parametrize("cls", sorted({c for c, _, _ in CASES}, key=lambda c: c.__name__))
def test_the_defaults_pass_their_own_checks(cls):
    assert cls() == cls()
