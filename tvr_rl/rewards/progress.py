"""Eq. (1) of the paper: task progress from distances in the learned latent space; and the novelty (ours).

The transforms that use them are :mod:`tvr_rl.rewards.transforms`; these are the formulas, on tensors.
"""

from __future__ import annotations

from typing import Any

import torch

from tvr_rl.models.latent import DISTANCES, latent_distance  # noqa: F401  (Eq. (1)'s distances)

DEFAULT_NOVELTY_WEIGHT = 2.0
"""w of the novelty-discounted progress for checkpoints that carry ``recon_ref`` (ours; measured in
``docs/results/reward_quality.md``); 0 is the paper's Eq. (1) alone."""
NOVELTY_REF_KEY = {"recon": "recon_ref", "demo": "demo_ref"}
"""The anchor that holds each novelty measure's reference error."""
DEFAULT_WEIGHTS = {"recon": DEFAULT_NOVELTY_WEIGHT, "demo": 1.0}


def progress(h: torch.Tensor, h_0: torch.Tensor, h_g: torch.Tensor, distance: str = "l2") -> torch.Tensor:
    """p = 1 - d(h, h_g) / d(h_0, h_g)  (Eq. (1)); 0 at the start anchor, 1 at the goal anchor.

    Args:
        h: embeddings ``[..., Z]``.
        h_0, h_g: start and goal anchors ``[Z]``.
        distance: ``"l2"`` or ``"cosine"``.

    Returns:
        progress ``[...]`` (not clipped: states farther from the goal than the start give p < 0).
    """
    return 1.0 - latent_distance(h, h_g, distance) / latent_distance(h_0, h_g, distance)


def novelty(recon_error: torch.Tensor, recon_ref: torch.Tensor | float) -> torch.Tensor:
    """How unlike the training data an observation is: ``max(0, ln(e / e_ref))`` (ours, not the paper's).

    ``e`` is the autoencoder's reconstruction error of the observation
    (:meth:`~tvr_rl.models.TemporalVariantModel.embed_with_recon_error`), ``e_ref`` the reference error of the
    training pairs saved in the checkpoint (``anchors["recon_ref"]``, their 95th percentile). 0 on images as
    familiar as the training data; ln(10) = 2.3 on an image reconstructed ten times worse.
    """
    ref = torch.as_tensor(recon_ref, dtype=recon_error.dtype, device=recon_error.device)
    return torch.log(recon_error.clamp_min(1e-12) / ref).clamp_min(0.0)


def resolve_novelty_weight(
    novelty_weight: float | None, anchors: dict[str, torch.Tensor], where: Any, novelty: str = "recon"
) -> float:
    """``None`` -> the default for this checkpoint (``DEFAULT_WEIGHTS[novelty]`` if it has the measure's reference,
    else 0); a weight > 0 on a checkpoint without it is a one-line error."""
    ref_key = NOVELTY_REF_KEY[novelty]
    has_ref = ref_key in anchors
    if novelty_weight is None and (has_ref or novelty == "recon"):
        return DEFAULT_WEIGHTS[novelty] if has_ref else 0.0  # checkpoints from before the discount: Eq. (1)
    novelty_weight = DEFAULT_WEIGHTS[novelty] if novelty_weight is None else novelty_weight
    novelty_weight = float(novelty_weight)
    if novelty_weight > 0 and not has_ref:
        fix = (
            "add it with tvr_rl.models.demo_distance.demo_anchors or retrain with `tvr-rl train`"
            if novelty == "demo"
            else "retrain it with `tvr-rl train`"
        )
        raise ValueError(
            f"{where} has no anchors[{ref_key!r}], so novelty={novelty!r} with novelty_weight={novelty_weight} cannot be "
            f"applied; {fix}, or pass novelty_weight=0"
        )
    return float(novelty_weight)
