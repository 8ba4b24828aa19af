"""missionfile.fields_from: a dataclass from the same-named fields of other objects."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import pytest

from missionfile import fields_from


@dataclass(frozen=True, slots=True)
class Target:
    mass_kg: float
    gravity_m_s2: float
    rotor_max_n: float
    note: str = "default"
    derived: float = field(init=False, default=0.0)


@dataclass(frozen=True)
class Vehicle:
    mass_kg: float = 1.1
    gravity_m_s2: float = 1.0  # the first source that has a name wins
    arm_length_m: float = 0.2


@dataclass(frozen=True)
class World:
    gravity_m_s2: float = 9.8


def test_fields_come_by_name_from_the_first_source_that_has_them_unless_given() -> None:
    t = fields_from(Target, World(), Vehicle(), rotor_max_n=5.0)
    assert t == Target(mass_kg=1.1, gravity_m_s2=9.8, rotor_max_n=5.0)
    assert t.note == "default"  # found nowhere: its default
    assert fields_from(Target, Vehicle(), rotor_max_n=5.0, note="given").gravity_m_s2 == 1.0


def test_with_one_source_of_its_own_type_it_is_replace() -> None:
    t = Target(1.0, 9.8, 4.0, "x")
    assert fields_from(Target, t, note="y") == dataclasses.replace(t, note="y")


def test_what_cls_would_refuse_is_refused() -> None:
    with pytest.raises(TypeError):
        fields_from(Target, Vehicle(), rotor_max_n=1.0, no_such_field=2.0)
    with pytest.raises(TypeError):  # rotor_max_n found nowhere and has no default
        fields_from(Target, Vehicle())
