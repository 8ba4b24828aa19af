"""Parameter store: PX4 wire encoding, sets, refusals, and the SITL's own table."""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl.autopilot_config import AutopilotConfig
from sitl.config import PhysicsConfig, VehicleConfig
from sitl.params import (
    ParamSpec,
    ParamType,
    SetOutcome,
    decode_wire,
    encode_wire,
    make_store,
    param_id_text,
    param_value_message,
    set_param,
    sitl_param_specs,
)


def store():
    return make_store(sitl_param_specs(AutopilotConfig(), PhysicsConfig()))


def test_defaults_come_from_the_mission_tables() -> None:
    s = store()
    assert s["COM_OF_LOSS_T"] == 1.0
    assert s["COM_OBL_RC_ACT"] == 0
    assert s["MIS_TAKEOFF_ALT"] == 2.5
    assert s["MPC_THR_HOVER"] == pytest.approx(0.5)  # 1 / thrust_to_weight
    assert s["SIH_T_MAX"] == pytest.approx(2.0 * 1.1 * 9.8 / 4.0)
    custom = make_store(
        sitl_param_specs(
            AutopilotConfig(MPC_THR_HOVER=0.42), PhysicsConfig(vehicle=VehicleConfig(thrust_to_weight=3.0))
        )
    )
    assert custom["MPC_THR_HOVER"] == pytest.approx(0.42)


def test_int_params_travel_bytewise_like_px4() -> None:
    spec = ParamSpec("COM_OBL_RC_ACT", ParamType.INT32, 0, 0, 7, allowed=(0, 4, 5))
    wire = encode_wire(spec, 5)
    assert struct.pack("<f", wire) == struct.pack("<i", 5)
    assert decode_wire(spec, wire, mavlink.MAV_PARAM_TYPE_INT32) == 5
    # a client using C-cast encoding sends 5.0 as REAL32: taken as the number
    assert decode_wire(spec, 5.0, mavlink.MAV_PARAM_TYPE_REAL32) == 5


def test_param_value_message_round_trips_through_pymavlink() -> None:
    s = store()
    i = s.index_of("COM_OF_LOSS_T")
    msg = param_value_message(s, i)
    mav = mavlink.MAVLink(None, 1, 1)
    decoded = mavlink.MAVLink(None).decode(bytearray(msg.pack(mav)))
    assert decoded.param_id == "COM_OF_LOSS_T"
    assert decoded.param_value == pytest.approx(1.0)
    assert decoded.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    assert decoded.param_count == len(s) and decoded.param_index == i


def test_set_accepts_valid_values_and_returns_a_new_store() -> None:
    s = store()
    s2, outcome = set_param(s, "COM_OF_LOSS_T", 2.5)
    assert outcome is SetOutcome.ACCEPTED
    assert s2["COM_OF_LOSS_T"] == 2.5 and s["COM_OF_LOSS_T"] == 1.0


@pytest.mark.parametrize(
    ("name", "value", "outcome"),
    [
        ("NO_SUCH_PARAM", 1.0, SetOutcome.UNKNOWN),
        ("SIH_MASS", 2.0, SetOutcome.READ_ONLY),
        ("COM_OF_LOSS_T", math.nan, SetOutcome.NOT_FINITE),
        ("COM_OF_LOSS_T", math.inf, SetOutcome.NOT_FINITE),
        ("COM_OF_LOSS_T", -1.0, SetOutcome.OUT_OF_RANGE),
        ("COM_OBL_RC_ACT", 2, SetOutcome.OUT_OF_RANGE),  # PX4 "manual": not flown here
        ("COM_OBL_RC_ACT", 4.5, SetOutcome.OUT_OF_RANGE),
        ("MPC_THR_HOVER", 1.5, SetOutcome.OUT_OF_RANGE),
    ],
)
def test_set_refusals_leave_the_store_unchanged(name: str, value: float, outcome: SetOutcome) -> None:
    s = store()
    s2, got = set_param(s, name, value)
    assert got is outcome
    assert s2 is s


def test_param_ids_are_decoded_defensively() -> None:
    assert param_id_text(b"COM_OF_LOSS_T\x00\x00\x00") == "COM_OF_LOSS_T"
    assert param_id_text("MPC_THR_HOVER") == "MPC_THR_HOVER"
    assert param_id_text(b"\xff\xfe") == ""


def test_specs_are_checked() -> None:
    with pytest.raises(ValueError, match=r"1\.\.16"):
        ParamSpec("A_NAME_THAT_IS_TOO_LONG", ParamType.REAL32, 0.0)
    with pytest.raises(ValueError, match="outside its own bounds"):
        ParamSpec("X", ParamType.REAL32, 5.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="duplicate"):
        make_store([ParamSpec("X", ParamType.REAL32, 0.0), ParamSpec("X", ParamType.REAL32, 0.0)])


def test_pid_rate_gains_are_parameters_with_the_controllers_defaults() -> None:
    from sitl.autopilot_config import RateControllerKind
    from sitl.params import rate_gain_values
    from sitl.ratecontrol import PidRateConfig

    s = make_store(sitl_param_specs(AutopilotConfig(rate_controller=RateControllerKind.PID), PhysicsConfig()))
    pid = PidRateConfig()
    assert rate_gain_values(s) == {"kp_s": pid.kp_s, "ki_s2": pid.ki_s2, "kd_s": pid.kd_s}
    s2, outcome = set_param(s, "MC_PITCHRATE_P", 30.0)
    assert outcome is SetOutcome.ACCEPTED
    assert rate_gain_values(s2)["kp_s"] == (pid.kp_s[0], 30.0, pid.kp_s[2])
    assert set_param(s, "MC_ROLLRATE_D", 1.0)[1] is SetOutcome.OUT_OF_RANGE
