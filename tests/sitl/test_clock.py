"""Lockstep gate (docs/CONTRACTS.md "Lockstep") and the wall-clock helpers."""

from __future__ import annotations

from sitl.clock import (
    LockstepGate,
    RealTimePacer,
    WallDeadline,
    barrier_token,
    gate_attitude_sent,
    gate_barrier_answered,
    gate_barrier_sent,
    gate_offboard_message,
    time_boot_ms,
)


def test_holds_until_a_client_heartbeat() -> None:
    g = LockstepGate()
    assert g.holding and not g.may_advance
    g = gate_offboard_message(g, "SET_ATTITUDE_TARGET", 0)  # a setpoint is not a hello
    assert g.holding
    g = gate_offboard_message(g, "HEARTBEAT", None)
    assert not g.holding and g.may_advance


def test_waits_for_the_answer_to_the_latest_attitude() -> None:
    g = gate_offboard_message(LockstepGate(), "HEARTBEAT", None)
    g = gate_attitude_sent(g, 120)
    assert not g.may_advance
    g = gate_offboard_message(g, "SET_ATTITUDE_TARGET", 110)  # answers an older tick
    assert not g.may_advance
    g = gate_offboard_message(g, "ATTITUDE", 120)  # not a setpoint
    g = gate_offboard_message(g, "HEARTBEAT", None)
    assert not g.may_advance
    g = gate_offboard_message(g, "SET_ATTITUDE_TARGET", 120)
    assert g.may_advance
    g = gate_attitude_sent(g, 130)
    g = gate_offboard_message(g, "SET_ATTITUDE_TARGET", 999)  # later than k also answers
    assert g.may_advance


def test_a_barrier_holds_the_tick_until_its_own_answer_and_the_attitudes_answers_are_in() -> None:
    g = gate_offboard_message(LockstepGate(), "HEARTBEAT", None)
    first, second = barrier_token(120_000, 0), barrier_token(120_000, 1)
    assert first == 120_000_000 and second == first + 1, "the tick's sim time in ns, plus the attempt"
    g = gate_barrier_sent(gate_attitude_sent(g, 110), first)
    g = gate_offboard_message(g, "SET_ATTITUDE_TARGET", 110)
    assert not g.may_advance and g.barrier == first, "answered, but the client has not read all yet"
    g = gate_barrier_sent(g, second)  # sent again (a new token): the first one's answer is late
    g = gate_barrier_answered(g, first)
    assert not g.may_advance, "an answer to an earlier barrier passes nothing"
    g = gate_barrier_answered(g, second)
    assert g.may_advance
    g = gate_barrier_answered(gate_attitude_sent(g, 120), barrier_token(130_000, 0))
    assert not g.may_advance and g.awaiting == (120,), "the barrier passed, the ATTITUDE still awaited"


def test_time_boot_ms_rounds_sim_time() -> None:
    assert time_boot_ms(0) == 0
    assert time_boot_ms(10_000) == 10
    assert time_boot_ms(10_499) == 10
    assert time_boot_ms(10_500) == 11


class FakeMonotonic:
    """An injected clock (the helpers never read the wall clock themselves)."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_pacer_deadlines_follow_the_tick() -> None:
    clock = FakeMonotonic()
    pacer = RealTimePacer(0.01, clock)
    assert pacer.deadline(0) == 100.0
    assert abs(pacer.remaining(3) - 0.03) < 1e-12
    clock.now = 105.0
    pacer.resync(3)
    assert abs(pacer.remaining(3)) < 1e-12


def test_wall_deadline_expires() -> None:
    clock = FakeMonotonic()
    d = WallDeadline(10.0, clock)
    assert not d.expired and d.remaining() == 10.0
    clock.now += 10.0
    assert d.expired
    d.restart()
    assert not d.expired
