"""sitl.ratecontrol: both rate laws in closed loop with the real dynamics, mixer and noisy gyro.

Documented performance (sitl/ratecontrol.py): a 1 rad/s step settles to 5 % within 0.1 s on
roll/pitch and 0.15 s on yaw; the constant 0.2 N m disturbance is rejected by integral action.
"""

import enum
import math

import numpy as np
import pytest

from sitl.config import SensorConfig, VehicleConfig, WorldConfig
from sitl.dynamics import VehicleState, Wrench, dynamics_params, step
from sitl.mixer import mix
from sitl.ratecontrol import (
    Paper46Config,
    PidRateConfig,
    RateControlState,
    RateLaw,
    make_rate_controller,
)
from sitl.sensors import gyro

pytestmark = pytest.mark.timeout(60)

PARAMS = dynamics_params(VehicleConfig(), WorldConfig())
DT = 0.001
HOVER = PARAMS.weight_n / 4.0
LEAD_S = 0.1  # hover with a zero setpoint before the step


def fly(law, sp, seconds, disturbance=(0.0, 0.0, 0.0), ctl_every=1, pid=None, paper46=None, seed=0):
    """Hover at weight thrust; setpoint 0 for LEAD_S, then ``sp``.  Returns (t, rates) after the step."""
    ctl = make_rate_controller(law, PARAMS.inertia_kg_m2, pid, paper46)
    st = ctl.initial_state()
    s = VehicleState((0.0, 0.0, -10.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (HOVER,) * 4)
    rng = np.random.default_rng(seed)
    sensors = SensorConfig()
    wrench = Wrench(torque_frd_n_m=disturbance)
    deficit, rotors = (0.0, 0.0, 0.0), (HOVER,) * 4
    n = round((seconds + LEAD_S) / DT)
    rates = np.empty((n, 3))
    for k in range(n):
        if k % ctl_every == 0:
            target = sp if k * DT >= LEAD_S else (0.0, 0.0, 0.0)
            st, torque = ctl.update(st, target, gyro(s.rate_frd_rad_s, rng, sensors), DT * ctl_every, deficit)
            m = mix(PARAMS.weight_n, torque, PARAMS)
            deficit, rotors = m.torque_deficit_frd_n_m, m.rotor_thrust_n
        s = step(s, rotors, wrench, PARAMS, DT)
        rates[k] = s.rate_frd_rad_s
    t = (np.arange(n) + 1) * DT - LEAD_S
    keep = t > 0.0
    return t[keep], rates[keep], st


def settling_time(t, y, target, band):
    outside = np.nonzero(np.abs(y - target) > band)[0]
    return 0.0 if len(outside) == 0 else float(t[outside[-1]])


@pytest.mark.parametrize(("axis", "limit_s"), [(0, 0.1), (1, 0.1), (2, 0.15)])
@pytest.mark.parametrize("ctl_every", [1, 2])  # 1 kHz and 500 Hz
def test_pid_tracks_a_step_within_the_documented_settling_time(axis, limit_s, ctl_every):
    sp = [0.0, 0.0, 0.0]
    sp[axis] = 1.0
    t, w, _ = fly("pid", tuple(sp), 0.6, ctl_every=ctl_every)
    assert settling_time(t, w[:, axis], 1.0, 0.05) < limit_s
    assert w[:, axis].max() < 1.06  # well damped: small overshoot
    others = [i for i in range(3) if i != axis]
    assert np.abs(w[:, others]).max() < 0.05


def test_pid_rejects_the_constant_disturbance_by_integral_action():
    t, w, st = fly("pid", (0.0, 0.0, 0.0), 3.0, disturbance=(0.2, 0.2, 0.2))
    tail = w[t > 2.0]
    assert np.abs(tail.mean(axis=0)).max() < 0.01
    j = np.array(PARAMS.inertia_kg_m2)
    integral_torque = j * np.array(PidRateConfig().ki_s2) * np.array(st.integral_rad)
    np.testing.assert_allclose(integral_torque, -0.2 * np.ones(3), atol=0.01)  # it carries the load
    # without integral action the same disturbance leaves the P-loop offset tau / (J kp)
    no_i = PidRateConfig(ki_s2=(0.0, 0.0, 0.0))
    t, w, _ = fly("pid", (0.0, 0.0, 0.0), 1.0, disturbance=(0.2, 0.0, 0.0), pid=no_i)
    offset = 0.2 / (PARAMS.inertia_kg_m2[0] * no_i.kp_s[0])
    assert w[t > 0.7, 0].mean() == pytest.approx(offset, rel=0.05)


def test_integrator_freezes_while_the_mixer_saturates_and_is_clamped():
    ctl = make_rate_controller(RateLaw.PID, PARAMS.inertia_kg_m2)
    st = RateControlState(sp_filt_rad_s=(1.0, 0.0, 0.0))
    for _ in range(500):  # the mixer reports it could not deliver more positive roll torque
        st, _ = ctl.update(st, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), DT, torque_deficit_frd_n_m=(0.3, 0.0, 0.0))
    assert st.integral_rad[0] == 0.0
    for _ in range(5000):  # free to integrate: it stops at the clamp
        st, _ = ctl.update(st, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), DT)
    limit = ctl.pid.integrator_limit_n_m[0] / (PARAMS.inertia_kg_m2[0] * ctl.pid.ki_s2[0])
    assert st.integral_rad[0] == pytest.approx(limit)


def test_paper46_tracks_a_step_and_leaves_the_analytic_offset_under_a_constant_disturbance():
    t, w, _ = fly("paper46", (1.0, 0.0, 0.0), 0.5)
    assert settling_time(t, w[:, 0], 1.0, 0.05) < 0.15
    t, w, st = fly("paper46", (0.0, 0.0, 0.0), 2.0, disturbance=(0.2, 0.0, 0.0))
    k5 = Paper46Config().k5_per_inertia_s[0] * PARAMS.inertia_kg_m2[0]
    # (47) at rest: k5 w_e + tau_hat tanh(tau_hat w_e / delta1) = tau_w, with tau_hat <= tau_bar = 1
    offset = w[t > 1.5, 0].mean()
    assert offset == pytest.approx(0.2 / k5, rel=0.03)
    assert 0.0 < st.tau_hat_n_m <= 1.0


def test_paper46_tau_hat_grows_at_delta2_norm_and_stays_projected():
    cfg = Paper46Config(delta2=2.0, tau_bar_n_m=0.5)
    ctl = make_rate_controller("paper46", PARAMS.inertia_kg_m2, paper46=cfg)
    st, _ = ctl.update(ctl.initial_state(), (0.0, 0.0, 0.0), (0.3, 0.4, 0.0), DT)
    assert st.tau_hat_n_m == pytest.approx(2.0 * 0.5 * DT)
    for _ in range(2000):
        st, _ = ctl.update(st, (0.0, 0.0, 0.0), (0.3, 0.4, 0.0), DT)
    assert 0.95 * 0.5 <= st.tau_hat_n_m <= 0.5


def test_paper46_passes_the_h_gamma_term_along():
    ctl = make_rate_controller("paper46", PARAMS.inertia_kg_m2)
    _, a = ctl.update(ctl.initial_state(), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), DT)
    _, b = ctl.update(ctl.initial_state(), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), DT, h_gamma_frd=(0.1, -0.2, 0.3))
    assert np.subtract(a, b) == pytest.approx((0.1, -0.2, 0.3))


def test_selection_by_name_or_any_enum_with_that_value():
    class Kind(enum.Enum):
        PAPER46 = "paper46"

    assert make_rate_controller(Kind.PAPER46, PARAMS.inertia_kg_m2).law is RateLaw.PAPER46
    assert make_rate_controller("pid", PARAMS.inertia_kg_m2).law is RateLaw.PID
    with pytest.raises(ValueError, match="rate_controller must be one of"):
        make_rate_controller("lqr", PARAMS.inertia_kg_m2)


def test_bad_inputs_are_refused():
    ctl = make_rate_controller("pid", PARAMS.inertia_kg_m2)
    with pytest.raises(ValueError, match="not finite"):
        ctl.update(ctl.initial_state(), (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), DT)
    with pytest.raises(ValueError, match="dt_s must be > 0"):
        ctl.update(ctl.initial_state(), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="kp_s"):
        PidRateConfig(kp_s=(0.0, 1.0, 1.0))
