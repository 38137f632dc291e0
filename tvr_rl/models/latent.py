"""Distances in the learned latent space (Eq. (1) is a ratio of two of them: :func:`tvr_rl.rewards.progress`)."""

from __future__ import annotations

import torch

DISTANCES = ("l2", "cosine")


def latent_distance(a: torch.Tensor, b: torch.Tensor, distance: str = "l2") -> torch.Tensor:
    """Distance between embeddings ``a [..., Z]`` and ``b [..., Z]`` (broadcast), shape ``[...]``."""
    if distance == "l2":
        return (a - b).norm(dim=-1)
    if distance == "cosine":
        return 1.0 - torch.nn.functional.cosine_similarity(a, b, dim=-1)
    raise ValueError(f"distance must be one of {DISTANCES}, got {distance!r}")
