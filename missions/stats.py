"""Statistics of a campaign: success rates with their confidence interval, score quantiles, tests.

Pure functions over plain numbers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats as sps


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (Wilson 1927, eq. as in Brown, Cai and
    DasGupta 2001, Stat. Sci. 16(2) eq. (4)):

        centre = (k + z^2/2) / (n + z^2),  half = z sqrt(n) / (n + z^2) * sqrt(p (1 - p) + z^2 / (4 n))

    with p = k / n and z the two-sided normal quantile.  ``n = 0`` gives (0, 1).
    """
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n (got {successes}, {n})")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1) (got {confidence})")
    if n == 0:
        return (0.0, 1.0)
    z = float(sps.norm.ppf(0.5 + confidence / 2.0))
    p = successes / n
    denom = n + z * z
    centre = (successes + z * z / 2.0) / denom
    half = z * math.sqrt(n) / denom * math.sqrt(p * (1.0 - p) + z * z / (4.0 * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass(frozen=True, slots=True)
class Quantiles:
    n: int
    median: float | None
    p95: float | None
    max: float | None

    def as_dict(self) -> dict[str, float | int | None]:
        return {"n": self.n, "median": self.median, "p95": self.p95, "max": self.max}


def quantiles(values: Sequence[float | None]) -> Quantiles:
    """Median, 95th percentile (linear interpolation, numpy's default) and maximum of the finite values."""
    v = np.array([float(x) for x in values if x is not None and math.isfinite(float(x))])
    if v.size == 0:
        return Quantiles(0, None, None, None)
    return Quantiles(int(v.size), float(np.median(v)), float(np.percentile(v, 95)), float(v.max()))


@dataclass(frozen=True, slots=True)
class MannWhitney:
    n_a: int
    n_b: int
    u: float | None
    p_value: float | None

    def as_dict(self) -> dict[str, float | int | None]:
        return {"n_a": self.n_a, "n_b": self.n_b, "u": self.u, "p_value": self.p_value}


def mann_whitney(a: Sequence[float | None], b: Sequence[float | None]) -> MannWhitney:
    """Two-sided Mann-Whitney U of two samples (scipy.stats.mannwhitneyu); U is a's statistic."""
    xa = [float(x) for x in a if x is not None and math.isfinite(float(x))]
    xb = [float(x) for x in b if x is not None and math.isfinite(float(x))]
    if not xa or not xb:
        return MannWhitney(len(xa), len(xb), None, None)
    r = sps.mannwhitneyu(xa, xb, alternative="two-sided")
    return MannWhitney(len(xa), len(xb), float(r.statistic), float(r.pvalue))
