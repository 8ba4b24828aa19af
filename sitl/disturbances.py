"""The paper's disturbances f_D (force, N) and tau_w (torque, N m) as pure functions of time.

Section IV (docs/PAPER-MAP.md, section 2):

- constant:   f_D = [0.1, 0.1, 0.1] N,  tau_w = [0.2, 0.2, 0.2] N m
- sinusoidal (Fig. 9):  f_D = 0.1 sin(pi t) [1, 1, 1] N,
  tau_w = [0.1 sin(pi t), 0.1 sin(pi t) + 0.1 sin(pi t / 15), 0.1 sin(pi t)] N m

Both act in {B} as eq. (12) uses them (docs/PAPER-MAP.md D13); ``force_frame = "ned"`` puts f_D in
{I} instead.  Amplitudes and frequencies of the sinusoidal case come from the config.
"""

from __future__ import annotations

import math

from sitl.config import DisturbanceConfig, DisturbanceKind, ForceFrame
from sitl.dynamics import ZERO_WRENCH, Vec3, Wrench


def disturbance_at(cfg: DisturbanceConfig, t_s: float) -> Wrench:
    """f_D and tau_w of eq. (12) / (11) at sim time ``t_s``."""
    if cfg.kind is DisturbanceKind.OFF:
        return ZERO_WRENCH
    if cfg.kind is DisturbanceKind.CONSTANT:
        force: Vec3 = cfg.force_frd_n
        torque: Vec3 = cfg.torque_frd_n_m
    else:
        fast = math.sin(cfg.sin_omega_rad_s * t_s)
        slow = math.sin(cfg.sin_slow_omega_rad_s * t_s)
        af = cfg.sin_force_amplitude_n * fast
        at = cfg.sin_torque_amplitude_n_m
        force = (af, af, af)
        torque = (at * fast, at * fast + at * slow, at * fast)
    if cfg.force_frame is ForceFrame.NED:
        return Wrench(force_frd_n=(0.0, 0.0, 0.0), torque_frd_n_m=torque, force_ned_n=force)
    return Wrench(force_frd_n=force, torque_frd_n_m=torque)
