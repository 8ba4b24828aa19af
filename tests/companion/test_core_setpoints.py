"""The companion core's setpoint rules, through real pymavlink frames.

* Before the flight core runs, the thrust is idle: 0 on the ground, the hover thrust in the air
  (so that a vehicle already flying is not dropped while the companion gets ready).
* In flight the core's thrust in newtons is normalised by the autopilot's own hover thrust:
  thrust = T / (m g) * MPC_THR_HOVER (the configured ``hover_thrust`` until the autopilot answers).
* A sample the flight core refuses leaves the last setpoint in force, said once in the core's log.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion.core import CompanionConfig, CompanionCore
from companion.sequencer import Stage

pytestmark = pytest.mark.timeout(60)

PX4_LOITER = (4 << 16) | (3 << 24)
PX4_OFFBOARD = 6 << 16
ARMED = 157  # CUSTOM_MODE_ENABLED | SAFETY_ARMED | ... as PX4 reports it armed
DISARMED = 29


def wire(msg, sysid=1, compid=1):
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(mav)))


def heartbeat(base_mode=DISARMED, custom_mode=PX4_LOITER):
    return wire(mavlink.MAVLink_heartbeat_message(2, 12, base_mode, custom_mode, 3, 3))


def attitude(t_ms: int, roll=0.0, pitch=0.0):
    return wire(mavlink.MAVLink_attitude_message(t_ms, roll, pitch, 0.0, 0.0, 0.0, 0.0))


def landed_state(state: int):
    return wire(mavlink.MAVLink_extended_sys_state_message(0, state))


def hover_param(value: float):
    return wire(
        mavlink.MAVLink_param_value_message(b"MPC_THR_HOVER", value, mavlink.MAV_PARAM_TYPE_REAL32, 1, 0)
    )


def setpoint(out):
    (sp,) = [m for m in out if m.get_type() == "SET_ATTITUDE_TARGET"]
    return sp


def answer_commands(core, out, t_ms):
    """Acknowledge every command the core sent, as the autopilot would (ACCEPTED)."""
    for m in out:
        if m.get_type() == "COMMAND_LONG":
            ack = mavlink.MAVLink_command_ack_message(m.command, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 1, 191)
            core.handle(wire(ack))


def flying_core(hover: float | None, cfg: CompanionConfig | None = None, t_ms: int = 10):
    """A core that met an autopilot already armed in OFFBOARD: its flight core runs."""
    core = CompanionCore(cfg or CompanionConfig())
    core.handle(heartbeat(ARMED, PX4_OFFBOARD))
    core.handle(landed_state(mavlink.MAV_LANDED_STATE_IN_AIR))
    if hover is not None:
        core.handle(hover_param(hover))
    for _ in range(300):
        out = core.handle(attitude(t_ms))
        answer_commands(core, out, t_ms)
        t_ms += 10
        if core.seq.stage is Stage.FLIGHT and core.flight_output is not None:
            return core, t_ms
    raise AssertionError(f"the core never started flying (stage {core.seq.stage})")


def test_idle_thrust_is_zero_on_the_ground_and_the_hover_thrust_in_the_air():
    cfg = CompanionConfig()
    core = CompanionCore(cfg)
    core.handle(heartbeat())
    core.handle(landed_state(mavlink.MAV_LANDED_STATE_ON_GROUND))
    sp = setpoint(core.handle(attitude(10)))
    assert sp.thrust == 0.0 and (sp.body_roll_rate, sp.body_pitch_rate, sp.body_yaw_rate) == (0.0, 0.0, 0.0)
    core.handle(landed_state(mavlink.MAV_LANDED_STATE_IN_AIR))
    assert setpoint(core.handle(attitude(20))).thrust == pytest.approx(cfg.table.hover_thrust)
    core.handle(hover_param(0.42))  # the autopilot's MPC_THR_HOVER replaces the configured fallback
    assert setpoint(core.handle(attitude(30))).thrust == pytest.approx(0.42)


@pytest.mark.parametrize("hover", [0.42, 0.61, None])
def test_flight_thrust_is_normalised_by_the_autopilots_hover_thrust(hover):
    cfg = CompanionConfig()
    steps = []
    core, t_ms = flying_core(hover, cfg)
    core.on_step = lambda t, out: steps.append(out)
    air = cfg.flight.airframe
    hover_used = hover if hover is not None else cfg.table.hover_thrust
    for _ in range(20):
        sp = setpoint(core.handle(attitude(t_ms)))
        t_ms += 10
        expected = min(1.0, max(0.0, steps[-1].thrust_n / (air.mass_kg * air.gravity_m_s2) * hover_used))
        assert sp.thrust == pytest.approx(expected, rel=1e-6)
        assert (sp.body_roll_rate, sp.body_pitch_rate, sp.body_yaw_rate) == pytest.approx(
            steps[-1].rate_frd_rad_s, abs=1e-6
        )
    assert 0.0 < sp.thrust < 1.0


def test_a_refused_sample_keeps_the_last_setpoint_and_is_said_once():
    core, t_ms = flying_core(0.5)
    last = setpoint(core.handle(attitude(t_ms)))
    t_ms += 10
    # a vehicle state the flight core cannot use: the inputs drop a NaN ATTITUDE from the wire (it
    # only ticks), so the bad value is put into the input state itself, as an upstream fault would
    core.inputs = replace(core.inputs, euler_rad=(math.nan, 0.0, 0.0))
    for _ in range(3):
        out = core.handle(attitude(t_ms, roll=math.nan))
        t_ms += 10
        sp = setpoint(out)
        assert sp.thrust == pytest.approx(last.thrust, abs=1e-7)
        assert (sp.body_roll_rate, sp.body_pitch_rate, sp.body_yaw_rate) == pytest.approx(
            (last.body_roll_rate, last.body_pitch_rate, last.body_yaw_rate), abs=1e-7
        )
    assert core.rejected_samples == 3
    said = [line for line in core.transitions if "refused by the flight core" in line]
    assert len(said) == 1 and "euler_rad" in said[0]
