"""missionfile: TOML tables bind to frozen dataclasses; bad input names the file and the key."""

import enum
from dataclasses import dataclass, field

import pytest

from missionfile import MissionFileError, bind, load, loads


class Kind(enum.Enum):
    OFF = "off"
    CONSTANT = "constant"


@dataclass(frozen=True, slots=True)
class Inner:
    gain: float = 1.0


@dataclass(frozen=True, slots=True)
class Cfg:
    mass_kg: float = 1.1
    count: int = 3
    kind: Kind = Kind.OFF
    vec: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inner: Inner = field(default_factory=Inner)

    def __post_init__(self) -> None:
        if self.mass_kg <= 0:
            raise ValueError(f"mass_kg must be > 0 (got {self.mass_kg})")


def test_defaults_when_table_absent():
    assert bind(loads("", "m.toml"), "vehicle", Cfg) == Cfg()


def test_values_are_typed():
    m = loads('[v]\nmass_kg = 2\nkind = "constant"\nvec = [1, 2, 3]\n[v.inner]\ngain = 4.5\n', "m.toml")
    c = bind(m, "v", Cfg)
    assert c.mass_kg == 2.0 and isinstance(c.mass_kg, float)
    assert c.kind is Kind.CONSTANT
    assert c.vec == (1.0, 2.0, 3.0)
    assert c.inner.gain == 4.5


@pytest.mark.parametrize(
    ("text", "key", "reason"),
    [
        ("[v]\nmas_kg = 1", "[v] mas_kg", "unknown key"),
        ('[v]\nmass_kg = "heavy"', "[v] mass_kg", "must be a number"),
        ("[v]\nmass_kg = nan", "[v] mass_kg", "must be finite"),
        ("[v]\ncount = 1.5", "[v] count", "must be an integer"),
        ('[v]\nkind = "sometimes"', "[v] kind", "must be one of"),
        ("[v]\nvec = [1, 2]", "[v] vec", "must have 3 elements"),
        ("[v]\nmass_kg = -1", "[v]", "mass_kg must be > 0"),
        ("[v.inner]\ngian = 1", "[v] inner gian", "unknown key"),
    ],
)
def test_bad_values_name_file_key_and_reason(text, key, reason):
    with pytest.raises(MissionFileError) as err:
        bind(loads(text, "missions/x.toml"), "v", Cfg)
    assert err.value.source == "missions/x.toml"
    assert err.value.key == key
    assert reason in str(err.value)
    assert str(err.value).startswith("missions/x.toml: ")


def test_subtables_read_by_others_can_be_allowed():
    m = loads("[companion]\ncontroller = 1\n[companion.homing]\nk1 = 1\n", "m.toml")

    @dataclass(frozen=True, slots=True)
    class Top:
        controller: int = 0

    assert bind(m, "companion", Top, allow=frozenset({"homing"})).controller == 1
    with pytest.raises(MissionFileError, match="homing"):
        bind(m, "companion", Top)


def test_missing_required_key():
    @dataclass(frozen=True, slots=True)
    class Req:
        must: float

    with pytest.raises(MissionFileError, match=r"\[t\] must: missing key"):
        bind(loads("[t]\n", "m.toml"), "t", Req)


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(MissionFileError, match=r"nope\.toml: mission file not found"):
        load(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[v\n")
    with pytest.raises(MissionFileError, match=r"bad\.toml: not valid TOML"):
        load(bad)
