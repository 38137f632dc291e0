"""Aggregates over seeds as in rliable: IQM, mean, percentile-bootstrap CIs, probability of improvement.

Examples:
    >>> iqm([0.0, 1.0, 2.0, 3.0])      # the middle half: mean of 1 and 2
    1.5
    >>> probability_of_improvement([3, 4], [1, 2])
    1.0
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from scipy.stats import trim_mean

AGGREGATES = ("iqm", "mean")


def iqm(values: Sequence[float]) -> float:
    """Interquartile mean: the mean of the middle 50% (``scipy.stats.trim_mean(x, 0.25)``, as rliable).

    With fewer than 4 values nothing is trimmed and the IQM is the mean.
    """
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ValueError("iqm of no values")
    return float(trim_mean(x, 0.25))


def aggregate_fn(kind: str) -> Callable[[np.ndarray], float]:
    """The aggregate named ``kind`` (``iqm`` or ``mean``)."""
    if kind == "iqm":
        return iqm
    if kind == "mean":
        return lambda x: float(np.mean(x))
    raise ValueError(f"unknown aggregate {kind!r}; valid aggregates: {list(AGGREGATES)}")


def bootstrap_ci(
    values: Sequence[float],
    statistic: Callable[[np.ndarray], float],
    *,
    n_boot: int = 2000,
    confidence: float = 0.95,
    rng: np.random.Generator | int = 0,
) -> tuple[float, float]:
    """Percentile-bootstrap CI of ``statistic`` over ``values`` (resampling seeds with replacement).

    One value gives a zero-width interval at it. ``rng`` (a seed or a generator) makes it reproducible.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ValueError("bootstrap of no values")
    if x.size == 1:
        return float(x[0]), float(x[0])
    rng = np.random.default_rng(rng)
    idx = rng.integers(0, x.size, size=(n_boot, x.size))
    stats = np.array([statistic(x[row]) for row in idx])
    alpha = (1.0 - confidence) / 2
    return float(np.quantile(stats, alpha)), float(np.quantile(stats, 1 - alpha))


def probability_of_improvement(x: Sequence[float], y: Sequence[float]) -> float:
    """P(X > Y) over all pairs of a seed of X and a seed of Y, ties counting 1/2 (Mann-Whitney U / (n m))."""
    a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if a.size == 0 or b.size == 0:
        raise ValueError(f"probability of improvement needs seeds on both sides, got {a.size} and {b.size}")
    greater = (a[:, None] > b[None, :]).mean()
    ties = (a[:, None] == b[None, :]).mean()
    return float(greater + 0.5 * ties)


def probability_of_improvement_ci(
    x: Sequence[float],
    y: Sequence[float],
    *,
    n_boot: int = 2000,
    confidence: float = 0.95,
    rng: np.random.Generator | int = 0,
) -> tuple[float, float, float]:
    """P(X > Y) and its percentile-bootstrap CI, resampling the seeds of X and of Y independently."""
    a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    point = probability_of_improvement(a, b)
    rng = np.random.default_rng(rng)
    stats = np.empty(n_boot)
    for i in range(n_boot):
        stats[i] = probability_of_improvement(a[rng.integers(0, a.size, a.size)], b[rng.integers(0, b.size, b.size)])
    alpha = (1.0 - confidence) / 2
    return point, float(np.quantile(stats, alpha)), float(np.quantile(stats, 1 - alpha))
