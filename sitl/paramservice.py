"""The parameter protocol (pure): PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET.

:func:`handle` takes the :class:`~sitl.params.ParamStore` and one request and returns the
new store, the replies (PARAM_VALUE, sent from the autopilot 1/1 on the link the request came
on) and the effects (log events, STATUSTEXT) in the order the shell carries them out.  As
PX4 1.16 answers:

- PARAM_REQUEST_LIST: every parameter's PARAM_VALUE, in index order;
- PARAM_REQUEST_READ: the parameter at ``param_index``, or by ``param_id`` if the index is
  negative; an unknown name or an index out of range gets no answer;
- PARAM_SET: an unknown name gets no answer (a ``BAD_INPUT`` event).  A set from a source that
  may not change parameters (sitl/authority.py: a ground station or the companion only) is
  answered as any refusal is, with the unchanged value, plus a ``BAD_INPUT`` event and a
  STATUSTEXT warning to the ground station.  Otherwise :func:`sitl.params.set_param` decides:
  accepted, a ``PARAM`` event and the new value; refused (read-only, out of range, not finite),
  a ``BAD_INPUT`` event and the unchanged value.  The wire value is decoded by the parameter's
  own type (:func:`sitl.params.decode_wire`).
"""

from __future__ import annotations

from sitl import authority
from sitl.effects import Announcement, Effect, bad_input, event
from sitl.mav import mavlink
from sitl.params import (
    ParamStore,
    SetOutcome,
    decode_wire,
    param_id_text,
    param_value_message,
    set_param,
)

#: The message types :func:`handle` answers.
MESSAGES = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})

Replies = tuple[mavlink.MAVLink_message, ...]


def handle(
    store: ParamStore, msg: mavlink.MAVLink_message, gcs_sysids: frozenset[int]
) -> tuple[ParamStore, Replies, tuple[Effect, ...]]:
    """One parameter request -> (store, replies, effects).

    ``gcs_sysids``: the systems that have sent a GCS-type HEARTBEAT (they may set parameters).
    """
    mtype = msg.get_type()
    if mtype == "PARAM_REQUEST_LIST":
        return store, tuple(param_value_message(store, i) for i in range(len(store))), ()
    if mtype == "PARAM_REQUEST_READ":
        return store, _read(store, msg.param_index, msg.param_id), ()
    if mtype == "PARAM_SET":
        return _set(store, msg, gcs_sysids)
    raise ValueError(f"paramservice.handle: {mtype} is not a parameter request ({sorted(MESSAGES)})")


def _read(store: ParamStore, index: int, param_id: bytes | str) -> Replies:
    if index < 0:
        found = store.index_of(param_id_text(param_id))
        if found is None:
            return ()
        index = found
    if 0 <= index < len(store):
        return (param_value_message(store, index),)
    return ()


def _set(
    store: ParamStore, msg: mavlink.MAVLink_message, gcs_sysids: frozenset[int]
) -> tuple[ParamStore, Replies, tuple[Effect, ...]]:
    name = param_id_text(msg.param_id)
    spec = store.spec(name)
    if spec is None:
        return store, (), (bad_input("PARAM_SET for an unknown parameter", name=name),)
    src = (msg.get_srcSystem(), msg.get_srcComponent())
    if not authority.may_set_param(src, gcs_sysids):
        refused = bad_input("PARAM_SET refused: not from a GCS or the companion", name=name, source=list(src))
        warning = Announcement(
            mavlink.MAV_SEVERITY_WARNING, f"Param {name} not set: {src[0]}/{src[1]} not a GCS"[:50]
        )
        return store, _current(store, name), (refused, warning)
    value = decode_wire(spec, msg.param_value, msg.param_type)
    new_store, outcome = set_param(store, name, value)
    if outcome is SetOutcome.ACCEPTED:
        return new_store, _current(new_store, name), (event("PARAM", name=name, value=value),)
    return store, _current(store, name), (bad_input(f"PARAM_SET refused: {outcome.value}", name=name),)


def _current(store: ParamStore, name: str) -> Replies:
    index = store.index_of(name)
    assert index is not None  # the caller found its spec
    return (param_value_message(store, index),)
