"""TIMESYNC (pure): the SITL answers a peer's time-sync request with its own sim time.

A request has ``tc1 = 0`` and the peer's time in ``ts1``; the answer echoes ``ts1`` and puts
the SITL's time since boot in ``tc1``, in nanoseconds of sim time (docs/CONTRACTS.md "Time"),
never 0, which would read as another request.  An answer (``tc1 != 0``) gets no reply: the
SITL keeps no estimate of a peer's clock, so :func:`handle` needs no state.
"""

from __future__ import annotations

from sitl.mav import mavlink

#: The message types :func:`handle` answers.
MESSAGES = frozenset({"TIMESYNC"})


def handle(msg: mavlink.MAVLink_message, t_us: int) -> tuple[mavlink.MAVLink_message, ...]:
    """One TIMESYNC at sim time ``t_us`` -> its replies (one answer to a request, else none)."""
    if msg.tc1 != 0:
        return ()
    tc1_ns = max(1, t_us * 1000)
    return (mavlink.MAVLink_timesync_message(tc1_ns, msg.ts1),)
