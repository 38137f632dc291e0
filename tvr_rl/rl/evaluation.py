"""Evaluation on fixed seeds with the deterministic policy, one whole episode at a time."""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

from tvr_rl.rewards.transforms import ENV_REWARD_KEY

EVAL_SEED_OFFSET = 10_000

EVAL_METRICS = ("success_rate", "progress_gt_final", "progress_gt_max", "episode_length", "return", "env_return")


def evaluation_seeds(episodes: int, offset: int = EVAL_SEED_OFFSET) -> list[int]:
    """The reset seeds of the evaluation episodes: ``offset, offset + 1, ...`` (the same for every run)."""
    if episodes < 1:
        raise ValueError(f"eval_episodes must be >= 1, got {episodes}")
    return [offset + i for i in range(episodes)]


@torch.no_grad()
def evaluate(
    env: EnvBase,
    policy: TensorDictModuleBase,
    *,
    seeds: Sequence[int],
    max_steps: int,
    relabel: Callable | None = None,
    exploration: ExplorationType = ExplorationType.DETERMINISTIC,
    score_return: bool = True,
) -> dict[str, float]:
    """Run one episode per seed in ``env`` (a single, unbatched env), the policy acting deterministically unless
    ``exploration`` says otherwise, and average.

    ``relabel``: a reward transform applied to each finished episode (the learned reward of an env built with
    ``reward_mode="batched"``, which keeps the images and emits its own reward); ``None``: the env's reward.
    ``exploration``: how the policy acts; ``DETERMINISTIC`` (the recipe's evaluation: the tanh of the Gaussian's
    mean), or ``RANDOM`` to measure the stochastic policy the runs train with (its samples draw from torch's RNG:
    seed it first for a reproducible number).

    ``score_return=False``: ``return`` is NaN (the env's reward is not the training reward, e.g. the SAC recipe's
    evaluation of a learned reward without the camera, ``eval.learned_return=false``).

    Each episode runs to its own ``done`` (or ``max_steps``): episodes are never cut short by
    another finishing, because there is no other in the batch.

    Returns:
        ``success_rate``: fraction of episodes where the ground-truth ``success`` was true at any
        step; ``progress_gt_final`` / ``progress_gt_max``: mean last / best ground-truth progress;
        ``episode_length``; ``return``: the training reward's own undiscounted return;
        ``env_return``: the env's own reward's return (``env_reward``).
    """
    if env.batch_size != torch.Size([]):
        raise ValueError(f"evaluate runs one env at a time; got an env of batch size {tuple(env.batch_size)}")
    params = list(policy.parameters())
    if params and params[0].device != env.device:
        policy = copy.deepcopy(policy).to(env.device)  # a CPU copy acts in the CPU simulator
    totals = dict.fromkeys(EVAL_METRICS, 0.0)
    with set_exploration_type(exploration):
        for seed in seeds:
            env.set_seed(int(seed))
            td = env.rollout(max_steps, policy, break_when_any_done=True, auto_reset=True)
            if relabel is not None:
                td = relabel(td)
            nxt = td["next"]
            totals["success_rate"] += float(nxt["success"].any())
            totals["progress_gt_final"] += nxt["progress_gt"][-1].item()
            totals["progress_gt_max"] += nxt["progress_gt"].max().item()
            totals["episode_length"] += float(td.shape[0])
            totals["return"] += nxt["reward"].sum().item()
            if ENV_REWARD_KEY in nxt.keys():
                totals["env_return"] += nxt[ENV_REWARD_KEY].sum().item()
    if not score_return:
        totals["return"] = float("nan")
    return {key: value / len(seeds) for key, value in totals.items()}
