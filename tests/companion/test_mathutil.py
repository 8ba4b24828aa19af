"""companion.mathutil.frozen_maker: the fast constructors build the very objects __init__ builds."""

from __future__ import annotations

import dataclasses
import pickle

import pytest

from companion.flight import FlightDiag, FlightState
from companion.mathutil import frozen_maker


def _values(cls: type) -> dict[str, object]:
    return {f.name: float(i) for i, f in enumerate(dataclasses.fields(cls))}


@pytest.mark.parametrize("cls", [FlightState, FlightDiag])
def test_keyword_and_positional_makers_equal_the_dataclass_init(cls):
    kw = _values(cls)
    ref = cls(**kw)
    by_kw = frozen_maker(cls, keywords=True)(**kw)
    by_pos = frozen_maker(cls)(*kw.values())
    for obj in (by_kw, by_pos):
        assert type(obj) is cls and obj == ref and hash(repr(obj)) == hash(repr(ref))
        assert pickle.loads(pickle.dumps(obj)) == ref
        with pytest.raises(dataclasses.FrozenInstanceError):
            obj.t_s = 1.0  # type: ignore[misc]
        assert dataclasses.replace(obj, t_s=9.0).t_s == 9.0


def test_a_keyword_maker_refuses_a_missing_or_unknown_field():
    make = frozen_maker(FlightDiag, keywords=True)
    kw = _values(FlightDiag)
    del kw["thrust_n"]
    with pytest.raises(TypeError, match="thrust_n"):
        make(**kw)
    with pytest.raises(TypeError, match="thrust"):
        make(**kw, thrust=1.0)


def test_a_slotted_subclass_falls_back_to_the_slot_descriptors():
    @dataclasses.dataclass(frozen=True, slots=True)
    class Base:
        a: float

    @dataclasses.dataclass(frozen=True, slots=True)
    class Child(Base):
        b: float

    obj = frozen_maker(Child, keywords=True)(a=1.0, b=2.0)
    assert type(obj) is Child and obj == Child(1.0, 2.0)
