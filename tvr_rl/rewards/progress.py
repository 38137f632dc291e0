"""Eq. (1) of the paper: task progress from distances in the learned latent space."""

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
