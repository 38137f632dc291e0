"""Aggregates over seeds as in rliable: IQM, mean, percentile-bootstrap CIs, probability of improvement.

Examples:
    >>> iqm([0.0, 1.0, 2.0, 3.0])      # the middle half: mean of 1 and 2
    1.5
    >>> probability_of_improvement([3, 4], [1, 2])
    1.0
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence

import numpy as np

AGGREGATES = ("iqm", "mean")


def iqm(values: Sequence[float], axis: int | None = None) -> float | np.ndarray:
    """Interquartile mean: the mean of the middle 50% (``scipy.stats.trim_mean(x, 0.25)``, as rliable).

    With fewer than 4 values nothing is trimmed and the IQM is the mean. ``axis``: the IQM of each row (an array).
    """
    from scipy.stats import trim_mean  # here: scipy.stats takes ~1 s to import, and the SAC recipe never needs it

    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ValueError("iqm of no values")
    if axis is None:
        return float(trim_mean(x, 0.25))
    return trim_mean(x, 0.25, axis=axis)


def mean(values: Sequence[float], axis: int | None = None) -> float | np.ndarray:
    """The mean (of each row along ``axis``, as :func:`iqm`)."""
    x = np.asarray(values, dtype=np.float64)
    return float(np.mean(x)) if axis is None else np.mean(x, axis=axis)


def aggregate_fn(kind: str) -> Callable[..., float]:
    """The aggregate named ``kind`` (``iqm`` or ``mean``); both take ``axis`` for one value per row."""
    if kind == "iqm":
        return iqm
    if kind == "mean":
        return mean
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

    One value gives a zero-width interval at it. ``rng`` (a seed or a generator) makes it reproducible. A
    ``statistic`` that takes ``axis`` (as :func:`iqm` and :func:`mean`) gets all resamples at once, one per row.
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
    samples = x[idx]  # [n_boot, seeds]
    if "axis" in inspect.signature(statistic).parameters:
        stats = np.asarray(statistic(samples, axis=1), dtype=np.float64)
    else:
        stats = np.array([statistic(row) for row in samples])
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
