"""pymavlink behind one module: the SITL's only door to pymavlink (its adapter).

The rest of the ``sitl`` package imports pymavlink from here, never directly:

- the public API it uses is re-exported as is: the MAVLink 2 common dialect as :data:`mavlink`
  (message classes, enums, constants, the parser ``mavlink.MAVLink``) and :data:`mavutil`
  (PX4's custom-mode table, sitl/modes.py);
- every use of pymavlink's *internals* (what its documentation does not promise) is one
  function here, each pinned by a named test in tests/sitl/test_mav_contract.py, so that a
  pymavlink that changes one fails that test rather than a flight:

  1. :func:`laid_out_payload`: a generated ``pack(mav)`` lays the payload out and hands it
     to ``MAVLink_message._pack(mav, crc_extra, payload, force_mavlink1=...)``; an instance
     attribute ``_pack`` shadows the class's for one call and catches it;
  2. :func:`pack_laid_out`: ``_pack`` frames a payload laid out already (header, the
     parser's sequence number and ids, CRC, signing) as ``pack`` would have;
  3. :func:`reset_parser`: the robust parser's buffer state (``buf``, ``buf_index``,
     ``expected_length``, ``have_prefix_error``, as ``MAVLink.__init__`` sets them), so that
     each UDP datagram is parsed on its own;
  4. :func:`classify_bad`: the words in ``MAVLink_bad_data.reason`` (the texts of pymavlink's
     ``MAVError``) that tell a bad CRC, a bad signature, a truncation and a bad prefix apart;
     :func:`decode_frame` turns a ``MAVError`` into that pseudo-message as the robust parser does;
  5. :func:`crc16_mcrf4xx`: the frame CRC through ``mcrf4xx`` (present when pymavlink runs on
     fastcrc), else its ``x25crc``.

The signing hook (``MAVLink.check_signature``, ``MAVLink.signing``) is mavsign's (mavsign/guard.py),
used here only through :meth:`mavsign.SigningGuard.attach`; the contract tests pin it too.
"""

from __future__ import annotations

import enum
from collections.abc import Callable

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

__all__ = [
    "BadInput",
    "classify_bad",
    "crc16_mcrf4xx",
    "decode_frame",
    "laid_out_payload",
    "mavlink",
    "mavutil",
    "pack_laid_out",
    "reset_parser",
]


class BadInput(enum.Enum):
    """Why a received datagram (or part of it) was dropped."""

    GARBAGE = "garbage"  # bytes that are not a MAVLink frame
    BAD_CRC = "bad_crc"
    TRUNCATED = "truncated"  # the datagram ends inside a frame, or the length field lies
    UNKNOWN_ID = "unknown_id"  # a well-formed frame of a message the common dialect lacks
    BAD_SIGNATURE = "bad_signature"  # signing is on and the frame is unsigned or badly signed
    UNDECODABLE = "undecodable"  # pymavlink could not build the message


# ------------------------------------------------------------------------------ sending
def _capture_payload(_mav: object, _crc_extra: int, payload: bytes, force_mavlink1: bool = False) -> bytes:
    return payload


def laid_out_payload(msg: mavlink.MAVLink_message) -> bytes:
    """The payload bytes pymavlink's generated ``pack`` of ``msg`` lays out (field order, arrays,
    strings: all pymavlink's), caught where it hands them to ``_pack`` for framing."""
    msg._pack = _capture_payload  # an instance attribute shadows the class's framing for one call
    try:
        payload: bytes = msg.pack(None)
        return payload
    finally:
        del msg._pack


def pack_laid_out(msg: mavlink.MAVLink_message, mav: mavlink.MAVLink, payload: bytes) -> bytes:
    """The MAVLink 2 frame of ``msg`` from ``mav`` (its sequence number, ids and signing) around
    ``payload``, laid out already (trailing zeros may be stripped already)."""
    frame: bytes = msg._pack(mav, msg.crc_extra, payload)
    return frame


# ---------------------------------------------------------------------------- receiving
def reset_parser(mav: mavlink.MAVLink) -> None:
    """Forget whatever the robust parser holds: the next bytes start a new stream."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


def decode_frame(mav: mavlink.MAVLink, frame: bytes | bytearray) -> mavlink.MAVLink_message:
    """One whole frame decoded (CRC, signature, unpacking); a refusal is the BAD_DATA
    pseudo-message the robust parser would have made of it.  Other exceptions propagate."""
    try:
        msg: mavlink.MAVLink_message = mav.decode(bytearray(frame))
        return msg
    except mavlink.MAVError as exc:
        bad: mavlink.MAVLink_message = mavlink.MAVLink_bad_data(bytearray(frame), exc.message)
        return bad


def classify_bad(msg: mavlink.MAVLink_message) -> BadInput | None:
    """The :class:`BadInput` kind of a pymavlink BAD_DATA / UNKNOWN pseudo-message, else None."""
    if isinstance(msg, mavlink.MAVLink_unknown):
        return BadInput.UNKNOWN_ID
    if isinstance(msg, mavlink.MAVLink_bad_data):
        reason = str(msg.reason)
        if "CRC" in reason:
            return BadInput.BAD_CRC
        if "signature" in reason:
            return BadInput.BAD_SIGNATURE
        if "length" in reason or "Unable to unpack" in reason:
            return BadInput.TRUNCATED
        if "prefix" in reason:
            return BadInput.GARBAGE
        return BadInput.UNDECODABLE
    return None


# ---------------------------------------------------------------------------------- CRC
_MCRF4XX: Callable[[bytes, int], int] | None = getattr(mavlink, "mcrf4xx", None)


def crc16_mcrf4xx(data: bytes) -> int:
    """CRC-16/MCRF4XX of ``data`` from 0xFFFF: pymavlink's ``x25crc`` (its fastcrc path if present)."""
    if _MCRF4XX is not None:
        return _MCRF4XX(data, 0xFFFF)
    crc: int = mavlink.x25crc(data).crc
    return crc
