"""The loop delay measured in flight, and the governor that re-schedules the gains on it.

The gain rule (G1)-(G5) (companion/innerloop.py, docs/GAINS.md) is scheduled once, at the
OFFBOARD entry, for the link latency measured then. A real link's latency changes in flight
(Wi-Fi, telemetry radios), and so does a loaded machine's; an attitude loop scheduled for a
shorter delay than it has loses its phase margin and oscillates until the rates saturate.

**Probe** (docs/GAINS.md "The loop delay in flight"): with the setpoint that answers the
ATTITUDE sample stamped ``t_k`` (autopilot time), the companion sends a TIMESYNC request with
``tc1 = 0`` and ``ts1 = t_k`` in ns. The autopilot (PX4, and the SITL: sitl/timesync.py)
answers with ``tc1`` = its own time when it handled the request, ``ts1`` echoed. Both stamps
are on the autopilot's clock, so no clock synchronisation is needed, and

    D = tc1 - ts1                                                                    (G6)

is the loop's transport delay: from the autopilot's sample to the answer's arrival, i.e. the
link both ways plus the companion's own time, which is what (G1)'s ``2 latency`` stands for.
A probe not yet answered is a lower bound on its D: sent after the newest answered probe, it is
overdue once its age exceeds the median of the answered ones, and counts with its age (a delay
that grows makes every probe after the step overdue, and is seen before the late answers come
back; a lost probe is followed by answered ones and stops counting); one unanswered for
``probe_timeout_s`` is dropped. The estimate is the median over the last ``window`` probes
answered or overdue, so a lone outlier, late or lost, does not move it.

**Equivalent latency**: the one-way latency of (G1) that stands for D, as the start-up rule
reads its round trips (a setpoint handled up to one tick after the sample):

    L = max(0, (D - 1 / (2 f_control)) / 2)                                          (G7)

**Governor** (G8): the schedule's latency ``target`` changes only when the estimate leaves a
band around it: up at once when L > target + band (to L), down only when L has stayed below
target - band for ``fall_hold_s``, and then to the largest L seen meanwhile (rise fast, fall
slow); never below the configured latency (``floor``) nor above ``max_latency_s``. The latency
the gains are scheduled for (``scheduled``) slews to the target at ``slew_s_per_s``, so that
the gains, and with them the commanded rates, change without a step. The gain rule itself only
ever lowers the configured gains (innerloop.py).

**Guard** (G9, off unless ``guard_swings`` > 0): a delay the probe cannot see (an inner loop
slower than configured) shows as rate commands that swing from beyond +``guard_rate_rad_s`` to
beyond -``guard_rate_rad_s`` and back at the loop's crossover; ``guard_swings`` swings within
``guard_window_s`` raise the schedule's latency by ``guard_step_s`` for the rest of the flight.

Pure: frozen state, changed with ``dataclasses.replace``; the caller passes the autopilot time.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from statistics import median


@dataclass(frozen=True, slots=True)
class LoopDelayConfig:
    """``[companion.loop_delay]``: the in-flight delay probe and the gain governor."""

    enabled: bool = True  # false: the start-up schedule only (no probes, no re-scheduling)
    probe_period_s: float = 0.05  # a TIMESYNC request this often (autopilot time)
    window: int = 7  # the median runs over the last this many probes answered or overdue
    probe_timeout_s: float = 1.0  # a probe unanswered this long is lost
    band_s: float = 0.015  # hysteresis on the equivalent one-way latency (G8)
    fall_hold_s: float = 5.0  # below the band this long before the gains may rise again
    slew_s_per_s: float = 0.25  # the scheduled latency moves at most this fast (s per s)
    max_latency_s: float = 0.5  # the schedule goes no further (k3 0.49 with PX4's figures)
    guard_swings: int = 0  # (G9): this many full swings of a rate command within guard_window_s; 0: off
    guard_rate_rad_s: float = 1.5  # a swing goes from beyond +this to beyond -this, or back
    guard_window_s: float = 3.0
    guard_step_s: float = 0.05  # each oscillation raises the scheduled latency by this much, for good

    def __post_init__(self) -> None:
        for name in ("probe_period_s", "probe_timeout_s", "slew_s_per_s", "max_latency_s"):
            v = getattr(self, name)
            if not v > 0.0:
                raise ValueError(f"{name} must be > 0 (got {v})")
        if not 0.0 <= self.band_s <= 1.0:
            raise ValueError(f"band_s must be in [0, 1] s (got {self.band_s})")
        if not self.fall_hold_s >= 0.0:
            raise ValueError(f"fall_hold_s must be >= 0 s (got {self.fall_hold_s})")
        if not 0 <= self.guard_swings <= 100:
            raise ValueError(f"guard_swings must be 0 (off) .. 100 (got {self.guard_swings})")
        for name in ("guard_rate_rad_s", "guard_window_s", "guard_step_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0 (got {getattr(self, name)})")
        if not 1 <= self.window <= 101:
            raise ValueError(f"window must be 1..101 probes (got {self.window})")
        if self.probe_timeout_s <= self.probe_period_s:
            raise ValueError(
                f"probe_timeout_s ({self.probe_timeout_s}) must exceed probe_period_s ({self.probe_period_s})"
            )


@dataclass(frozen=True, slots=True)
class Probe:
    """One TIMESYNC request: ``ts1`` (ns of autopilot time) and, once answered, its D (s)."""

    sent_ns: int
    delay_s: float | None = None


@dataclass(frozen=True, slots=True)
class DelayEstimator:
    """The probes in the window, oldest first, and when the last one went out."""

    probes: tuple[Probe, ...] = ()
    last_sent_s: float | None = None


def probe_due(cfg: LoopDelayConfig, est: DelayEstimator, t_s: float) -> bool:
    return est.last_sent_s is None or t_s - est.last_sent_s >= cfg.probe_period_s - 1e-9


def _live(cfg: LoopDelayConfig, probes: tuple[Probe, ...], t_s: float) -> tuple[Probe, ...]:
    """The probes answered, or pending for less than the time-out (the lost ones dropped)."""
    return tuple(p for p in probes if p.delay_s is not None or t_s - p.sent_ns * 1e-9 < cfg.probe_timeout_s)


def sent(cfg: LoopDelayConfig, est: DelayEstimator, t_s: float, sent_ns: int) -> DelayEstimator:
    """A probe with ``ts1 = sent_ns`` went out at autopilot time ``t_s``: kept with the pending
    ones and the last ``window`` answered ones."""
    live = _live(cfg, (*est.probes, Probe(sent_ns)), t_s)
    keep = set([i for i, p in enumerate(live) if p.delay_s is not None][-cfg.window :])
    return DelayEstimator(
        probes=tuple(p for i, p in enumerate(live) if p.delay_s is None or i in keep), last_sent_s=t_s
    )


def answered(est: DelayEstimator, ts1_ns: int, tc1_ns: int) -> DelayEstimator:
    """The autopilot's answer to the probe ``ts1_ns``: its D (G6). An answer to no pending probe
    of ours (another peer's, a repeat, a time-out) changes nothing."""
    for i, p in enumerate(est.probes):
        if p.sent_ns == ts1_ns and p.delay_s is None:
            d = max(0.0, (tc1_ns - ts1_ns) * 1e-9)
            probes = (*est.probes[:i], replace(p, delay_s=d), *est.probes[i + 1 :])
            return replace(est, probes=probes)
    return est


def loop_delay_s(cfg: LoopDelayConfig, est: DelayEstimator, t_s: float) -> float | None:
    """The windowed median of (G6) at autopilot time ``t_s``: over the last ``window`` probes
    answered, and the overdue ones sent after the newest answered one (pending for longer than
    the answered ones' median, counted with their age, a lower bound). A pending probe older than
    an answered one is lost or late, not a sign of delay. None before any answer."""
    probes = _live(cfg, est.probes, t_s)
    answered_at = [i for i, p in enumerate(probes) if p.delay_s is not None]
    if not answered_at:
        return None
    done = [d for p in probes if (d := p.delay_s) is not None][-cfg.window :]
    m0 = median(done)
    ages = [t_s - p.sent_ns * 1e-9 for p in probes[answered_at[-1] + 1 :]]
    return median((done + [a for a in ages if a > m0])[-cfg.window :])


def equivalent_latency_s(loop_delay: float, control_rate_hz: float) -> float:
    """(G7): the one-way latency of (G1) that a loop delay D stands for."""
    return max(0.0, 0.5 * (loop_delay - 0.5 / control_rate_hz))


@dataclass(frozen=True, slots=True)
class Governor:
    """The latency the schedule heads for (``target_s``) and the one the gains are scheduled for
    now (``scheduled_s``), both one-way; ``floor_s`` the configured latency (0 when measured)."""

    target_s: float
    scheduled_s: float
    floor_s: float
    t_s: float
    below_since_s: float | None = None
    below_peak_s: float = 0.0


def start(latency_s: float, floor_s: float, t_s: float) -> Governor:
    """The governor at the start-up schedule's latency."""
    return Governor(target_s=latency_s, scheduled_s=latency_s, floor_s=floor_s, t_s=t_s)


def _clip(cfg: LoopDelayConfig, g: Governor, x: float) -> float:
    return min(cfg.max_latency_s, max(g.floor_s, x))


def govern(
    cfg: LoopDelayConfig, g: Governor, t_s: float, latency_s: float | None
) -> tuple[Governor, str | None]:
    """One step at autopilot time ``t_s`` with the estimate ``latency_s`` (G7) (None: no news):
    the hysteresis of (G8), then the slew. Returns the state and, when the target moved, why."""
    dt = max(0.0, t_s - g.t_s)
    why = None
    if latency_s is not None:
        if latency_s > g.target_s + cfg.band_s:
            new = _clip(cfg, g, latency_s)
            if new != g.target_s:
                why = f"loop delay up: latency {latency_s:.3f} s, gains rescheduled for {new:.3f} s"
            g = replace(g, target_s=new, below_since_s=None, below_peak_s=0.0)
        elif latency_s < g.target_s - cfg.band_s:
            since = g.below_since_s if g.below_since_s is not None else t_s
            peak = max(g.below_peak_s, latency_s) if g.below_since_s is not None else latency_s
            g = replace(g, below_since_s=since, below_peak_s=peak)
            if t_s - since >= cfg.fall_hold_s:
                new = _clip(cfg, g, peak)
                if new != g.target_s:
                    why = f"loop delay down: latency {peak:.3f} s for {t_s - since:.1f} s, gains rescheduled for {new:.3f} s"
                g = replace(g, target_s=new, below_since_s=None, below_peak_s=0.0)
        else:
            g = replace(g, below_since_s=None, below_peak_s=0.0)
    step = cfg.slew_s_per_s * dt
    err = g.target_s - g.scheduled_s
    scheduled = g.target_s if abs(err) <= step else g.scheduled_s + (step if err > 0 else -step)
    return replace(g, scheduled_s=scheduled, t_s=t_s), why


@dataclass(frozen=True, slots=True)
class SwingDetector:
    """(G9) per rate axis (roll, pitch): the sign of the last command beyond the threshold and
    the times of the swings (from beyond one threshold to beyond the other) in the window."""

    signs: tuple[int, int] = (0, 0)
    swings_s: tuple[tuple[float, ...], tuple[float, ...]] = ((), ())


def swings(
    cfg: LoopDelayConfig, det: SwingDetector, t_s: float, rate_rad_s: tuple[float, float]
) -> tuple[SwingDetector, bool]:
    """(G9): one commanded roll/pitch rate sample; True when an axis has swung ``guard_swings``
    times within ``guard_window_s``: a loop near its stability limit, whose commands alternate at
    full amplitude about its crossover. A manoeuvre swings once or twice; noise never reaches the
    threshold. The history is cleared when it says so (fresh evidence for the next step)."""
    if cfg.guard_swings == 0:
        return det, False
    signs, hist = list(det.signs), [list(h) for h in det.swings_s]
    for i, r in enumerate(rate_rad_s):
        sign = 1 if r >= cfg.guard_rate_rad_s else (-1 if r <= -cfg.guard_rate_rad_s else 0)
        if sign != 0 and sign != signs[i]:
            if signs[i] != 0:
                hist[i].append(t_s)
            signs[i] = sign
        hist[i] = [t for t in hist[i] if t_s - t < cfg.guard_window_s]
    if any(len(h) >= cfg.guard_swings for h in hist):
        return SwingDetector(signs=(0, 0)), True
    return SwingDetector(signs=(signs[0], signs[1]), swings_s=(tuple(hist[0]), tuple(hist[1]))), False


def oscillation(cfg: LoopDelayConfig, g: Governor) -> tuple[Governor, str]:
    """(G9)'s action: the target latency ``guard_step_s`` higher (k3 lower, by (G2)), kept as the
    floor for the rest of the flight, so that the fall of (G8) cannot bring the gains back."""
    new = min(cfg.max_latency_s, g.target_s + cfg.guard_step_s)
    why = f"rate commands oscillate: gains rescheduled for {new:.3f} s"
    return replace(g, target_s=new, floor_s=max(g.floor_s, new), below_since_s=None, below_peak_s=0.0), why
