"""Bind TOML tables to frozen dataclasses, refusing unknown keys and bad values."""

from __future__ import annotations

import dataclasses
import enum
import math
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


class MissionFileError(ValueError):
    """A mission file, or one of its keys, cannot be used.

    The message always names the file and the dotted key, e.g.
    ``missions/paper.toml: [vehicle] mass_kg: must be > 0 (got -1.0)``.
    """

    def __init__(self, source: str, key: str, reason: str) -> None:
        self.source = source
        self.key = key
        self.reason = reason
        where = f"{source}: {key}: " if key else f"{source}: "
        super().__init__(where + reason)


@dataclass(frozen=True, slots=True)
class Mission:
    """A parsed mission file: its source name and its raw TOML document."""

    source: str
    doc: dict[str, Any]

    def table(self, dotted: str) -> dict[str, Any]:
        """The raw table at ``dotted`` (e.g. ``"companion.homing"``), or ``{}``."""
        node: Any = self.doc
        for part in dotted.split("."):
            if not isinstance(node, dict) or part not in node:
                return {}
            node = node[part]
        if not isinstance(node, dict):
            raise MissionFileError(self.source, dotted, "must be a table")
        return node

    def has(self, dotted: str) -> bool:
        node: Any = self.doc
        for part in dotted.split("."):
            if not isinstance(node, dict) or part not in node:
                return False
            node = node[part]
        return True


def load(path: str | Path) -> Mission:
    """Read and parse a mission file; a missing or malformed file names itself."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionFileError(str(p), "", "mission file not found") from None
    except OSError as exc:
        raise MissionFileError(str(p), "", f"cannot read: {exc.strerror}") from None
    return loads(text, source=str(p))


def loads(text: str, source: str = "<string>") -> Mission:
    """Parse mission TOML text (``source`` names it in errors)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionFileError(source, "", f"not valid TOML: {exc}") from None
    return Mission(source=source, doc=doc)


def bind(mission: Mission | None, table: str, cls: type[T], *, allow: frozenset[str] = frozenset()) -> T:
    """Build ``cls`` (a dataclass) from ``mission``'s table ``table``.

    Missing keys take the dataclass defaults; a field without a default must be
    present.  Unknown keys are refused, except those listed in ``allow`` (the
    names of sub-tables that another binder reads).  A ``ValueError`` raised by
    the dataclass's ``__post_init__`` becomes a :class:`MissionFileError` for
    that table.  ``mission=None`` gives the defaults.
    """
    if mission is None:
        mission = Mission(source="<defaults>", doc={})
    raw = mission.table(table)
    return _build(cls, raw, mission.source, f"[{table}]", allow)


def _build(cls: type[T], raw: dict[str, Any], source: str, where: str, allow: frozenset[str]) -> T:
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in raw:
        if key not in fields and key not in allow:
            known = ", ".join(sorted({*fields, *allow}))
            raise MissionFileError(source, f"{where} {key}", f"unknown key (known keys: {known})")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        if name not in raw:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise MissionFileError(source, f"{where} {name}", "missing key")
            continue
        kwargs[name] = _coerce(hints[name], raw[name], source, f"{where} {name}", allow_sub=frozenset())
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise MissionFileError(source, where, str(exc)) from None


def _coerce(tp: Any, value: Any, source: str, key: str, allow_sub: frozenset[str]) -> Any:  # noqa: C901 (complexity 26: to be split, issue 13)
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(arg, value, source, key, allow_sub)
            except MissionFileError as exc:
                errors.append(exc.reason)
        raise MissionFileError(source, key, " or ".join(errors))
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise MissionFileError(source, key, "must be a table")
        return _build(tp, value, source, key, allow_sub)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        choices = [str(m.value) for m in tp]
        if isinstance(value, str):
            for m in tp:
                if str(m.value) == value or m.name.lower() == value.lower():
                    return m
        raise MissionFileError(source, key, f"must be one of {choices} (got {value!r})")
    if tp is bool:
        if not isinstance(value, bool):
            raise MissionFileError(source, key, f"must be true or false (got {value!r})")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise MissionFileError(source, key, f"must be an integer (got {value!r})")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise MissionFileError(source, key, f"must be a number (got {value!r})")
        if not math.isfinite(value):
            raise MissionFileError(source, key, f"must be finite (got {value!r})")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise MissionFileError(source, key, f"must be a string (got {value!r})")
        return value
    if origin is tuple:
        if not isinstance(value, list):
            raise MissionFileError(source, key, f"must be an array (got {value!r})")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, source, f"{key}[{i}]", allow_sub) for i, v in enumerate(value))
        if len(value) != len(args):
            raise MissionFileError(source, key, f"must have {len(args)} elements (got {len(value)})")
        return tuple(
            _coerce(a, v, source, f"{key}[{i}]", allow_sub) for i, (a, v) in enumerate(zip(args, value))
        )
    if tp is Any:
        return value
    raise TypeError(f"{key}: unsupported field type {tp!r}")
