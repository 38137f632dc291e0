"""The SAC training and evaluation env: a task, one of the four rewards, and the bookkeeping transforms.

Images are rendered only when the reward needs them (``dense``); every key the policy and the
replay buffer do not need is dropped right after the reward is computed, so a transition in the
buffer is a few hundred bytes instead of the images' tens of kilobytes.

The learned reward runs in one of two places (``reward_mode``): ``"step"``,
the whole :class:`~tvr_rl.rewards.LearnedReward` chain inside the env (one image per encoder pass, the
reward there at every step), or ``"batched"``, the env keeps the images and :class:`BatchedReward` computes the
reward of a whole collected batch at once and drops them (SAC needs the reward only when it samples).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import torch
from tensordict import TensorDictBase
from torchrl.envs import Compose, EnvBase, ExcludeTransform, ParallelEnv, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.transforms import Transform

from tvr_rl.envs import make_env, task_options
from tvr_rl.rewards import ENV_REWARD_KEY, LearnedReward, RewardSpec, make_reward_transform, reward_inputs
from tvr_rl.rewards.builder import as_spec

# What survives into the collector's output (and so the replay buffer) besides the step flags:
# the policy input, the ground truth used by evaluation, and the rewards.
KEEP_KEYS = ("observation", "progress_gt", "success", ENV_REWARD_KEY, "progress")
REWARD_MODES = ("batched", "step")


def check_reward_mode(reward_mode: str) -> str:
    if reward_mode not in REWARD_MODES:
        raise ValueError(f"reward_mode={reward_mode!r} is not one of {list(REWARD_MODES)} (batched: once per batch)")
    return reward_mode


class BatchedReward:
    """The learned reward of collected transitions, computed once per batch (``reward_mode="batched"``): a collector
    post-processing step through the reward's own transforms.

    Applied to a collector's batch ``[..., T]`` (time last) from an env of ``make_environment(...,
    reward_mode="batched")``: labels every s_{t+1} with the reward's state transforms (``"progress"``), takes p of
    s_t from the previous step inside an episode (encoding s_t only at the batch's first step and after each episode
    end), writes ``("next", "reward")`` with the reward's :class:`~tvr_rl.rewards.RewardShaping` (the env's own
    reward moves to ``env_reward``) and any transform appended after it, rewrites ``("next", "episode_reward")`` as
    the learned reward's running return (carried across batches), and drops the images and intermediate keys. The
    numbers are those of the same transform inside the env.

    Args:
        reward: the learned reward (:func:`~tvr_rl.rewards.make_reward_transform` of a ``dense`` spec).
    """

    def __init__(self, reward: LearnedReward):
        if not isinstance(reward, LearnedReward):
            raise ValueError(f"BatchedReward labels batches with a learned reward, got {type(reward).__name__}")
        self.transform = reward
        self.dropped = [*reward.input_keys, *reward.intermediate_keys]
        self._return: torch.Tensor | None = None

    def __call__(self, data: TensorDictBase) -> TensorDictBase:
        reward, key = self.transform, self.transform.shaping.in_key
        nxt = data.get("next")
        p_next = reward.label_states(nxt).get(key)  # [..., T, 1]
        p_now = torch.empty_like(p_next)
        p_now[..., 1:, :] = p_next[..., :-1, :]
        fresh = torch.zeros(p_next.shape[:-1], dtype=torch.bool, device=p_next.device)
        fresh[..., 0] = True
        fresh[..., 1:] = nxt.get("done")[..., :-1, 0]
        p_now[fresh] = reward.label_states(data[fresh]).get(key)
        data.set(key, p_now)
        reward.shaping.write(data, nxt)
        reward.after_shaping(data)
        self._episode_returns(data)
        return data.exclude(*self.dropped, *(("next", k) for k in self.dropped))

    def _episode_returns(self, data: TensorDictBase) -> None:
        if ("next", "episode_reward") not in data.keys(True):
            return
        reward, done = data.get(("next", "reward")), data.get(("next", "done"))
        running = self._return
        if running is None or running.shape != reward[..., 0, :].shape:
            running = torch.zeros_like(reward[..., 0, :])
        out = torch.empty_like(reward)
        for t in range(reward.shape[-2]):
            running = running + reward[..., t, :]
            out[..., t, :] = running
            running = torch.where(done[..., t, :], torch.zeros_like(running), running)
        self._return = running
        data.set(("next", "episode_reward"), out)

    def reset(self) -> None:
        """Forget the running returns (a new collector starts new episodes)."""
        self._return = None


def make_batched_reward(
    task: str, reward: RewardSpec, *, device="cpu", hook: Callable[[Transform], Transform] | None = None
) -> BatchedReward:
    """The :class:`BatchedReward` of a ``dense`` spec (its models checked against ``task``); ``hook`` is applied to
    the built transform (e.g. :func:`tvr_rl.diagnostics.apply_diagnostic`)."""
    transform = make_reward_transform(reward, task=task, device=device)
    return BatchedReward(hook(transform) if hook else transform)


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
    reward: RewardSpec | str,
    *,
    reward_mode: str = "step",
    image_size: int = 64,
    horizon: int = 200,
    terminate_on_success: bool = False,
    num_envs: int = 1,
    seed: int | None = None,
    device: str = "cpu",
    hook: Callable[[Transform], Transform] | None = None,
) -> TransformedEnv:
    """Build the env SAC trains and evaluates on.

    Args:
        task: a registered task (``"lap_joint"``, ``"door"``).
        reward: the reward's :class:`~tvr_rl.rewards.RewardSpec`, of any kind (``dense``, ``distance``, ``sparse``,
            ``env``), or a baseline's name (``"distance"``, ``"sparse"``, ``"env"``).
        reward_mode: ``dense`` only: ``"step"`` (the reward transform inside the env) or ``"batched"`` (the env
            keeps the model's images and emits its own reward; :class:`BatchedReward` labels its batches).
        image_size: camera resolution; the camera is on only for ``dense``.
        horizon: control steps per episode (the end is ``truncated``, so SAC bootstraps through it).
        terminate_on_success: end episodes at the first successful step.
        num_envs: ``> 1`` runs the simulators in a ``ParallelEnv`` (the reward transform stays outside it, so a
            learned reward encodes all envs' images in one batch).
        seed: seed of the reset distribution (``ParallelEnv`` workers get ``seed, seed + 1, ...``).
        device: where the reward model runs.
        hook: applied to the built reward transform (e.g. :func:`tvr_rl.diagnostics.apply_diagnostic`).

    Returns:
        A ``TransformedEnv`` whose observations are ``observation [D]``, ``progress_gt``, ``success``,
        ``env_reward`` (and ``progress`` for ``dense``) plus ``step_count`` and ``episode_reward``.

    Examples:
        >>> env = make_environment("lap_joint", RewardSpec(kind="distance"), horizon=20, seed=0)
        >>> td = env.rollout(3)
        >>> sorted(k for k in td["next"].keys() if k != "done")[:3]
        ['env_reward', 'episode_reward', 'observation']
    """
    reward = as_spec(reward)
    if num_envs < 1:
        raise ValueError(f"num_envs={num_envs} must be >= 1")
    batched = reward.kind == "dense" and check_reward_mode(reward_mode) == "batched"
    dense = reward.kind == "dense"
    transform = None if batched else make_reward_transform(reward, task=task, device=device)
    if transform is not None and hook is not None:
        transform = hook(transform)
    inputs = reward_inputs(reward, task) if batched else getattr(transform, "inputs", None)
    options = base_env_options(
        task, camera=dense, image_size=image_size, horizon=horizon, terminate_on_success=terminate_on_success
    )
    if inputs is not None:  # the camera as the reward model's demos saw it, and the views' extra cameras
        valid = task_options(task)
        options.update({key: value for key, value in inputs.render.items() if key in valid})
    base: EnvBase = (
        make_env(task, **options) if num_envs == 1 else ParallelEnv(num_envs, partial(make_env, task, **options))
    )
    keep = KEEP_KEYS + tuple(inputs.keys) if batched else KEEP_KEYS
    transforms = [] if batched else [transform]
    env = TransformedEnv(base, Compose(*transforms))
    dropped = [key for key in env.observation_spec.keys() if key not in keep]
    if dropped:
        env.append_transform(ExcludeTransform(*dropped))
    env.append_transform(StepCounter())
    env.append_transform(RewardSum())
    if seed is not None:
        env.set_seed(seed)
    return env


def environment_factory(task: str, reward: RewardSpec, **options) -> partial:
    """A picklable constructor of :func:`make_environment` (for collector worker processes)."""
    return partial(make_environment, task, reward, **options)
