"""Tick perf counters (``[sitl] perf_counters``): the CPU the SITL's main thread spends in each
phase of a tick, as PX4's ``perf`` counters time its loops.

A thin shell object (it reads a clock: the main thread's CPU clock, injected). The tick starts
it, marks the end of each phase with :meth:`TickPerf.lap` and closes the tick with
:meth:`TickPerf.end_tick`; the SITL reports the means per tick in its STOP event (events.jsonl,
``perf_us_per_tick``) and in its log (``python -m sitl -v``). Time the thread spends blocked (the
lockstep wait for the client's answer) is not CPU and is not counted, nor is the camera's render
thread. Off (the default) the SITL holds :data:`NO_PERF`, whose methods do nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass(slots=True)
class TickPerf:
    """CPU seconds per named phase, summed over the ticks counted (mutable: the tick's shell owns it)."""

    clock: Callable[[], float]  # CPU seconds of the thread that runs the ticks (time.thread_time)
    totals_s: dict[str, float] = field(default_factory=dict)  # in the order the phases first ran
    ticks: int = 0
    _mark_s: float = 0.0

    def start(self) -> None:
        """A tick begins: the first phase is timed from now."""
        self._mark_s = self.clock()

    def lap(self, phase: str) -> None:
        """``phase`` ends now (it began at the previous lap, or at :meth:`start`)."""
        now = self.clock()
        self.totals_s[phase] = self.totals_s.get(phase, 0.0) + (now - self._mark_s)
        self._mark_s = now

    def end_tick(self) -> None:
        self.ticks += 1

    def per_tick_us(self) -> dict[str, float]:
        """The mean CPU per tick of each phase in microseconds, in tick order, then ``total``."""
        n = max(1, self.ticks)
        out = {phase: round(s / n * 1e6, 1) for phase, s in self.totals_s.items()}
        out["total"] = round(sum(self.totals_s.values()) / n * 1e6, 1)
        return out

    def describe(self) -> str:
        """One log line: the phases' mean CPU per tick."""
        per = self.per_tick_us()
        return f"perf: {self.ticks} ticks, main-thread CPU per tick: " + ", ".join(
            f"{phase} {us:.0f} us" for phase, us in per.items()
        )


class NoPerf:
    """Perf counters off: every mark is a no-op."""

    __slots__ = ()

    def start(self) -> None:
        pass

    def lap(self, phase: str) -> None:
        pass

    def end_tick(self) -> None:
        pass


NO_PERF = NoPerf()
