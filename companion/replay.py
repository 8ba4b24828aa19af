"""Replay a recorded flight through the companion's core and compare the setpoints.

The tlog holds every message the daemon received and sent. Feeding the received ones, in
order, to a fresh :class:`~companion.core.CompanionCore` reproduces its decisions; the
SET_ATTITUDE_TARGETs it produces are compared with the recorded ones. For a lockstep run
the two streams are identical; with a changed mission (``--mission``) the difference shows
what the changed controller would have commanded on the same inputs (open loop: the
recorded vehicle does not respond to it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from companion.core import OUR_COMPONENT, CompanionCore, load_companion_config
from companion.link import AnswerCache, handle_tick_once
from missionfile import Mission


@dataclass(frozen=True, slots=True)
class ReplayResult:
    recorded: int
    replayed: int
    max_abs_diff: float
    first_divergence: int | None  # index of the first differing setpoint
    first_divergence_t_s: float | None

    @property
    def identical(self) -> bool:
        return self.recorded == self.replayed and self.first_divergence is None

    def describe(self) -> str:
        head = f"setpoints: recorded {self.recorded}, replayed {self.replayed}; max |difference| {self.max_abs_diff:.3g}"
        if self.identical:
            return head + "; identical"
        if self.first_divergence is None:
            return head + "; streams differ in length"
        return (
            head + f"; first divergence at #{self.first_divergence} (t = {self.first_divergence_t_s:.3f} s)"
        )


def _values(m) -> tuple[float, ...]:
    return (m.thrust, m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate)


def replay(tlog: Path, mission: Mission | None) -> ReplayResult:
    """Feed ``tlog``'s received messages to a fresh core; compare its setpoints to the recorded ones."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as mavlink

    packer = mavlink.MAVLink(None, srcSystem=1, srcComponent=OUR_COMPONENT)
    decoder = mavlink.MAVLink(None)
    core = CompanionCore(load_companion_config(mission))
    cache = AnswerCache()  # repeated ATTITUDEs answered from the cache, as the daemon did
    recorded: list[tuple[int, tuple[float, ...]]] = []
    replayed: list[tuple[int, tuple[float, ...]]] = []
    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    try:
        while True:
            msg = log.recv_match()
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                continue
            if msg.get_srcSystem() == 1 and msg.get_srcComponent() == OUR_COMPONENT:
                if msg.get_type() == "SET_ATTITUDE_TARGET":
                    recorded.append((msg.time_boot_ms, _values(msg)))
                continue
            for out in handle_tick_once(core, cache, msg):
                if out.get_type() == "SET_ATTITUDE_TARGET":
                    # round-trip through the wire's float32, as the recorded values did
                    wire = decoder.decode(bytearray(out.pack(packer)))
                    replayed.append((wire.time_boot_ms, _values(wire)))
            if core.ticked:
                core.background()
    finally:
        log.close()
    return compare(recorded, replayed)


def compare(recorded, replayed) -> ReplayResult:
    max_diff = 0.0
    first = None
    first_t = None
    for i, ((t_a, a), (t_b, b)) in enumerate(zip(recorded, replayed)):
        d = max(abs(x - y) if math.isfinite(x - y) else math.inf for x, y in zip(a, b))
        if t_a != t_b:
            d = math.inf if d == 0.0 else d
        max_diff = max(max_diff, d)
        if d != 0.0 and first is None:
            first, first_t = i, t_a / 1000.0
    return ReplayResult(len(recorded), len(replayed), max_diff, first, first_t)
