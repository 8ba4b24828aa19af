"""companion.mathutil.frozen_maker and frozen_replacer: the fast constructors build the very objects
__init__ and dataclasses.replace build."""

from __future__ import annotations

import dataclasses
import pickle

import pytest

from companion.flight import FlightDiag, FlightState
from companion.inputs import Fix, InputState
from companion.mathutil import frozen_maker, frozen_replacer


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


@pytest.mark.parametrize("cls", [InputState, FlightState, FlightDiag])
def test_the_replacer_builds_what_dataclasses_replace_builds(cls):
    src = cls(**_values(cls)) if cls is not InputState else InputState()
    evolve = frozen_replacer(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    changes = [{}, *({n: (i, "x")} for i, n in enumerate(names)), {n: 7.5 for n in names[::3]}]
    for change in changes:
        got, ref = evolve(src, **change), dataclasses.replace(src, **change)
        assert type(got) is cls and got == ref and repr(got) == repr(ref)
        assert pickle.loads(pickle.dumps(got)) == ref
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(got, names[0], 1.0)
    assert evolve(src) is not src and evolve(src) == src  # a new object, as replace gives


def test_the_replacer_keeps_shared_values_and_refuses_unknown_or_positional_fields():
    fix = Fix(t_s=1.0, lat_deg=45.0, lon_deg=5.0, alt_amsl_m=300.0, v_ned_m_s=(0.0, 0.0, 0.0))
    src = InputState(vehicle_fix=fix)
    evolve = frozen_replacer(InputState)
    assert evolve(src, t_s=2.0).vehicle_fix is fix  # the same value object, as replace keeps it
    with pytest.raises(TypeError, match="tilt"):
        evolve(src, tilt=1.0)
    with pytest.raises(TypeError):
        evolve(src, 1.0)  # every field is keyword-only


def test_the_replacer_refuses_classes_it_cannot_mirror():
    @dataclasses.dataclass(frozen=True, slots=True)
    class Checked:
        a: float

        def __post_init__(self) -> None:
            if self.a < 0:
                raise ValueError("a < 0")

    @dataclasses.dataclass(frozen=True, slots=True)
    class Derived:
        a: float
        b: float = dataclasses.field(init=False, default=0.0)

    for cls in (Checked, Derived):
        with pytest.raises(TypeError, match=r"dataclasses\.replace"):
            frozen_replacer(cls)
    with pytest.raises(TypeError, match="not a dataclass"):
        frozen_replacer(int)
