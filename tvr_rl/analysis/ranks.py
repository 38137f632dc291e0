"""Rank metrics of sequences: Spearman, VOC (Spearman with time), AUROC, monotonicity (Section IV-A).

Pure functions on 1-D sequences (``torch.Tensor``, ``numpy`` array or list). Undefined values (a constant sequence
has no rank correlation; one observation has no step) are ``nan``.

Examples:
    >>> value_order_correlation([0.0, 0.2, 0.5, 0.9])
    1.0
    >>> auroc([0.9, 1.0], [0.1, 0.3])
    1.0
    >>> monotonicity_rate([0.0, 0.5, 0.4, 1.0])
    0.6666666666666666
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from scipy.stats import rankdata

ArrayLike = torch.Tensor | np.ndarray | Sequence[float]


def _as_1d(x: ArrayLike, name: str) -> np.ndarray:
    """``x`` as a float64 numpy vector ``[T]``; trailing singleton dims (``[T, 1]``) are squeezed."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().double().numpy()
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D sequence [T] (or [T, 1]), got shape {arr.shape}")
    return arr


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a - a.mean(), b - b.mean()
    denom = math.sqrt(float((a * a).sum()) * float((b * b).sum()))
    if denom <= 1e-12 * max(len(a), 1):  # a constant sequence: no correlation is defined
        return math.nan
    return float(np.clip((a * b).sum() / denom, -1.0, 1.0))


def spearman(a: ArrayLike, b: ArrayLike) -> float:
    """Spearman's rank correlation of two sequences ``[T]`` (ties get their average rank); ``nan`` if undefined."""
    a, b = _as_1d(a, "a"), _as_1d(b, "b")
    if a.shape != b.shape:
        raise ValueError(f"spearman needs sequences of one length, got {a.shape[0]} and {b.shape[0]}")
    if a.shape[0] < 2:
        return math.nan
    return _pearson(rankdata(a), rankdata(b))


def _trajectories(p: ArrayLike | Sequence[ArrayLike]) -> list[np.ndarray]:
    """One trajectory ``[T]``, a ``[N, T]`` array, or a list of trajectories of any lengths -> list of ``[T_i]``."""
    if isinstance(p, (torch.Tensor, np.ndarray)):
        arr = p.detach().cpu().double().numpy() if isinstance(p, torch.Tensor) else np.asarray(p, dtype=np.float64)
        if arr.ndim == 2 and arr.shape[1] != 1:
            return [row for row in arr]
        return [_as_1d(arr, "p")]
    items = list(p)
    if items and all(np.ndim(item) == 0 for item in items):
        return [_as_1d(items, "p")]
    return [_as_1d(item, f"p[{i}]") for i, item in enumerate(items)]


def _nanmean(values: list[float]) -> float:
    defined = [v for v in values if not math.isnan(v)]
    return float(np.mean(defined)) if defined else math.nan


def value_order_correlation(p: ArrayLike | Sequence[ArrayLike]) -> float:
    """VOC: Spearman correlation between p and time ``t = 0..T-1`` along a trajectory.

    Args:
        p: progress along one trajectory ``[T]``, or several (a list of ``[T_i]`` or an array ``[N, T]``).

    Returns:
        in ``[-1, 1]``: 1 if p strictly increases, -1 if it strictly decreases; for several trajectories the
        mean over those where it is defined; ``nan`` if it is defined for none (constant or single-step p).
    """
    return _nanmean([spearman(traj, np.arange(len(traj))) for traj in _trajectories(p)])


def correlation_with_ground_truth(p: ArrayLike, progress_gt: ArrayLike) -> dict[str, float]:
    """Spearman and Pearson correlation of learned progress ``p [T]`` with the env's ground truth ``[T]`` / ``[T, 1]``.

    Returns:
        ``{"spearman": float, "pearson": float}``, each in ``[-1, 1]`` or ``nan`` if either sequence is constant.
    """
    p_arr, gt = _as_1d(p, "p"), _as_1d(progress_gt, "progress_gt")
    if p_arr.shape != gt.shape:
        raise ValueError(
            f"p and progress_gt must have one length, got {p_arr.shape[0]} and {gt.shape[0]}; "
            "compute p on the same observations (see progress_along_demo)"
        )
    if p_arr.shape[0] < 2:
        return {"spearman": math.nan, "pearson": math.nan}
    return {"spearman": spearman(p_arr, gt), "pearson": _pearson(p_arr, gt)}


def auroc(final_p_success: ArrayLike, final_p_failure: ArrayLike) -> float:
    """Area under the ROC curve of the final progress as a success detector (Mann-Whitney U form).

    ``AUROC = P(x_s > x_f) + 0.5 * P(x_s == x_f)`` over all pairs of a successful and a failed trajectory: 1 when
    every success ends with a higher p than every failure, 0.5 when p cannot tell them apart (e.g. all ties).

    Args:
        final_p_success: final p of each successful trajectory ``[S]``.
        final_p_failure: final p of each failed trajectory ``[F]``.
    """
    pos, neg = _as_1d(final_p_success, "final_p_success"), _as_1d(final_p_failure, "final_p_failure")
    if len(pos) == 0 or len(neg) == 0:
        raise ValueError(
            f"auroc needs at least one successful and one failed trajectory, got {len(pos)} and {len(neg)}"
        )
    if np.isnan(pos).any() or np.isnan(neg).any():
        raise ValueError("auroc got nan final progress values; check the model and the anchors")
    ranks = rankdata(np.concatenate([pos, neg]))  # average ranks handle ties
    u = ranks[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2
    return float(u / (len(pos) * len(neg)))


def monotonicity_rate(p: ArrayLike | Sequence[ArrayLike], tolerance: float = 0.0) -> float:
    """Fraction of steps ``t -> t+1`` with ``p[t+1] >= p[t] - tolerance``.

    Args:
        p: progress along one trajectory ``[T]`` or several (pooled over all their steps).
        tolerance: a drop of at most this much still counts as "not decreasing" (>= 0).

    Returns:
        in ``[0, 1]``; ``nan`` if there is no step (every trajectory has fewer than 2 values).
    """
    if tolerance < 0:
        raise ValueError(f"tolerance must be >= 0, got {tolerance}")
    diffs = [np.diff(traj) for traj in _trajectories(p)]
    steps = int(sum(len(d) for d in diffs))
    if steps == 0:
        return math.nan
    return float(sum(int((d >= -tolerance).sum()) for d in diffs) / steps)
