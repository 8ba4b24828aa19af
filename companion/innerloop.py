"""Outer-loop gains from the autopilot's inner-loop bandwidth (docs/GAINS.md).

The companion closes its attitude loop (33)/(37) and its translational loop (23)/(27) around the
autopilot's body-rate loop, which it cannot tune. What that loop does to a rate setpoint is
measured as a first-order lag with dead time (FOPDT): PX4 1.16 on its SIH quadrotor answers a
roll or pitch rate step after about 45 ms with a 48 ms time constant, yaw after 128 ms with 308 ms
(docs/GAINS.md, from the recorded doublets); the bundled SITL's PID loop answers in about 40 ms on
every axis. A MAVLink link adds its one-way latency twice: once for the attitude sample to reach
the companion and once for the setpoint to reach the autopilot.

The rule (docs/GAINS.md, "Gain rule"): the equivalent lag of the attitude loop is

    T_rp = rate_delay + rate_lag + 2 latency + kappa2 + 1 / (2 f_control)            (G1)

(the DSC filter (35) and half a control period are lags of our own). An integrator loop
k / s e^{-s T} crosses over at k with phase margin 90 deg - k T; k T = 0.55 rad (31.5 deg) leaves
58 deg of margin, hence

    k3 = min(k3_configured, c_att / T_rp),        c_att = 0.55                          (G2)
    k4 = min(k4_configured, c_att / T_yaw),       T_yaw likewise with the yaw figures and kappa4
    K_mu,xy = min(K_mu,xy configured, k3 / 2)     (velocity loop a factor 2 below attitude)  (G3)
    K_mu,z  = min(K_mu,z configured, c_z / T_z),  T_z = thrust_lag + 2 latency, c_z = 0.35  (G4)
    k1 = min(k1_configured, K_mu,xy / 3)          (position loop a factor 3 below velocity) (G5)

With the defaults (PX4's measured loop, no latency): k3 = 4.5, K_mu = (2.2, 2.2, 4), k1 = 0.74;
with 50 ms one-way latency: k3 = 2.5, K_mu = (1.2, 1.2, 2.2), k1 = 0.41. The PX4-style baseline's
attitude P (MC_ROLL_P's role) and velocity P follow (G2)/(G3) the same way.

The link latency is taken from the mission when given, else measured by the sequencer from the
COMMAND_ACK round trips in autopilot time (``latency_from_round_trips``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from companion.baseline import BaselineConfig
from companion.disturbance import RateModel
from companion.homing import HomingConfig

C_ATT = 0.55  # rad: k T at crossover, (G2)
C_Z = 0.35  # rad: (G4), the vertical loop acts through thrust alone


@dataclass(frozen=True, slots=True)
class InnerLoopConfig:
    """``[companion.inner_loop]``: the autopilot's rate loop as FOPDT figures, and the link.

    Defaults: PX4 1.16's measured response (docs/GAINS.md). ``link_latency_s`` < 0 means
    "measure it" (from the COMMAND_ACK round trips); ``schedule = false`` keeps the configured
    gains untouched."""

    rate_delay_s: float = 0.045
    rate_lag_s: float = 0.048
    yaw_delay_s: float = 0.128
    yaw_lag_s: float = 0.308
    thrust_lag_s: float = 0.06  # thrust -> vertical acceleration (SIH motor lag + PX4 pipeline)
    link_latency_s: float = -1.0  # one-way; < 0: measured from the command round trips
    control_rate_hz: float = 100.0
    schedule: bool = True

    def __post_init__(self) -> None:
        for name in ("rate_delay_s", "rate_lag_s", "yaw_delay_s", "yaw_lag_s", "thrust_lag_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 2.0):
                raise ValueError(f"{name} must be in [0, 2] s (got {v})")
        if not (math.isfinite(self.link_latency_s) and self.link_latency_s <= 2.0):
            raise ValueError(
                f"link_latency_s must be <= 2 s, or < 0 to measure it (got {self.link_latency_s})"
            )
        if not self.control_rate_hz > 0.0:
            raise ValueError(f"control_rate_hz must be > 0 (got {self.control_rate_hz})")


@dataclass(frozen=True, slots=True)
class LoopLags:
    """The equivalent lags of (G1) for one configuration (s)."""

    roll_pitch_s: float
    yaw_s: float
    vertical_s: float


def loop_lags(loop: InnerLoopConfig, latency_s: float, kappa2_s: float, kappa4_s: float) -> LoopLags:
    """(G1) for roll/pitch, yaw and the vertical axis."""
    lat2 = 2.0 * max(latency_s, 0.0)
    half = 0.5 / loop.control_rate_hz
    return LoopLags(
        roll_pitch_s=loop.rate_delay_s + loop.rate_lag_s + lat2 + kappa2_s + half,
        yaw_s=loop.yaw_delay_s + loop.yaw_lag_s + lat2 + kappa4_s + half,
        vertical_s=loop.thrust_lag_s + lat2 + half,
    )


def scheduled_homing(cfg: HomingConfig, loop: InnerLoopConfig, latency_s: float) -> HomingConfig:
    """(G2)-(G5) applied to the homing controller's gains (never above the configured ones)."""
    if not loop.schedule:
        return cfg
    lags = loop_lags(loop, latency_s, cfg.kappa2_s, cfg.kappa4_s)
    k3 = min(cfg.k3_1_s, C_ATT / lags.roll_pitch_s)
    k4 = min(cfg.k4_1_s, C_ATT / lags.yaw_s)
    kx, ky, kz = cfg.k_mu_1_s
    kxy = k3 / 2.0
    k_mu = (min(kx, kxy), min(ky, kxy), min(kz, C_Z / lags.vertical_s))
    k1 = min(cfg.k1_1_s, min(k_mu[0], k_mu[1]) / 3.0)
    return replace(cfg, k3_1_s=k3, k4_1_s=k4, k_mu_1_s=k_mu, k1_1_s=k1)


def scheduled_baseline(cfg: BaselineConfig, loop: InnerLoopConfig, latency_s: float) -> BaselineConfig:
    """(G2)/(G3) for the cascade: attitude P and velocity P (position P stays a factor below)."""
    if not loop.schedule:
        return cfg
    lags = loop_lags(loop, latency_s, 0.0, 0.0)
    k_att = min(cfg.att_p_rp_1_s, C_ATT / lags.roll_pitch_s)
    k_yaw = min(cfg.att_p_yaw_1_s, C_ATT / lags.yaw_s)
    k_vel = min(cfg.vel_p_xy_1_s, k_att / 2.0)
    k_pos = min(cfg.pos_p_xy_1_s, k_vel / 1.5)
    k_vz = min(cfg.vel_p_z_1_s, C_Z / lags.vertical_s)
    return replace(
        cfg, att_p_rp_1_s=k_att, att_p_yaw_1_s=k_yaw, vel_p_xy_1_s=k_vel, pos_p_xy_1_s=k_pos, vel_p_z_1_s=k_vz
    )


def rate_model(loop: InnerLoopConfig, latency_s: float) -> RateModel:
    """(G11) of companion/disturbance.py: the roll/pitch rate loop's dead time plus the link's round
    trip, and its lag (whether or not the gains are scheduled)."""
    return RateModel(delay_s=loop.rate_delay_s + 2.0 * max(latency_s, 0.0), lag_s=loop.rate_lag_s)


def latency_from_round_trips(round_trips_s: tuple[float, ...], tick_s: float) -> float | None:
    """One-way link latency from COMMAND_LONG -> COMMAND_ACK round trips in autopilot time.

    The autopilot answers a command within the tick it arrives in, and we see the answer at the
    next sample: round trip = 2 latency + up to one tick. The median of the round trips, minus
    half a tick, halved; None without any."""
    if not round_trips_s:
        return None
    xs = sorted(round_trips_s)
    n = len(xs)
    med = xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])
    return max(0.0, 0.5 * (med - 0.5 * tick_s))
