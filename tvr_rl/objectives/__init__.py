"""Objectives of Section III-B: the hybrid temporal-enforcement / reconstruction loss."""

from __future__ import annotations

from tvr_rl.objectives.temporal import TemporalVariantLoss, total_loss

__all__ = ["TemporalVariantLoss", "total_loss"]
