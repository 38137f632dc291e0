"""Rewards: the learned ProgressRewardTransform (Eq. (1)), the distance and sparse baselines, metrics."""

from tvr_rl.rewards.progress import latent_distance, progress
from tvr_rl.rewards.transforms import (
    ENV_REWARD_KEY,
    REWARDS,
    DistanceRewardTransform,
    EnvRewardTransform,
    MinProgressRewardTransform,
    PoseErrorRewardTransform,
    ProgressRewardTransform,
    SparseRewardTransform,
    make_reward_transform,
)

__all__ = [
    "ENV_REWARD_KEY",
    "REWARDS",
    "DistanceRewardTransform",
    "EnvRewardTransform",
    "MinProgressRewardTransform",
    "PoseErrorRewardTransform",
    "ProgressRewardTransform",
    "SparseRewardTransform",
    "latent_distance",
    "make_reward_transform",
    "progress",
]
