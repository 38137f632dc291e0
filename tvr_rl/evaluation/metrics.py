"""How good is a learned dense reward? Metrics on the progress p of Eq. (1) along trajectories (Section IV-A).

The rank metrics of :mod:`tvr_rl.analysis.ranks` (pure functions on 1-D sequences), and
:func:`progress_along_demo`, which runs a trained model over a demo to get those sequences:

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

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase

from tvr_rl.analysis.ranks import (  # noqa: F401  (this module's metrics, with those below)
    ArrayLike,
    auroc,
    correlation_with_ground_truth,
    monotonicity_rate,
    spearman,
    value_order_correlation,
)
from tvr_rl.rewards.progress import progress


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
        novelty: the novelty measure, ``"recon"`` or ``"demo"`` (:func:`tvr_rl.models.demo_distance.novelty_embedder`).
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
    from tvr_rl.models.demo_distance import demo_discount, novelty_embedder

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
