"""Range checks for the typed configs' ``__post_init__``: one wording for every refusal.

Each check raises ``ValueError`` naming the key and the value it got (``tilt_max_deg must be in
(0, 180) (got 0.0)``); :func:`missionfile.bind` turns that into a ``MissionFileError`` naming the
mission file and the table. A NaN never passes a check (every comparison with it is false); an
infinity passes the one-sided checks unless ``finite=True``.
"""

from __future__ import annotations

import math


def positive(name: str, value: float, *, finite: bool = False) -> None:
    """``value > 0`` (and finite, if asked)."""
    if not (value > 0.0 and (not finite or math.isfinite(value))):
        raise ValueError(f"{name} must be > 0 (got {value})")


def non_negative(name: str, value: float, *, finite: bool = False) -> None:
    """``value >= 0`` (and finite, if asked)."""
    if not (value >= 0.0 and (not finite or math.isfinite(value))):
        raise ValueError(f"{name} must be >= 0 (got {value})")


def in_interval(name: str, value: float, low: float, high: float, *, high_closed: bool = False) -> None:
    """``low < value < high``, or ``low < value <= high`` with ``high_closed``."""
    ok = low < value <= high if high_closed else low < value < high
    if not ok:
        raise ValueError(f"{name} must be in ({low:g}, {high:g}{']' if high_closed else ')'} (got {value})")


def positive_fields(obj: object, *names: str, finite: bool = False) -> None:
    """:func:`positive` for each of ``obj``'s fields ``names``."""
    for name in names:
        positive(name, getattr(obj, name), finite=finite)


def non_negative_fields(obj: object, *names: str, finite: bool = False) -> None:
    """:func:`non_negative` for each of ``obj``'s fields ``names``."""
    for name in names:
        non_negative(name, getattr(obj, name), finite=finite)
