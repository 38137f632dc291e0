"""Aggregates over seeds with rliable (Agarwal et al. 2021): IQM, mean, bootstrap CIs, probability of improvement.

A thin layer over ``rliable.metrics`` and ``rliable.library``: one task, the runs of a reward as its rows, a seeded
bootstrap. rliable is a dependency of the package (``pyproject.toml``), imported on first use.

Examples:
    >>> iqm([0.0, 1.0, 2.0, 3.0])      # the middle half: mean of 1 and 2
    1.5
    >>> probability_of_improvement([3, 4], [1, 2])
    1.0
"""

from __future__ import annotations

import contextlib
import inspect
import warnings
from collections.abc import Callable, Iterator, Sequence

import numpy as np

AGGREGATES = ("iqm", "mean")


def _rliable():
    # here, not at module level: rliable imports arch, pandas and scipy.stats (~1 s); the SAC recipe never needs it
    from rliable import library, metrics

    return library, metrics


@contextlib.contextmanager
def _seeded(rng: np.random.Generator | int) -> Iterator[np.random.RandomState]:
    """A ``RandomState`` for rliable's bootstrap, and numpy's global RNG seeded the same for the call: rliable's
    ``StratifiedBootstrap.update_indices`` draws from ``np.random`` (not from its ``random_state``). The global
    state is restored after; arch's deprecation warning about ``random_state`` is silenced."""
    seed = int(rng.integers(2**31)) if isinstance(rng, np.random.Generator) else int(rng)
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            yield np.random.RandomState(seed)
    finally:
        np.random.set_state(saved)


def iqm(values: Sequence[float], axis: int | None = None) -> float | np.ndarray:
    """Interquartile mean: the mean of the middle 50% (``rliable.metrics.aggregate_iqm``).

    With fewer than 4 values nothing is trimmed and the IQM is the mean. ``axis``: the IQM of each row (an array).
    """
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ValueError("iqm of no values")
    if axis is None:
        return float(_rliable()[1].aggregate_iqm(x))
    from scipy.stats import trim_mean  # what aggregate_iqm computes, row by row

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


def _check_confidence(confidence: float) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")


def bootstrap_ci(
    values: Sequence[float] | np.ndarray,
    statistic: Callable[..., float],
    *,
    n_boot: int = 2000,
    confidence: float = 0.95,
    rng: np.random.Generator | int = 0,
) -> tuple[float, float] | tuple[np.ndarray, np.ndarray]:
    """Percentile-bootstrap CI of ``statistic`` over ``values``, resampling seeds with replacement
    (``rliable.library.get_interval_estimates``, one task).

    ``values``: one value per seed, or a ``[seeds, K]`` table (e.g. a curve on K steps) whose rows are resampled
    together, giving ``(low [K], high [K])``; a ``statistic`` that takes ``axis`` (as :func:`iqm` and :func:`mean`)
    then gets each resample whole. One seed gives a zero-width interval at it. ``rng`` (a seed or a generator)
    makes it reproducible.
    """
    _check_confidence(confidence)
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ValueError("bootstrap of no values")
    table = x if x.ndim == 2 else x[:, None]
    if table.shape[0] == 1:
        low = high = table[0].copy()
    else:
        if "axis" in inspect.signature(statistic).parameters:
            func = lambda s: np.asarray(statistic(s, axis=0), dtype=np.float64)  # noqa: E731
        else:
            func = lambda s: np.array([statistic(s[:, k]) for k in range(s.shape[1])])  # noqa: E731
        library, _ = _rliable()
        with _seeded(rng) as state:
            _, cis = library.get_interval_estimates(
                {"x": table}, func, reps=n_boot, confidence_interval_size=confidence, random_state=state
            )
        low, high = cis["x"][0], cis["x"][1]
    if x.ndim == 2:
        return np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    return float(low[0]), float(high[0])


def probability_of_improvement(x: Sequence[float], y: Sequence[float]) -> float:
    """P(X > Y) over all pairs of a seed of X and a seed of Y, ties counting 1/2
    (``rliable.metrics.probability_of_improvement``: Mann-Whitney U / (n m))."""
    a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if a.size == 0 or b.size == 0:
        raise ValueError(f"probability of improvement needs seeds on both sides, got {a.size} and {b.size}")
    return float(_rliable()[1].probability_of_improvement(a[:, None], b[:, None]))


def probability_of_improvement_ci(
    x: Sequence[float],
    y: Sequence[float],
    *,
    n_boot: int = 2000,
    confidence: float = 0.95,
    rng: np.random.Generator | int = 0,
) -> tuple[float, float, float]:
    """P(X > Y) and its percentile-bootstrap CI, resampling the seeds of X and of Y independently (rliable)."""
    _check_confidence(confidence)
    a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    point = probability_of_improvement(a, b)
    library, metrics = _rliable()
    with _seeded(rng) as state:
        _, cis = library.get_interval_estimates(
            {"x,y": (a[:, None], b[:, None])},
            metrics.probability_of_improvement,
            reps=n_boot,
            confidence_interval_size=confidence,
            random_state=state,
        )
    return point, float(cis["x,y"][0, 0]), float(cis["x,y"][1, 0])


def performance_profile(
    runs: dict[str, Sequence[float]],
    taus: Sequence[float],
    *,
    n_boot: int = 2000,
    confidence: float = 0.95,
    rng: np.random.Generator | int = 0,
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Each row's performance profile: the fraction of its runs scoring above each tau, with its bootstrap CI
    (``rliable.library.score_distributions``, as ``create_performance_profile``); ``{row: (fraction [T], low [T], high [T])}``."""
    _check_confidence(confidence)
    library, _ = _rliable()
    scores = {name: np.asarray(v, dtype=np.float64)[:, None] for name, v in runs.items()}
    taus = np.asarray(taus, dtype=np.float64)
    with _seeded(rng) as state:
        point, cis = library.get_interval_estimates(  # create_performance_profile's computation, seeded
            scores,
            lambda s: library.score_distributions(s, taus),
            reps=n_boot,
            confidence_interval_size=confidence,
            random_state=state,
        )
    return {name: (np.asarray(point[name]), np.asarray(cis[name][0]), np.asarray(cis[name][1])) for name in scores}
