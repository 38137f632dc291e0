"""Eq. (1) of the paper: task progress from distances in the learned latent space; and its novelty discount (ours)."""

from __future__ import annotations

import math
from typing import Any

import torch

from tvr_rl.models.latent import DISTANCES, latent_distance  # noqa: F401  (Eq. (1)'s distances)

DEFAULT_NOVELTY_WEIGHT = 2.0
"""w of the novelty-discounted progress for checkpoints that carry ``recon_ref`` (ours; measured in
``docs/results/reward_quality.md``); 0 is the paper's Eq. (1) alone."""
NOVELTIES = ("recon", "demo")
"""How novelty is measured (ours): ``recon``, the autoencoder's reconstruction error (reference
``anchors["recon_ref"]``); ``demo``, the image distance to the nearest demo frame (``anchors["demo_ref"]``,
:mod:`tvr_rl.models.demo_distance`)."""
NOVELTY_REF_KEY = {"recon": "recon_ref", "demo": "demo_ref"}
DEFAULT_WEIGHTS = {"recon": DEFAULT_NOVELTY_WEIGHT, "demo": 1.0}


def check_demo_weight(demo_weight: float | None) -> float:
    """``demo_weight`` (v of the near-goal demo discount, ours) as a float; ``None`` is 0. One-line error unless >= 0."""
    if demo_weight is None:
        return 0.0
    if not (float(demo_weight) >= 0 and math.isfinite(float(demo_weight))):
        raise ValueError(f"demo_weight must be a finite number >= 0 (0: no near-goal demo discount), got {demo_weight}")
    return float(demo_weight)


DEMO_MODES = ("subtract", "scale")
"""How the near-goal demo discount applies (ours): ``subtract``, ``p - v * clip(p, 0, 1) * novelty_demo``;
``scale``, Eq. (1)'s positive part times ``exp(-v * novelty_demo)`` (a misaligned state still gains by
approaching; it gains less than the aligned one)."""
DEFAULT_DEMO_TOLERANCE = 1.0
"""kappa of the near-goal demo discount for ``demo_tolerance=None``: the demo distance is free up to
``kappa * anchors["demo_ref"]`` (the 90th percentile, DEMO_REF_QUANTILE, of the training pairs' distance to the nearest demo frame)."""


def check_demo_tolerance(demo_tolerance: float | None) -> float:
    """``demo_tolerance`` (kappa of the near-goal demo discount, ours) as a float; ``None`` is 1. One-line error unless > 0."""
    if demo_tolerance is None:
        return DEFAULT_DEMO_TOLERANCE
    if not (float(demo_tolerance) > 0 and math.isfinite(float(demo_tolerance))):
        raise ValueError(
            f"demo_tolerance must be a finite number > 0 (1: the demo distance is free up to demo_ref, "
            f"smaller: a tighter match to the demos' frames), got {demo_tolerance}"
        )
    return float(demo_tolerance)


def check_demo_mode(demo_mode: str | None) -> str:
    """``demo_mode`` of the near-goal demo discount; ``None`` is ``"subtract"``. One-line error otherwise."""
    if demo_mode is None:
        return "subtract"
    if demo_mode not in DEMO_MODES:
        raise ValueError(
            f"demo_mode must be one of {list(DEMO_MODES)} (subtract: p - v * clip(p,0,1) * demo novelty; "
            f"scale: Eq. (1) times exp(-v * demo novelty)), got {demo_mode!r}"
        )
    return demo_mode


PRECISIONS = ("float32", "bfloat16")
"""What the reward model computes in: ``float32`` (the default, the numbers of every committed run), or
``bfloat16`` (ours, a speed option: the encoder and decoder under ``torch.autocast``; 2-4x faster on a CPU with
AMX / AVX-512 BF16 or on a GPU, rewards within ~0.03 of float32; slower on CPUs without bfloat16 units)."""


def check_precision(precision: str) -> str:
    """Refuse a ``precision`` not in :data:`PRECISIONS`."""
    if precision not in PRECISIONS:
        raise ValueError(
            f"precision must be one of {list(PRECISIONS)} (bfloat16: the reward model under torch.autocast), "
            f"got {precision!r}"
        )
    return precision


def check_novelty_weight(novelty_weight: float) -> float:
    """``novelty_weight`` as a float, or a one-line ``ValueError`` unless it is a finite number >= 0."""
    if not (float(novelty_weight) >= 0 and math.isfinite(float(novelty_weight))):
        raise ValueError(f"novelty_weight must be a finite number >= 0 (0: Eq. (1) alone), got {novelty_weight}")
    return float(novelty_weight)


def check_novelty(novelty: str) -> str:
    if novelty not in NOVELTIES:
        raise ValueError(
            f"novelty must be one of {list(NOVELTIES)} (recon: reconstruction error, demo: distance to "
            f"the demo frames), got {novelty!r}"
        )
    return novelty


def resolve_novelty_weight(
    novelty_weight: float | None, anchors: dict[str, torch.Tensor], where: Any, novelty: str = "recon"
) -> float:
    """``None`` -> the default for this checkpoint (``DEFAULT_WEIGHTS[novelty]`` if it has the measure's reference,
    else 0); a weight > 0 on a checkpoint without it is a one-line error."""
    ref_key = NOVELTY_REF_KEY[check_novelty(novelty)]
    has_ref = ref_key in anchors
    if novelty_weight is None and (has_ref or novelty == "recon"):
        return DEFAULT_WEIGHTS[novelty] if has_ref else 0.0  # checkpoints from before the discount: Eq. (1)
    novelty_weight = DEFAULT_WEIGHTS[novelty] if novelty_weight is None else novelty_weight
    novelty_weight = check_novelty_weight(novelty_weight)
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


def novelty(recon_error: torch.Tensor, recon_ref: torch.Tensor | float) -> torch.Tensor:
    """How unlike the training data an observation is: ``max(0, ln(e / e_ref))`` (ours, not the paper's).

    ``e`` is the autoencoder's reconstruction error of the observation
    (:meth:`~tvr_rl.models.TemporalVariantModel.embed_with_recon_error`), ``e_ref`` the reference error of the
    training pairs saved in the checkpoint (``anchors["recon_ref"]``, their 95th percentile). 0 on images as
    familiar as the training data; ln(10) = 2.3 on an image reconstructed ten times worse.
    """
    ref = torch.as_tensor(recon_ref, dtype=recon_error.dtype, device=recon_error.device)
    return torch.log(recon_error.clamp_min(1e-12) / ref).clamp_min(0.0)


def progress(
    h: torch.Tensor,
    h_0: torch.Tensor,
    h_g: torch.Tensor,
    distance: str = "l2",
    *,
    recon_error: torch.Tensor | None = None,
    recon_ref: torch.Tensor | float | None = None,
    novelty_weight: float = 0.0,
    demo_error: torch.Tensor | None = None,
    demo_ref: torch.Tensor | float | None = None,
    demo_weight: float = 0.0,
    demo_mode: str = "subtract",
) -> torch.Tensor:
    """p = 1 - d(h, h_g) / d(h_0, h_g)  (Eq. (1)); 0 at the start anchor, 1 at the goal anchor.

    With ``novelty_weight`` w > 0 (ours): ``p - w * novelty(recon_error, recon_ref)``, the novelty-discounted
    progress. Eq. (1) alone is right on the demos' neighbourhood, but an image unlike any training image
    embeds near the middle of the latent space (p ~ 0.5) whatever the state (``docs/results/reward_quality.md``);
    the autoencoder's own reconstruction error flags exactly those images.

    Args:
        h: embeddings ``[..., Z]``.
        h_0, h_g: start and goal anchors ``[Z]``.
        distance: ``"l2"`` or ``"cosine"``.
        recon_error: ``[...]``, needed when ``novelty_weight > 0``.
        recon_ref: the reference error (``anchors["recon_ref"]``), needed when ``novelty_weight > 0``.
        novelty_weight: w (0: Eq. (1) alone, the paper's reward).
        demo_error, demo_ref, demo_weight: the near-goal demo discount (ours): with ``demo_weight`` v > 0, also
            ``- v * clip(p, 0, 1) * novelty(demo_error, demo_ref)``, the image distance to the nearest demo frame
            (:mod:`tvr_rl.models.demo_distance`) weighted by Eq. (1) itself: near the goal, where Eq. (1) pays
            for an off-centre or turned part as much as for the aligned one, the states unlike the demos' frames
            lose their progress; far from the goal (p ~ 0), where every image is unlike them, it is silent.
        demo_mode: ``"subtract"`` (above) or ``"scale"`` (ours): Eq. (1)'s positive part is multiplied by
            ``exp(-v * novelty_demo)`` instead, ``p - clip(p_Eq1, 0) * (1 - exp(-v * novelty_demo))``: an
            off-path state gains less by approaching the goal than an on-path one, but still gains (the
            subtracted form can make approaching off the path cost, and a policy then stays away).

    Returns:
        progress ``[...]`` (not clipped: states farther from the goal than the start give p < 0).
    """
    p = p_eq1 = 1.0 - latent_distance(h, h_g, distance) / latent_distance(h_0, h_g, distance)
    if novelty_weight:
        if recon_error is None or recon_ref is None:
            raise ValueError(
                f"novelty_weight={novelty_weight} needs recon_error and recon_ref (a checkpoint's anchors['recon_ref']); "
                "pass novelty_weight=0 for Eq. (1) alone"
            )
        p = p - novelty_weight * novelty(recon_error, recon_ref)
    if demo_weight:
        if demo_error is None or demo_ref is None:
            raise ValueError(
                f"demo_weight={demo_weight} needs demo_error and demo_ref (a checkpoint's anchors['demo_ref']); "
                "pass demo_weight=0 to go without the near-goal demo discount"
            )
        demo_novelty = novelty(demo_error, demo_ref)
        if check_demo_mode(demo_mode) == "subtract":
            p = p - demo_weight * p_eq1.clamp(0.0, 1.0) * demo_novelty
        else:
            p = p - p_eq1.clamp_min(0.0) * (1.0 - torch.exp(-demo_weight * demo_novelty))
    return p
