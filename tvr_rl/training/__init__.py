"""Representation training (Section III-B): loop, presets, checkpoints with anchors, exact resume."""

from __future__ import annotations

from tvr_rl.training.checkpoint import (
    FORMAT_VERSION,
    compute_anchors,
    load_checkpoint,
    load_model,
    save_checkpoint,
)
from tvr_rl.training.trainer import (
    CSV_COLUMNS,
    PRESETS,
    TrainResult,
    batch_indices,
    load_training_pairs,
    progress_spearman,
    resolve_config,
    resolve_device,
    train,
)

__all__ = [
    "CSV_COLUMNS",
    "FORMAT_VERSION",
    "PRESETS",
    "TrainResult",
    "batch_indices",
    "compute_anchors",
    "load_checkpoint",
    "load_model",
    "load_training_pairs",
    "progress_spearman",
    "resolve_config",
    "resolve_device",
    "save_checkpoint",
    "train",
]
