"""Contract tests: what sitl/mav.py needs of pymavlink's internals, pinned on the installed version.

sitl/mav.py is the SITL's one door to pymavlink; the few things it uses that pymavlink does not
document are listed in its docstring.  Each test here pins one of them directly against
pymavlink (not through the SITL), so that an upgrade that changes one fails the test named
after it.  The independent reference is pymavlink's own ``pack`` / ``decode`` / robust parser.
"""

from __future__ import annotations

import inspect
import random

import pytest
from pymavlink import mavutil as real_mavutil
from pymavlink.dialects.v20 import common as real_mavlink

from sitl import mav
from sitl.imagestream import EncapsulatedChunk
from sitl.modes import FlightMode

KEY = bytes(range(32))


def sample_messages() -> list[real_mavlink.MAVLink_message]:
    """Messages with zero tails, arrays, strings and extensions (what the SITL sends)."""
    return [
        real_mavlink.MAVLink_heartbeat_message(6, 12, 29, 0x40000, 3, 3),
        real_mavlink.MAVLink_attitude_message(1234, 0.1, -0.2, 3.0, 0.0, 0.0, 0.0),
        real_mavlink.MAVLink_statustext_message(4, b"Failsafe activated"),
        real_mavlink.MAVLink_param_value_message(b"MIS_TAKEOFF_ALT", 2.5, 9, 30, 7),
        real_mavlink.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190),
        real_mavlink.MAVLink_encapsulated_data_message(7, list(bytes(range(200)) + bytes(53))),
        real_mavlink.MAVLink_battery_status_message(
            0, 0, 1, 32767, [16000] + [65535] * 9, -1, -1, -1, 90, 0, 1, [0, 0, 0, 0], 0, 0
        ),
    ]


def sender(signed: bool = False) -> real_mavlink.MAVLink:
    m = real_mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    m.seq = 42
    if signed:
        m.signing.secret_key = KEY
        m.signing.sign_outgoing = True
        m.signing.link_id = 3
        m.signing.timestamp = 123456
    return m


# ---------------------------------------------------------------------- 1. pack -> _pack
def test_pack_hands_its_laid_out_payload_to__pack() -> None:
    """A generated ``pack(mav)`` calls ``self._pack(mav, crc_extra, payload, force_mavlink1=...)``."""
    params = list(inspect.signature(real_mavlink.MAVLink_message._pack).parameters)
    assert params == ["self", "mav", "crc_extra", "payload", "force_mavlink1"]
    for msg in sample_messages():
        payload = mav.laid_out_payload(msg)
        assert "_pack" not in vars(msg)  # the shadow is gone again
        frame = msg.pack(sender())
        length = frame[1]
        body = payload.rstrip(b"\0") or payload[:1]
        assert frame[10 : 10 + length] == body, msg.get_type()


# ------------------------------------------------------------------- 2. _pack frames a payload
@pytest.mark.parametrize("signed", [False, True])
def test__pack_frames_a_laid_out_payload_as_pack_does(signed: bool) -> None:
    for msg in sample_messages():
        ours, theirs = sender(signed), sender(signed)
        assert mav.pack_laid_out(msg, ours, mav.laid_out_payload(msg)) == msg.pack(theirs), msg.get_type()
        assert (ours.seq, ours.signing.timestamp) == (theirs.seq, theirs.signing.timestamp)
    # a payload stripped already (the image chunks' own) frames the same
    data = bytes(range(100)) + bytes(153)
    chunk, plain = EncapsulatedChunk(5, data), real_mavlink.MAVLink_encapsulated_data_message(5, list(data))
    assert chunk.pack(sender(signed)) == plain.pack(sender(signed))


# ------------------------------------------------------------------ 3. the parser's buffer state
def test_reset_parser_leaves_the_state_init_sets() -> None:
    fresh = real_mavlink.MAVLink(None)
    state = ("buf", "buf_index", "expected_length", "have_prefix_error")
    parser = real_mavlink.MAVLink(None)
    parser.robust_parsing = True
    good = real_mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(sender())
    assert parser.parse_buffer(b"xx" + good[:9]) is not None  # garbage, then a frame cut short
    assert parser.buf_len() == 9  # the cut frame waits for more bytes
    mav.reset_parser(parser)
    assert {k: getattr(parser, k) for k in state} == {k: getattr(fresh, k) for k in state}
    assert parser.buf_len() == 0
    assert [m.get_type() for m in parser.parse_buffer(good) or []] == ["HEARTBEAT"]


# --------------------------------------------------------------- 4. MAVError and BAD_DATA reasons
def robust() -> real_mavlink.MAVLink:
    p = real_mavlink.MAVLink(None)
    p.robust_parsing = True
    return p


def test_decode_refuses_with_a_maverror_carrying_its_message() -> None:
    good = bytearray(real_mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(sender()))
    good[-1] ^= 0xFF
    with pytest.raises(real_mavlink.MAVError) as exc:
        real_mavlink.MAVLink(None).decode(good)
    assert isinstance(exc.value.message, str) and "CRC" in exc.value.message
    bad = mav.decode_frame(real_mavlink.MAVLink(None), good)
    assert isinstance(bad, real_mavlink.MAVLink_bad_data) and mav.classify_bad(bad) is mav.BadInput.BAD_CRC


def test_bad_data_reasons_name_their_kind() -> None:
    good = real_mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(sender())
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(good)
    unknown[7:10] = b"\x60\xea\x00"  # message id 60000
    cases = {
        bytes(bad_crc): mav.BadInput.BAD_CRC,
        bytes(unknown): mav.BadInput.UNKNOWN_ID,
        b"hello world": mav.BadInput.GARBAGE,
    }
    for data, kind in cases.items():
        msgs = robust().parse_buffer(data) or []
        assert [mav.classify_bad(m) for m in msgs][:1] == [kind], (
            data,
            [getattr(m, "reason", m) for m in msgs],
        )
    # a whole frame cut short, decoded as the SITL's fast path decodes frames
    cut = mav.decode_frame(real_mavlink.MAVLink(None), good[:-3])
    assert mav.classify_bad(cut) is mav.BadInput.TRUNCATED, cut.reason
    # a signing parser refuses an unsigned frame with a reason naming the signature
    signed = robust()
    signed.signing.secret_key = KEY
    msgs = signed.parse_buffer(good) or []
    assert [mav.classify_bad(m) for m in msgs] == [mav.BadInput.BAD_SIGNATURE], [m.reason for m in msgs]


# --------------------------------------------------------------------------- 5. the frame CRC
def test_the_frame_crc_is_x25crc_and_mcrf4xx_agrees() -> None:
    rnd = random.Random(5)
    for _ in range(200):
        data = bytes(rnd.randrange(256) for _ in range(rnd.randrange(0, 300)))
        assert mav.crc16_mcrf4xx(data) == real_mavlink.x25crc(data).crc
        fast = getattr(real_mavlink, "mcrf4xx", None)
        if fast is not None:  # pymavlink on fastcrc: (data, initial value) -> int
            assert fast(data, 0xFFFF) == real_mavlink.x25crc(data).crc


# ------------------------------------------------------------------- the signing hook (mavsign)
def test_decode_asks_check_signature_of_a_signed_frame() -> None:
    """mavsign's guard replaces ``MAVLink.check_signature(msgbuf, srcSystem, srcComponent)``."""
    frame = real_mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(sender(signed=True))
    for verdict in (True, False):
        rx = robust()
        rx.signing.secret_key = KEY
        asked: list[tuple[int, int]] = []

        def check(
            msgbuf: bytearray, src_system: int, src_component: int, v: bool = verdict, log: list = asked
        ) -> bool:
            log.append((src_system, src_component))
            return v

        rx.check_signature = check
        msgs = rx.parse_buffer(frame) or []
        assert asked == [(1, 1)]
        assert [m.get_type() for m in msgs] == (["HEARTBEAT"] if verdict else ["BAD_DATA"])


# ------------------------------------------------------------------------ the re-exported API
def test_the_adapter_hands_out_pymavlinks_own_modules() -> None:
    assert mav.mavlink is real_mavlink and mav.mavutil is real_mavutil
    for mode in FlightMode:  # sitl/modes.py reads (base, main, sub) from mavutil.px4_map
        _, main, sub = real_mavutil.px4_map[mode.value]
        assert mode.main_sub == (main, sub)
