"""Tiny scalar helpers for the hot control path: plain floats, no numpy.

The flight core runs ~100 times a second in Python; numpy's per-call overhead on 3-vectors costs
ten times the arithmetic (docs/RESULTS.md, "Performance"), so the
controller works on tuples of floats and these helpers.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, TypeVar

Vec3 = tuple[float, float, float]
T = TypeVar("T")

_TWO_PI = 2.0 * math.pi


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % _TWO_PI - math.pi


def sat_d(x: float, width: float) -> float:
    """The paper's smooth saturation sat_D(x) = x / sqrt(x^2 + D^2), |sat_D| < 1 (used in (52)-(54))."""
    return x / math.sqrt(x * x + width * width)


def clamp(x: float, lo: float, hi: float) -> float:
    """Clamp x into [lo, hi]."""
    return lo if x < lo else hi if x > hi else x


def norm3(x: float, y: float, z: float) -> float:
    """Euclidean norm of a 3-vector given by components."""
    return math.sqrt(x * x + y * y + z * z)


def cap_norm3(v: Vec3, limit: float) -> tuple[Vec3, bool]:
    """Scale v down to norm ``limit`` if it is longer; returns (vector, was_capped)."""
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if n <= limit:
        return v, False
    s = limit / n
    return (v[0] * s, v[1] * s, v[2] * s), True


def lowpass_gain(dt_s: float, tau_s: float) -> float:
    """Exact discretisation of tau dy/dt + y = u under a zero-order hold: y += (u - y) * gain."""
    if tau_s <= 0.0:
        return 1.0
    return 1.0 - math.exp(-dt_s / tau_s)


def rotation_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, ...]:
    """R_B^I = Rz(psi) Ry(theta) Rx(phi) as a row-major 9-tuple (R11, R12, ..., R33).

    Maps FRD body vectors into NED (docs/PAPER-MAP.md, section 1). Its third column is R3, the body
    down-axis in NED; its third row is the h_c row of (5).
    """
    sf, cf = math.sin(roll_rad), math.cos(roll_rad)
    st, ct = math.sin(pitch_rad), math.cos(pitch_rad)
    sp, cp = math.sin(yaw_rad), math.cos(yaw_rad)
    return (
        cp * ct,
        cp * st * sf - sp * cf,
        cp * st * cf + sp * sf,
        sp * ct,
        sp * st * sf + cp * cf,
        sp * st * cf - cp * sf,
        -st,
        ct * sf,
        ct * cf,
    )


def all_finite(values: tuple[float, ...]) -> bool:
    """True when every element is a finite float (NaN/inf refuse the input)."""
    return all(math.isfinite(v) for v in values)


def frozen_maker(cls: type[T], *, keywords: bool = False) -> Callable[..., T]:
    """A constructor for a frozen, slotted dataclass that skips its generated __init__.

    The frozen __init__ assigns every field through object.__setattr__ (about 0.18 us a field
    here). This builds the very same object for a fraction of that: the fields are stored into an
    instance of a plain twin class with the same ``__slots__`` (ordinary slot stores, which the
    interpreter specialises), whose ``__class__`` is then set to ``cls`` (the layouts are identical,
    so Python allows the assignment). For a class the twin cannot mirror (slots inherited from a
    base) the slots are set through their member descriptors instead. Used for the state objects
    rebuilt on every 100 Hz step. No validation runs: only for classes without __post_init__.

    Positional by default; ``keywords=True`` makes every field a required keyword-only argument
    (``make(t_s=..., phase=...)``: no order to get wrong, a missing or misspelt field is a TypeError).
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    names = [f.name for f in dataclasses.fields(cls)]
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__} validates in __post_init__: build it normally")
    slots = getattr(cls, "__slots__", ())
    twin_ok = cls.__bases__ == (object,) and set(names) <= set(slots) and "__dict__" not in slots
    env: dict[str, Any] = {"_new": object.__new__, "_cls": cls}
    params = names if keywords else [f"a{i}" for i in range(len(names))]
    args = ("*, " if keywords and params else "") + ", ".join(params)
    if twin_ok:
        env["_twin"] = type(f"_{cls.__name__}Twin", (), {"__slots__": tuple(slots)})
        body = "".join(f"    _o.{n} = {a}\n" for n, a in zip(names, params, strict=True))
        body = f"    _o = _new(_twin)\n{body}    _o.__class__ = _cls\n"
    else:
        env.update({f"_s{i}": getattr(cls, n).__set__ for i, n in enumerate(names)})
        body = "".join(f"    _s{i}(_o, {a})\n" for i, a in enumerate(params))
        body = f"    _o = _new(_cls)\n{body}"
    exec(f"def make({args}):\n{body}    return _o\n", env)
    make: Callable[..., T] = env["make"]
    return make


class _Keep:
    """The default of a :func:`frozen_replacer` keyword: keep the source object's value."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "<keep>"


_KEEP = _Keep()


def frozen_replacer(cls: type[T]) -> Callable[..., T]:
    """``dataclasses.replace`` for one frozen, slotted dataclass, at a fraction of its cost.

    ``evolve = frozen_replacer(InputState)``; ``evolve(s, t_s=1.0)`` builds the same object as
    ``dataclasses.replace(s, t_s=1.0)``: every field keyword-only, defaulting to the source's value.
    ``replace`` walks ``fields()`` and calls the frozen ``__init__`` with every field as a keyword
    (a dict call past 15 keywords, then ``object.__setattr__`` per field); this stores the fields as
    :func:`frozen_maker` does. An unknown field is a TypeError, as with ``replace``. For the state
    folded once per received message (companion/inputs.py). Same limits as :func:`frozen_maker`:
    no ``__post_init__``, and every field an ``__init__`` field.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    fields = dataclasses.fields(cls)
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__} validates in __post_init__: use dataclasses.replace")
    if not all(f.init for f in fields):
        raise TypeError(f"{cls.__name__} has fields outside __init__: use dataclasses.replace")
    names = [f.name for f in fields]
    make = frozen_maker(cls)
    env: dict[str, Any] = {"_make": make, "_K": _KEEP}
    params = ", ".join(f"{n}=_K" for n in names)
    values = ", ".join(f"_src.{n} if {n} is _K else {n}" for n in names)
    exec(f"def evolve(_src, /, *, {params}):\n    return _make({values})\n", env)
    evolve: Callable[..., T] = env["evolve"]
    return evolve
