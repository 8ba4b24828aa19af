"""missionfile.checks: the range checks of the typed configs, at and around their bounds."""

from __future__ import annotations

import math

import pytest

from missionfile import checks


@pytest.mark.parametrize(
    ("check", "good", "bad", "message"),
    [
        (checks.positive, [1e-12, 1.0, math.inf], [0.0, -1.0, math.nan], "x must be > 0"),
        (checks.non_negative, [0.0, 2.0, math.inf], [-1e-12, math.nan], "x must be >= 0"),
    ],
)
def test_one_sided_checks_take_the_bound_as_written_and_refuse_nan(check, good, bad, message):
    for v in good:
        check("x", v)
    for v in bad:
        with pytest.raises(ValueError, match=rf"^{message} \(got {v}\)$"):
            check("x", v)
    with pytest.raises(ValueError, match="x must be"):
        check("x", math.inf, finite=True)


def test_intervals_are_open_unless_the_upper_bound_is_closed():
    checks.in_interval("tilt_max_deg", 45.0, 0.0, 90.0)
    for v in (0.0, 90.0, math.nan):
        with pytest.raises(ValueError, match=rf"^tilt_max_deg must be in \(0, 90\) \(got {v}\)$"):
            checks.in_interval("tilt_max_deg", v, 0.0, 90.0)
    checks.in_interval("f", 1.0, 0.0, 1.0, high_closed=True)
    with pytest.raises(ValueError, match=r"^f must be in \(0, 1\] \(got 1.5\)$"):
        checks.in_interval("f", 1.5, 0.0, 1.0, high_closed=True)


def test_field_checks_name_the_first_bad_field():
    class C:
        a, b, c = 1.0, -1.0, -2.0

    checks.positive_fields(C(), "a")
    with pytest.raises(ValueError, match=r"^b must be > 0"):
        checks.positive_fields(C(), "a", "b", "c")
    with pytest.raises(ValueError, match=r"^b must be >= 0"):
        checks.non_negative_fields(C(), "a", "b", "c")
