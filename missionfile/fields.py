"""Build a dataclass from the same-named fields of other objects (pure).

Configs are bound once from the mission file and then carried into narrower dataclasses: the
hot-path constants of the physics from ``[vehicle]`` and ``[world]``, a campaign's flight from a
fault row, a state with one field changed.  :func:`fields_from` spells that out once: every
init field of the target is taken by name from the first source that has it, unless given.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

T = TypeVar("T")

_ABSENT = object()


_INIT_FIELDS: dict[type[Any], tuple[str, ...]] = {}


def _init_fields(cls: type[Any]) -> tuple[str, ...]:
    names = _INIT_FIELDS.get(cls)
    if names is None:
        names = _INIT_FIELDS[cls] = tuple(f.name for f in dataclasses.fields(cls) if f.init)
    return names


def fields_from(cls: type[T], *sources: object, **values: Any) -> T:
    """``cls(...)`` with each init field ``values[name]`` if given, else the attribute ``name``
    of the first of ``sources`` that has one, else the field's default.

    Like ``dataclasses.replace(source, **values)`` when the one source is a ``cls`` itself (and
    about twice as fast: no re-validation of the arguments), but the sources may be of any
    type.  A ``values`` key that is no init field of ``cls`` raises ``TypeError``, as
    ``cls(...)`` does, and so does a field without a default found nowhere.
    """
    kw: dict[str, Any] = {}
    for name in _init_fields(cls):
        if name in values:
            continue
        for src in sources:
            value = getattr(src, name, _ABSENT)
            if value is not _ABSENT:
                kw[name] = value
                break
    return cls(**kw, **values)
