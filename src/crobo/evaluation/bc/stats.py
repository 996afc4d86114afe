"""The numbers a BC report states: peak score of a run, mean and 95% confidence interval over
runs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def peak(curve: list[float]) -> float:
    """Best score of one run's evaluations (the reference harnesses report the peak, not the
    last)."""
    if not curve:
        raise ValueError("a run with no evaluations has no peak")
    return float(np.max(curve))


@dataclass(frozen=True)
class Interval:
    """mean +- half_width is the 95% confidence interval (t-distribution, n - 1 dof)."""

    mean: float
    half_width: float
    n: int

    def __str__(self) -> str:
        return f"{self.mean:.1f} ± {self.half_width:.1f}" if self.n > 1 else f"{self.mean:.1f}"


def mean_ci(values: list[float], confidence: float = 0.95) -> Interval:
    """Mean over runs with a two-sided t confidence interval; one run gives half-width 0 (n=1)."""
    from scipy import stats

    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ValueError("no values to average")
    if x.size == 1:
        return Interval(float(x[0]), 0.0, 1)
    sem = x.std(ddof=1) / np.sqrt(x.size)
    t = stats.t.ppf(0.5 + confidence / 2, df=x.size - 1)
    return Interval(float(x.mean()), float(t * sem), int(x.size))


def wilson(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a success rate k / n (95% at the default z): unlike the normal
    approximation it stays inside [0, 1] and is not empty at k = 0 or k = n (Wilson 1927,
    "Probable inference, the law of succession, and statistical inference")."""
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"a success rate needs 0 <= k <= n and n >= 1, got k={successes} n={n}")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))
