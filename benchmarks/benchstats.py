"""The benchmarks' one definition of the p99 they print (imported by each ``bench_*.py``).

Nearest rank: the smallest sample with at least 99 % of the samples at or below it (numpy's
``method="inverted_cdf"``), so p99 is always a measured value, and with fewer than 100 samples
it is the largest. The median is ``statistics.median`` everywhere.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


def p99(samples: Iterable[float]) -> float:
    """The 99th percentile of ``samples``, nearest rank."""
    return float(np.percentile(np.fromiter(samples, dtype=float), 99, method="inverted_cdf"))
