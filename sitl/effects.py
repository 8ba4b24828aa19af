"""What a pure core of the SITL asks its shell to do besides replying (pure data).

The commander (sitl/autopilot.py), the protocol services (sitl/paramservice.py,
sitl/commandservice.py) and the router (sitl/router.py) return these instead of acting: an
:class:`Event` goes into the truth log's events.jsonl, an :class:`Announcement` goes out as STATUSTEXT on the links that
have heard a ground station.  A ``BAD_INPUT`` event (:func:`bad_input`) is also counted by
``what`` in the STOP event's ``bad_input`` table.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any


@dataclass(frozen=True, slots=True)
class Event:
    """A log event (events.jsonl): ``kind`` plus fields."""

    kind: str
    data: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))


@dataclass(frozen=True, slots=True)
class Announcement:
    """A STATUSTEXT to send (MAV_SEVERITY, text <= 50 chars)."""

    severity: int
    text: str


#: One effect of a service, in the order the shell must carry them out.
Effect = Event | Announcement

#: The kind of the event that records a refused or unusable input.
BAD_INPUT = "BAD_INPUT"


def event(kind: str, **data: Any) -> Event:
    """An :class:`Event` of ``kind`` with ``data`` as its fields (in that order)."""
    return Event(kind, MappingProxyType(data))


def bad_input(what: str, **data: Any) -> Event:
    """A ``BAD_INPUT`` event: ``what`` was refused (counted by ``what``), with ``data``."""
    return event(BAD_INPUT, what=what, **data)
