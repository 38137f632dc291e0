"""The SAC training and evaluation env: a task, one of the three rewards, and the bookkeeping transforms.

Images are rendered only when the reward needs them (``dense``); every key the policy and the
replay buffer do not need is dropped right after the reward is computed, so a transition in the
buffer is a few hundred bytes instead of the images' tens of kilobytes.
"""

from __future__ import annotations

import os
from functools import partial

from torchrl.envs import Compose, EnvBase, ExcludeTransform, ParallelEnv, RewardSum, StepCounter, TransformedEnv

from tvr_rl.envs import make_env, task_options
from tvr_rl.rewards.transforms import ENV_REWARD_KEY, REWARDS, make_reward_transform

# What survives into the collector's output (and so the replay buffer) besides the step flags:
# the policy input, the ground truth used by evaluation, and the rewards.
KEEP_KEYS = ("observation", "progress_gt", "success", ENV_REWARD_KEY, "progress")


def base_env_options(
    task: str,
    *,
    camera: bool,
    image_size: int,
    horizon: int,
    terminate_on_success: bool = False,
    seed: int | None = None,
) -> dict:
    """The ``make_env(task, ...)`` options of an RL env: ``sim_state`` off where the task has the option."""
    options = {
        "camera": camera,
        "image_size": image_size,
        "horizon": horizon,
        "terminate_on_success": terminate_on_success,
    }
    valid = task_options(task)
    if "sim_state" in valid:
        options["sim_state"] = False  # serialising the simulator each step is only for demos and TVFS
    if seed is not None and "seed" in valid:
        options["seed"] = seed
    return {key: value for key, value in options.items() if key in valid}


def make_environment(
    task: str,
    reward: str,
    *,
    reward_model: str | os.PathLike | None = None,
    novelty_weight: float | None = None,
    image_size: int = 64,
    horizon: int = 200,
    terminate_on_success: bool = False,
    num_envs: int = 1,
    seed: int | None = None,
    device: str = "cpu",
) -> TransformedEnv:
    """Build the env SAC trains and evaluates on.

    Args:
        task: a registered task (``"lap_joint"``, ``"door"``).
        reward: ``"dense"`` (learned, needs ``reward_model``), ``"distance"`` or ``"sparse"``.
        reward_model: checkpoint of ``tvr-rl train`` for ``dense``.
        novelty_weight: ``dense`` only: w of the novelty-discounted progress (ours; ``None``: 2 for checkpoints
            with ``recon_ref``, see :class:`~tvr_rl.rewards.ProgressRewardTransform`); 0 is the paper's Eq. (1).
        image_size: camera resolution; the camera is on only for ``dense``.
        horizon: control steps per episode (the end is ``truncated``, so SAC bootstraps through it).
        terminate_on_success: end episodes at the first successful step.
        num_envs: ``> 1`` runs the simulators in a ``ParallelEnv`` (the reward transform stays
            outside it, so a learned reward encodes all envs' images in one batch).
        seed: seed of the reset distribution (``ParallelEnv`` workers get ``seed, seed + 1, ...``).
        device: where the reward model runs.

    Returns:
        A ``TransformedEnv`` whose observations are ``observation [D]``, ``progress_gt``, ``success``,
        ``env_reward`` (and ``progress`` for ``dense``) plus ``step_count`` and ``episode_reward``.

    Examples:
        >>> env = make_environment("lap_joint", "distance", horizon=20, seed=0)
        >>> td = env.rollout(3)
        >>> sorted(k for k in td["next"].keys() if k != "done")[:3]
        ['env_reward', 'episode_reward', 'observation']
    """
    if reward not in REWARDS:
        raise ValueError(f"unknown reward {reward!r}; valid rewards: {list(REWARDS)}")
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    options = base_env_options(
        task,
        camera=reward == "dense",
        image_size=image_size,
        horizon=horizon,
        terminate_on_success=terminate_on_success,
    )
    if num_envs == 1:
        base: EnvBase = make_env(task, **options)
    else:
        base = ParallelEnv(num_envs, partial(make_env, task, **options))
    dense_options = {"novelty_weight": novelty_weight} if reward == "dense" else {}
    reward_transform = make_reward_transform(reward, task=task, reward_model=reward_model, device=device, **dense_options)
    emitted = list(base.observation_spec.keys())
    dropped = [key for key in emitted if key not in KEEP_KEYS]
    transforms = [reward_transform]
    if dropped:
        transforms.append(ExcludeTransform(*dropped))
    transforms += [StepCounter(), RewardSum()]
    env = TransformedEnv(base, Compose(*transforms))
    if seed is not None:
        env.set_seed(seed)
    return env


def environment_factory(task: str, reward: str, **options) -> partial:
    """A picklable constructor of :func:`make_environment` (for collector worker processes)."""
    return partial(make_environment, task, reward, **options)
