"""How good is a learned dense reward? Metrics on the progress p of Eq. (1) along trajectories (Section IV-A).

Pure functions on 1-D sequences (``torch.Tensor``, ``numpy`` array or list) plus :func:`progress_along_demo`,
which runs a trained model over a demo to get those sequences:

- :func:`value_order_correlation` (VOC): Spearman correlation of p with time; 1 = p rises at every step.
- :func:`correlation_with_ground_truth`: Spearman and Pearson correlation of p with the env's ``progress_gt``.
- :func:`auroc`: how well the final p separates successful from failed trajectories (0.5 = chance, 1 = perfect).
- :func:`monotonicity_rate`: fraction of steps where p does not decrease.

Undefined values (a constant sequence has no rank correlation; one observation has no step) are ``nan``.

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
from tensordict import TensorDict, TensorDictBase

from tvr_rl.rewards.progress import progress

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


def demo_observations(demo: TensorDictBase, keys: Sequence[str]) -> TensorDict:
    """The ``T + 1`` observations of a demo ``[T]``: ``demo[key][0..T-1]`` then ``demo["next", key][T-1]``.

    Without ``("next", key)`` entries only the ``T`` stored observations are returned.
    """
    if demo.ndim != 1 or demo.shape[0] < 1:
        raise ValueError(f"a demo must be a TensorDict of batch size [T] with T >= 1, got {tuple(demo.shape)}")
    missing = [key for key in keys if key not in demo.keys()]
    if missing:
        raise KeyError(f"demo lacks {missing} (has {sorted(map(str, demo.keys()))})")
    obs = demo.select(*keys).to_tensordict()
    nxt = demo.get("next", None)
    if nxt is not None and all(key in nxt.keys() for key in keys):
        obs = torch.cat([obs, nxt[-1:].select(*keys).to_tensordict()])
    return obs


@torch.no_grad()
def progress_along_demo(
    model: torch.nn.Module,
    anchors: dict[str, torch.Tensor],
    demo: TensorDictBase,
    *,
    distance: str = "l2",
    batch_size: int = 64,
    novelty_weight: float = 0.0,
    novelty: str = "recon",
    demo_weight: float = 0.0,
    demo_tolerance: float = 1.0,
    demo_mode: str = "subtract",
    demo_modality: str = "images",
) -> torch.Tensor:
    """Learned progress p (Eq. (1)) of every observation of a demo: ``[T + 1]`` on the CPU.

    Args:
        model: a :class:`~tvr_rl.models.TemporalVariantModel` (anything with ``static_keys`` and ``embed``).
        anchors: ``{"h_0": [Z], "h_g": [Z]}``, e.g. from :func:`tvr_rl.training.load_model`.
        demo: TensorDict ``[T]`` with the model's static keys (``pixels`` ``[T, H, W, 3]`` uint8, ``depth``) and
            ``("next", key)``; p is computed for ``demo[key][0..T-1]`` and the final ``demo["next", key][T-1]``.
        distance: ``"l2"`` or ``"cosine"``.
        batch_size: observations embedded per forward pass.
        novelty_weight: w of the novelty-discounted progress (:func:`tvr_rl.rewards.progress.progress`; needs
            ``anchors["recon_ref"]``, or ``["demo_ref"]`` with ``novelty="demo"``); 0 is Eq. (1) alone.
        novelty: the novelty measure, ``"recon"`` or ``"demo"`` (:func:`tvr_rl.rewards.demo_distance.novelty_embedder`).
        demo_weight, demo_tolerance, demo_mode: the near-goal demo discount (ours; v, kappa and its form,
            :func:`tvr_rl.rewards.progress.progress`); ``demo_weight=0``: off.
        demo_modality: what that discount compares with the demos' frames: ``"images"`` or ``"pose"`` (ours; the
            demo's ``pose`` is read then).
    """
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    device = next(model.parameters()).device
    frames = demo_observations(demo, demo_input_keys(model, demo_weight, demo_modality))
    chunks = [{k: v.to(device) for k, v in chunk.items()} for chunk in frames.split(batch_size)]
    p, _, _ = score_frames(
        model,
        anchors,
        chunks,
        distance=distance,
        novelty_weight=novelty_weight,
        novelty=novelty,
        demo_weight=demo_weight,
        demo_tolerance=demo_tolerance,
        demo_mode=demo_mode,
        demo_modality=demo_modality,
    )
    return p.cpu()


def demo_input_keys(model: torch.nn.Module, demo_weight: float, demo_modality: str) -> list[str]:
    """The observation keys a reward reads: the model's static keys, and ``pose`` for the pose demo distance."""
    keys = list(model.static_keys)
    if demo_weight and demo_modality == "pose" and "pose" not in keys:
        keys.append("pose")
    return keys


@torch.no_grad()
def score_frames(
    model: torch.nn.Module,
    anchors: dict[str, torch.Tensor],
    chunks: Sequence[dict[str, torch.Tensor]],
    *,
    distance: str = "l2",
    novelty_weight: float = 0.0,
    novelty: str = "recon",
    demo_weight: float = 0.0,
    demo_tolerance: float = 1.0,
    demo_mode: str = "subtract",
    demo_modality: str = "images",
    with_error: bool = False,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """``(p, h, e)`` of static observations given in ``chunks`` (the model's inputs, on its device), the model in
    eval mode: p with the reward's options (:func:`progress_along_demo`), the embeddings, and the novelty measure's
    error (``None`` unless ``novelty_weight`` > 0 or ``with_error``)."""
    from tvr_rl.rewards.demo_distance import demo_discount, novelty_embedder

    device = next(model.parameters()).device
    h_0, h_g = anchors["h_0"].to(device), anchors["h_g"].to(device)
    need_error = bool(novelty_weight) or with_error
    embed, ref = novelty_embedder(model, anchors, novelty) if need_error else (model.embed, None)
    demo_distance, demo_ref = demo_discount(model, anchors, demo_weight, demo_tolerance, demo_modality)
    was_training = model.training
    model.eval()
    try:
        out = [embed(**{k: v for k, v in chunk.items() if k in model.static_keys}) for chunk in chunks]
        demo_error = torch.cat([demo_distance(**chunk) for chunk in chunks]) if demo_distance is not None else None
    finally:
        model.train(was_training)
    h, err = (torch.cat([o[0] for o in out]), torch.cat([o[1] for o in out])) if need_error else (torch.cat(out), None)
    p = progress(
        h,
        h_0,
        h_g,
        distance,
        recon_error=err,
        recon_ref=ref,
        novelty_weight=novelty_weight,
        demo_error=demo_error,
        demo_ref=demo_ref,
        demo_weight=demo_weight,
        demo_mode=demo_mode,
    )
    return p, h, err
