"""Near-deck loss: a short offboard timeout and a climbing loss action during the descent, restored after."""

import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion import descentparams as dp
from companion import inputs as inp
from companion.sequencer import SequencerConfig
from sitl.params import ParamSpec, ParamType, decode_wire, encode_wire


def test_while_descending_the_loss_is_detected_fast_and_answered_by_return_which_climbs():
    want = dp.wanted(0.3, dp.RETURN, True, {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0})
    assert want == {"COM_OF_LOSS_T": 0.3, "COM_OBL_RC_ACT": 3.0}


def test_after_the_descent_the_values_read_before_come_back_and_unread_ones_are_never_written():
    assert dp.wanted(0.3, 3, False, {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0}) == {
        "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0}  # fmt: skip
    assert dp.wanted(0.3, 3, False, {}) == {}
    assert dp.wanted(0.0, 3, True, {"COM_OF_LOSS_T": 1.0}) == {}, "0 leaves the autopilot alone"


def test_int32_parameters_travel_bytewise_as_px4_and_the_sitl_read_them():
    msg = dp.param_set("COM_OBL_RC_ACT", 3.0)
    assert msg.param_type == mavlink.MAV_PARAM_TYPE_INT32
    spec = ParamSpec("COM_OBL_RC_ACT", ParamType.INT32, 0, 0, 7)
    assert decode_wire(spec, msg.param_value, msg.param_type) == 3.0
    echo = mavlink.MAVLink_param_value_message(
        b"COM_OBL_RC_ACT", encode_wire(spec, 3.0), msg.param_type, 10, 1
    )
    assert dp.decode_value(echo) == 3.0
    real = dp.param_set("COM_OF_LOSS_T", 0.3)
    assert real.param_type == mavlink.MAV_PARAM_TYPE_REAL32 and real.param_value == pytest.approx(0.3)


def test_the_autopilots_param_values_are_folded_into_the_inputs():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    raw = mavlink.MAVLink_param_value_message(
        b"COM_OF_LOSS_T", 1.0, mavlink.MAV_PARAM_TYPE_REAL32, 10, 1
    ).pack(mav)
    s = inp.fold(inp.InputState(), mavlink.MAVLink(None).decode(bytearray(raw)))
    assert dict(s.params) == {"COM_OF_LOSS_T": 1.0}


def test_bad_keys_are_refused_by_name():
    with pytest.raises(ValueError, match="descent_offboard_loss_s"):
        SequencerConfig(descent_offboard_loss_s=-1.0)
    with pytest.raises(ValueError, match="descent_loss_action"):
        SequencerConfig(descent_loss_action=6)
