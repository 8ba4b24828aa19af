"""Campaign statistics against independent references (scipy's own Wilson interval, a root find)."""

from __future__ import annotations

import pytest
from scipy import optimize, stats

from missions.stats import mann_whitney, quantiles, wilson_interval


@pytest.mark.parametrize(
    ("k", "n"), [(0, 1), (1, 1), (0, 10), (3, 10), (10, 10), (99, 100), (100, 100), (57, 173)]
)
def test_wilson_interval_matches_scipy(k, n):
    ref = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(ref.low, abs=1e-12)
    assert hi == pytest.approx(ref.high, abs=1e-12)


@pytest.mark.parametrize(("k", "n", "conf"), [(3, 10, 0.95), (45, 50, 0.9), (7, 20, 0.99)])
def test_wilson_bounds_are_the_roots_of_the_score_test(k, n, conf):
    """The interval is every p with |k/n - p| <= z sqrt(p (1 - p) / n): its ends are the roots."""
    z = stats.norm.ppf(0.5 + conf / 2)
    phat = k / n

    def g(p):
        return (phat - p) ** 2 - z * z * p * (1 - p) / n

    lo_ref = optimize.brentq(g, 1e-15, phat) if k > 0 else 0.0
    hi_ref = optimize.brentq(g, phat, 1 - 1e-15) if k < n else 1.0
    lo, hi = wilson_interval(k, n, conf)
    assert lo == pytest.approx(lo_ref, abs=1e-9)
    assert hi == pytest.approx(hi_ref, abs=1e-9)


def test_wilson_of_99_in_100_excludes_the_aim_only_when_it_should():
    lo, hi = wilson_interval(99, 100)
    assert 0.94 < lo < 0.95 and hi > 0.99  # 99/100 does not prove >= 99 %: the lower end is 94.6 %


def test_wilson_refuses_impossible_counts():
    with pytest.raises(ValueError):
        wilson_interval(5, 4)
    with pytest.raises(ValueError):
        wilson_interval(1, 2, confidence=1.0)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_quantiles_skip_missing_values():
    q = quantiles([1.0, None, 3.0, 2.0, float("nan"), 4.0])
    assert q.n == 4 and q.median == 2.5 and q.max == 4.0
    assert q.p95 == pytest.approx(3.85)  # linear interpolation: 3 + 0.85 (4 - 3)
    assert quantiles([None]).median is None


def test_mann_whitney_is_scipys_two_sided_test():
    a = [0.01, 0.02, 0.015, 0.03, 0.012]
    b = [0.05, 0.04, 0.06, 0.02, 0.07, None]
    r = mann_whitney(a, b)
    ref = stats.mannwhitneyu(a, [x for x in b if x is not None], alternative="two-sided")
    assert (r.n_a, r.n_b) == (5, 5)
    assert r.u == ref.statistic and r.p_value == ref.pvalue
    # U of a sample entirely below the other is 0, entirely above is n_a n_b
    assert mann_whitney([1, 2], [3, 4, 5]).u == 0.0
    assert mann_whitney([6, 7], [3, 4, 5]).u == 6.0
    assert mann_whitney([], [1.0]).p_value is None
