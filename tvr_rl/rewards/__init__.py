"""Rewards: the learned reward (Eq. (1) and our discounts) and the baselines as composable TorchRL transforms,
one typed spec of a reward (:class:`RewardSpec`) and the builder from it (:func:`make_reward_transform`)."""

from tvr_rl.rewards.builder import (
    LearnedReward,
    RewardInputs,
    load_reward_model,
    make_learned_reward,
    make_reward_transform,
    resolve_model_paths,
    reward_inputs,
)
from tvr_rl.rewards.progress import latent_distance, progress
from tvr_rl.rewards.spec import KINDS, RewardSpec, ViewSpec
from tvr_rl.rewards.transforms import (
    ENV_REWARD_KEY,
    DemoDiscount,
    DistanceRewardTransform,
    LatentEmbedding,
    MultiViewProgress,
    NoveltyDiscount,
    ProgressRewardTransform,
    RewardShaping,
    StateTransform,
)

__all__ = [
    "ENV_REWARD_KEY",
    "KINDS",
    "DemoDiscount",
    "DistanceRewardTransform",
    "LatentEmbedding",
    "LearnedReward",
    "MultiViewProgress",
    "NoveltyDiscount",
    "ProgressRewardTransform",
    "RewardInputs",
    "RewardShaping",
    "RewardSpec",
    "StateTransform",
    "ViewSpec",
    "latent_distance",
    "load_reward_model",
    "make_learned_reward",
    "make_reward_transform",
    "progress",
    "resolve_model_paths",
    "reward_inputs",
]
