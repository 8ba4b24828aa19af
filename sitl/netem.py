"""Link impairment (delay, jitter, loss, duplication, reordering) in SIMULATED time.

Like Linux ``netem``, but on the SITL's sim clock, so that a lockstep run with latency or loss is
still byte-reproducible: every datagram's fate is drawn from a seeded stream (one per link and
direction, seeded from the mission seed) in the order the datagrams pass, and the held
datagrams are released when the sim clock reaches their delivery time, never on the wall clock.

Applied by the SITL on both directions of the offboard link (and of the platform's own link when
it has one, docs/CONTRACTS.md "Lockstep"):

- outgoing: a datagram the SITL sends at sim time ``t`` is handed to the socket at the first
  moment the sim clock reads ``>= t + delay`` (in lockstep, at a tick boundary);
- incoming: a datagram that arrives while the sim clock reads ``t`` is acted on at the first tick
  with sim time ``>= t + delay``.

The model of one datagram (:func:`fate`) is pure: lost with ``loss_probability``; otherwise
delivered after ``latency_s + jitter`` (jitter uniform in ``[-jitter_s, +jitter_s]``, the delay
clipped at 0, so jitter alone reorders some datagrams as netem's does); with
``duplicate_probability`` a second copy follows with its own jitter; with
``reorder_probability`` the datagram is held back ``reorder_hold_s`` more, so that those sent
after it overtake it.  Times are integer microseconds.

:class:`NetemQueue` (pure) holds the datagrams in flight ordered by (delivery time, order of
submission); :class:`NetemPath` is the thin shell that owns one RNG stream and one queue.
"""

from __future__ import annotations

import bisect
import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Uniform draws consumed per datagram, whatever its fate (keeps the stream aligned).
UNIFORMS_PER_DATAGRAM = 5


def _check(cond: bool, key: str, reason: str) -> None:
    if not cond:
        raise ValueError(f"{key}: {reason}")


@dataclass(frozen=True, slots=True)
class NetemConfig:
    """The ``[link]`` impairment keys (one-way, applied on each direction alike).

    - ``latency_s``: one-way delay, s (>= 0, at most 10).
    - ``jitter_s``: the delay varies uniformly by +- this much, s (>= 0, at most 10).
    - ``loss_probability``: probability that a datagram is lost, in [0, 1].
    - ``duplicate_probability``: probability that a datagram arrives twice, in [0, 1].
    - ``reorder_probability``: probability that a datagram is held back ``reorder_hold_s`` more
      (datagrams sent after it overtake it), in [0, 1].
    - ``reorder_hold_s``: how long a reordered datagram is held back, s (default 15 ms: more
      than one 100 Hz tick, so the next tick's datagrams pass it).
    - ``latency_steps``: a latency schedule ``[[t_s, latency_s], ...]``: from sim time ``t_s`` on
      (times strictly increasing, >= 0) a datagram submitted is delayed ``latency_s`` (in [0, 10])
      instead of ``latency_s`` (:func:`latency_at`); a step down lets later datagrams overtake.
    """

    latency_s: float = 0.0
    jitter_s: float = 0.0
    loss_probability: float = 0.0
    duplicate_probability: float = 0.0
    reorder_probability: float = 0.0
    reorder_hold_s: float = 0.015
    latency_steps: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        _check_steps(self.latency_steps)
        for key in ("latency_s", "jitter_s", "reorder_hold_s"):
            value = getattr(self, key)
            _check(
                isinstance(value, (int, float)) and math.isfinite(value) and 0.0 <= value <= 10.0,
                key,
                f"must be a time in [0, 10] s (got {value!r})",
            )
        for key in ("loss_probability", "duplicate_probability", "reorder_probability"):
            value = getattr(self, key)
            _check(
                isinstance(value, (int, float)) and math.isfinite(value) and 0.0 <= value <= 1.0,
                key,
                f"must be a probability in [0, 1] (got {value!r})",
            )

    @property
    def active(self) -> bool:
        """False when the link is perfect (the SITL then bypasses the model entirely)."""
        return bool(
            self.latency_s
            or self.latency_steps
            or self.jitter_s
            or self.loss_probability
            or self.duplicate_probability
            or self.reorder_probability
        )


def _check_steps(steps: tuple[tuple[float, float], ...]) -> None:
    last = -1.0
    for i, step in enumerate(steps):
        key = f"latency_steps[{i}]"
        _check(len(step) == 2, key, f"must be [t_s, latency_s] (got {step!r})")
        t, lat = step
        _check(math.isfinite(t) and t > last, key, f"t_s must be >= 0 and after the step before (got {t!r})")
        _check(
            math.isfinite(lat) and 0.0 <= lat <= 10.0, key, f"latency_s must be in [0, 10] s (got {lat!r})"
        )
        last = t


def latency_at(cfg: NetemConfig, now_us: int) -> float:
    """The one-way latency of a datagram submitted at sim time ``now_us``: ``latency_s`` before
    the first of ``latency_steps``, then the latest step's."""
    lat = cfg.latency_s
    for t_s, step_lat in cfg.latency_steps:
        if now_us < round(t_s * 1e6):
            break
        lat = step_lat
    return lat


#: The ``[link]`` keys that belong to :class:`NetemConfig` (the rest are the sockets').
NETEM_KEYS = frozenset(NetemConfig.__dataclass_fields__)


class Direction(enum.IntEnum):
    """Which way a datagram travels, seen from the SITL."""

    OUT = 0  # SITL -> peer
    IN = 1  # peer -> SITL


@dataclass(frozen=True, slots=True)
class Fate:
    """What happens to one datagram: one delay per delivered copy (empty: lost)."""

    delays_us: tuple[int, ...]

    @property
    def lost(self) -> bool:
        return not self.delays_us


def _delay_us(cfg: NetemConfig, latency_s: float, u_jitter: float, held: bool) -> int:
    d = latency_s + cfg.jitter_s * (2.0 * u_jitter - 1.0)
    if held:
        d += cfg.reorder_hold_s
    return max(0, round(d * 1e6))


def fate(cfg: NetemConfig, u: Sequence[float], now_us: int = 0) -> Fate:
    """The fate of one datagram submitted at sim time ``now_us`` from
    :data:`UNIFORMS_PER_DATAGRAM` uniforms in [0, 1).

    ``u[0]`` loss, ``u[1]`` duplication, ``u[2]`` reordering, ``u[3]`` / ``u[4]`` the jitter
    of the first / second copy.
    """
    if u[0] < cfg.loss_probability:
        return Fate(())
    held = u[2] < cfg.reorder_probability
    lat = latency_at(cfg, now_us)
    first = _delay_us(cfg, lat, u[3], held)
    if u[1] < cfg.duplicate_probability:
        return Fate((first, _delay_us(cfg, lat, u[4], held)))
    return Fate((first,))


@dataclass(frozen=True, slots=True)
class Held:
    """A datagram in flight: due at ``deliver_us``; ``order`` breaks ties (submission order)."""

    deliver_us: int
    order: int
    payload: Any
    tag: Any = None

    @property
    def key(self) -> tuple[int, int]:
        return (self.deliver_us, self.order)


@dataclass(frozen=True, slots=True)
class NetemQueue:
    """Datagrams in flight, sorted by (delivery time, submission order)."""

    items: tuple[Held, ...] = ()
    next_order: int = 0


def enqueue(q: NetemQueue, now_us: int, f: Fate, payload: Any, tag: Any = None) -> NetemQueue:
    """``payload`` submitted at sim time ``now_us`` with fate ``f`` (a lost one leaves no trace)."""
    items = list(q.items)
    keys = [h.key for h in items]
    order = q.next_order
    for d in f.delays_us:
        h = Held(now_us + d, order, payload, tag)
        i = bisect.bisect_right(keys, h.key)
        items.insert(i, h)
        keys.insert(i, h.key)
        order += 1
    return NetemQueue(tuple(items), order)


def release(q: NetemQueue, now_us: int) -> tuple[NetemQueue, tuple[Held, ...]]:
    """The datagrams due at sim time ``now_us`` (in delivery order) and the queue without them."""
    items = q.items
    n = 0
    while n < len(items) and items[n].deliver_us <= now_us:
        n += 1
    if n == 0:
        return q, ()
    return NetemQueue(items[n:], q.next_order), items[:n]


@dataclass(slots=True)
class NetemCounters:
    """What the model did on one path (mutable: owned by its path)."""

    submitted: int = 0
    lost: int = 0
    duplicated: int = 0
    delivered: int = 0

    def as_dict(self) -> dict[str, int]:
        return {
            "submitted": self.submitted,
            "lost": self.lost,
            "duplicated": self.duplicated,
            "delivered": self.delivered,
        }


class NetemPath:
    """One direction of one link: a seeded RNG stream and the queue of datagrams in flight.

    The imperative shell of the model: :meth:`submit` draws the datagram's fate, :meth:`due`
    hands back what the sim clock has reached.  ``stream`` distinguishes the links (0 the
    offboard link, 1 the platform link).
    """

    def __init__(self, cfg: NetemConfig, seed: int, stream: int, direction: Direction) -> None:
        self.cfg = cfg
        self._rng = np.random.default_rng([seed, 0x6E6574, stream, int(direction)])
        self._q = NetemQueue()
        self.counters = NetemCounters()

    def submit(self, now_us: int, payload: Any, tag: Any = None) -> None:
        f = fate(self.cfg, self._rng.random(UNIFORMS_PER_DATAGRAM).tolist(), now_us)
        self.counters.submitted += 1
        if f.lost:
            self.counters.lost += 1
        elif len(f.delays_us) > 1:
            self.counters.duplicated += 1
        self._q = enqueue(self._q, now_us, f, payload, tag)

    def due(self, now_us: int) -> tuple[Held, ...]:
        if not self._q.items or self._q.items[0].deliver_us > now_us:
            return ()
        self._q, out = release(self._q, now_us)
        self.counters.delivered += len(out)
        return out

    @property
    def in_flight(self) -> int:
        return len(self._q.items)
