"""The SITL's two clocks: real time, and lockstep exactly as docs/CONTRACTS.md "Lockstep" says.

Sim time is an integer count of microseconds since boot, advanced by the main loop one control
tick at a time; MAVLink time fields are derived from it (``time_boot_ms = round(t_us / 1000)``).
What differs between the clocks is only *when* the loop may advance:

- :class:`RealTimePacer` (shell): tick ``k`` starts at wall time ``start + k * tick``; the loop
  listens for messages until that deadline.
- :class:`LockstepGate` (pure): the loop holds at t = 0 until a client on the offboard link has
  sent a HEARTBEAT; afterwards, each time an ATTITUDE with ``time_boot_ms = k`` leaves on the
  offboard socket, the loop reads incoming datagrams in order until a SET_ATTITUDE_TARGET with
  ``time_boot_ms = k`` (or later) has arrived for each, and only then integrates to the next
  tick.  The datagrams read up to that answer act at this tick (or, with link impairment, at the
  tick their sim-time delay ends: sitl/netem.py).  :class:`WallDeadline` (shell) bounds the
  wait: after ``[sitl] lockstep_resend_s`` without an answer the SITL sends the ATTITUDE again
  (a datagram lost outside the SITL), after ``[sitl] lockstep_timeout_s`` it stops with
  :class:`LockstepTimeout`.

With link impairment (sitl/netem.py) the ATTITUDE alone cannot pace the loop: a tick may put out
several, or none, and a client that is still reading one tick's datagrams while the SITL runs on
would read the next tick's (on a second socket: the platform's own link) at a moment set by the
wall clock.  So a tick then ends with a **barrier** (unless it sent nothing on the offboard link,
or its last datagram out is an ATTITUDE awaited, whose answer does the same): a TIMESYNC request (``tc1 = 0``, ``ts1``
the token :func:`barrier_token`) sent last, past the impairment; the client answers it in order
after everything it read before, and the loop advances once that answer (``ts1`` echoed) has
arrived and every awaited ATTITUDE is answered.  Where a tick ends is then fixed by what was sent
and answered, never by when it was read.
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable
from dataclasses import dataclass, replace


class ClockMode(enum.Enum):
    REALTIME = "realtime"
    LOCKSTEP = "lockstep"


class LockstepTimeout(RuntimeError):
    """The lockstep client did not answer a tick in time."""


def time_boot_ms(t_us: int) -> int:
    """MAVLink ``time_boot_ms`` of sim time ``t_us`` (docs/CONTRACTS.md "Time")."""
    return (t_us + 500) // 1000


@dataclass(frozen=True, slots=True)
class LockstepGate:
    """Pure lockstep state: has the client shown up, and which ATTITUDEs await their answers.

    ``awaiting`` holds the ``time_boot_ms`` of every ATTITUDE handed to the offboard socket
    and not answered yet, one entry per datagram copy (with link impairment one tick may put
    out several, or none: sitl/netem.py).  The loop may advance when it is empty.
    """

    client_seen: bool = False
    awaiting: tuple[int, ...] = ()
    #: the token of the barrier sent at this tick and not answered yet (impaired links only)
    barrier: int | None = None

    @property
    def awaiting_ms(self) -> int | None:
        """The oldest ATTITUDE still unanswered (None: nothing to wait for)."""
        return self.awaiting[0] if self.awaiting else None

    @property
    def holding(self) -> bool:
        """True while the SITL must hold at t = 0 (no client HEARTBEAT yet)."""
        return not self.client_seen

    @property
    def may_advance(self) -> bool:
        """True when the loop may integrate to the next tick."""
        return self.client_seen and not self.awaiting and self.barrier is None


def gate_attitude_sent(gate: LockstepGate, time_boot_ms_k: int) -> LockstepGate:
    """ATTITUDE with ``time_boot_ms = k`` went out on the offboard socket: await its answer."""
    return replace(gate, awaiting=(*gate.awaiting, time_boot_ms_k))


#: Barrier attempts per tick that a token can tell apart (the token counts them in its last digits).
BARRIER_ATTEMPTS = 1000


def barrier_token(t_us: int, attempt: int) -> int:
    """The ``ts1`` of the barrier of the tick at ``t_us``, ``attempt``-th of that tick (0, 1, ...):
    the tick's sim time in ns plus the attempt, so that an answer to an earlier one never counts."""
    return t_us * 1000 + attempt % BARRIER_ATTEMPTS


def gate_barrier_sent(gate: LockstepGate, token: int) -> LockstepGate:
    """A barrier with ``token`` went out (the tick's last datagram): await its answer."""
    return replace(gate, barrier=token)


def gate_barrier_answered(gate: LockstepGate, token: int) -> LockstepGate:
    """A TIMESYNC answer echoing ``token`` arrived: the barrier awaited is passed if it is that one."""
    return replace(gate, barrier=None) if gate.barrier == token else gate


def gate_offboard_message(gate: LockstepGate, msg_type: str, msg_time_boot_ms: int | None) -> LockstepGate:
    """A message arrived on the offboard socket (``msg_type`` is pymavlink's name).

    A SET_ATTITUDE_TARGET with ``time_boot_ms = m`` answers the awaited ATTITUDE ``m`` if there
    is one, else the oldest awaited one older than ``m`` (a client that stamps later times);
    an answer older than every awaited ATTITUDE answers none.
    """
    if msg_type == "HEARTBEAT" and not gate.client_seen:
        return replace(gate, client_seen=True)
    if msg_type == "SET_ATTITUDE_TARGET" and gate.awaiting and msg_time_boot_ms is not None:
        aw = gate.awaiting
        if msg_time_boot_ms in aw:
            i = aw.index(msg_time_boot_ms)
        else:
            older = [j for j, k in enumerate(aw) if k <= msg_time_boot_ms]
            if not older:
                return gate
            i = min(older, key=lambda j: aw[j])
        return replace(gate, awaiting=aw[:i] + aw[i + 1 :])
    return gate


class RealTimePacer:
    """Wall-clock deadlines of the ticks in real-time mode (monotonic clock injected)."""

    def __init__(self, tick_s: float, monotonic: Callable[[], float] = time.monotonic) -> None:
        self._tick_s = tick_s
        self._monotonic = monotonic
        self._start = monotonic()

    def deadline(self, tick: int) -> float:
        """Wall time (monotonic seconds) at which tick ``tick`` starts."""
        return self._start + tick * self._tick_s

    def remaining(self, tick: int) -> float:
        """Seconds until tick ``tick`` starts (negative when late)."""
        return self.deadline(tick) - self._monotonic()

    def resync(self, tick: int) -> None:
        """Restart the schedule so that tick ``tick`` is now (after a long stall)."""
        self._start = self._monotonic() - tick * self._tick_s


class WallDeadline:
    """A wall-clock timeout (monotonic clock injected)."""

    def __init__(self, timeout_s: float, monotonic: Callable[[], float] = time.monotonic) -> None:
        self._monotonic = monotonic
        self._timeout_s = timeout_s
        self._end = monotonic() + timeout_s

    def restart(self) -> None:
        self._end = self._monotonic() + self._timeout_s

    def remaining(self) -> float:
        return self._end - self._monotonic()

    @property
    def expired(self) -> bool:
        return self.remaining() <= 0.0
