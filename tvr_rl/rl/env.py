"""The SAC training and evaluation env: a task, one of the three rewards, and the bookkeeping transforms.

Images are rendered only when the reward needs them (``dense``); every key the policy and the
replay buffer do not need is dropped right after the reward is computed, so a transition in the
buffer is a few hundred bytes instead of the images' tens of kilobytes.

The learned reward runs in one of two places (``reward_mode``): ``"step"``, a
:class:`~tvr_rl.rewards.ProgressRewardTransform` inside the env (one image per encoder pass, the reward
there at every step), or ``"batched"``, the env keeps the images and :class:`BatchedReward` computes the
reward of a whole collected batch at once and drops them (SAC needs the reward only when it samples).
"""

from __future__ import annotations

import math
import os
from functools import partial

import torch
from tensordict import TensorDictBase
from torchrl.envs import Compose, EnvBase, ExcludeTransform, ParallelEnv, RewardSum, StepCounter, TransformedEnv

from tvr_rl.envs import TASKS, make_env, task_option_defaults, task_options
from tvr_rl.envs.lap_joint import PROGRESS_ROT_WEIGHT
from tvr_rl.rewards.transforms import ENV_REWARD_KEY, REWARDS, ProgressRewardTransform, make_reward_transform

# What survives into the collector's output (and so the replay buffer) besides the step flags:
# the policy input, the ground truth used by evaluation, and the rewards.
KEEP_KEYS = ("observation", "progress_gt", "success", ENV_REWARD_KEY, "progress")
REWARD_MODES = ("step", "batched")


def check_reward_mode(reward_mode: str) -> str:
    if reward_mode not in REWARD_MODES:
        raise ValueError(
            f"reward_mode must be one of {list(REWARD_MODES)} (batched: once per collected batch), got {reward_mode!r}"
        )
    return reward_mode


ORACLE_LATERAL_CAP = 0.02
"""Metres: the diagnostic ``oracle_lateral`` term saturates here (the stalled dense policies rest 6-14 mm off)."""


def check_oracle_weight(weight: float | None, name: str) -> float:
    """``None`` -> 0 (off); refuse a negative or non-finite weight of a diagnostic term (``name`` in the error)."""
    value = 0.0 if weight is None else float(weight)
    if not (value >= 0 and math.isfinite(value)):
        raise ValueError(f"{name} must be >= 0 (a diagnostic weight; 0/None: off), got {weight}")
    return value


def pose_error(observation: torch.Tensor) -> torch.Tensor:
    """The lap joint's ground-truth pose error ``||x - x_g|| + 0.05 m/rad * ||theta||`` (metres), ``[..., 1]``, from
    its policy observation (entries 0-2: B's position relative to the seat, 3-5: its rotation vector)."""
    position = observation[..., :3].norm(dim=-1, keepdim=True)
    return position + PROGRESS_ROT_WEIGHT * observation[..., 3:6].norm(dim=-1, keepdim=True)


class BatchedReward:
    """The learned reward of collected transitions, computed once per batch (``reward_mode="batched"``).

    Applied to a collector's batch ``[..., T]`` (time last) from an env of ``make_environment(...,
    reward_mode="batched")``: writes ``("next", "reward")`` and ``"progress"`` with ``transform`` (chunks of
    ``transform.chunk_size`` images), moves the env's own reward to ``env_reward``, rewrites
    ``("next", "episode_reward")`` as the learned reward's running return (carried across batches: a
    collector's batches continue each other's episodes), and drops the images. The numbers are those of
    ``transform`` inside the env, up to float round-off.

    Args:
        transform: the learned reward (``ProgressRewardTransform``); its ``in_keys`` are the image keys dropped.
        oracle_lateral: a diagnostic, **not a method** (privileged state, lap joint only; 0: off): subtracts
            ``oracle_lateral * min(||(x - x_g)_xy||, ORACLE_LATERAL_CAP)`` (metres) from every transition's reward,
            read from the policy observation's first two entries (B's lateral offset from the seat). It measures
            what a reward that resolves the last millimetres of lateral alignment would be worth to SAC
            (``docs/results/lap_joint_sac.md``, nineteenth session); a reward for users never reads the goal.
        oracle_rotation: the same kind of diagnostic (0: off): subtracts ``oracle_rotation * ||theta||`` (radians),
            B's rotation vector relative to the seat (the policy observation's entries 3-5): what a reward that
            sees B's rotation as the ground-truth pose error does would be worth.
        oracle_pose_error: the same kind of diagnostic (0: off): subtracts ``oracle_pose_error * (||x - x_g|| + 0.05
            m/rad * ||theta||)`` (metres; 10: the ``pose_error`` reward, the ceiling, added whole to the learned one):
            whether the learned reward misleads SAC beside the ground truth or only adds nothing to it.
        oracle_progress: the same kind of diagnostic (``False``: off): Eq. (1) replaced, under the learned reward's
            novelty and demo discounts, by the ground-truth progress ``1 - gamma * (||x - x_g|| + 0.05 m/rad *
            ||theta||)`` (one plus the ``pose_error`` reward; ``gamma`` the lap joint's ``distance_gamma``, 10), read
            from the policy observation (entries 0-2 and 3-5). The ceiling (``reward=pose_error``) with the learned
            parts put back: what the learned discounts cost SAC beside the ground truth.
    """

    def __init__(
        self,
        transform: ProgressRewardTransform,
        oracle_lateral: float | None = None,
        oracle_rotation: float | None = None,
        oracle_progress: bool = False,
        oracle_pose_error: float | None = None,
    ):
        if oracle_progress not in (True, False):
            raise ValueError(
                f"oracle_progress must be true or false (a diagnostic; false: off), got {oracle_progress!r}"
            )
        if oracle_progress and not isinstance(transform, ProgressRewardTransform):
            raise ValueError(
                f"oracle_progress replaces Eq. (1) of one ProgressRewardTransform, got {type(transform).__name__}; "
                "use a reward without reward_views"
            )
        self.oracle_progress = bool(oracle_progress)
        self.transform = transform
        self.image_keys = list(transform.in_keys)
        self.oracle_lateral = check_oracle_weight(oracle_lateral, "oracle_lateral")
        self.oracle_rotation = check_oracle_weight(oracle_rotation, "oracle_rotation")
        self.oracle_pose_error = check_oracle_weight(oracle_pose_error, "oracle_pose_error")
        self._return: torch.Tensor | None = None

    def __call__(self, data: TensorDictBase) -> TensorDictBase:
        t = self.transform
        nxt = data.get("next")
        p_next = self._progress(nxt)  # [..., T, 1]
        # p of s_t is p of the previous step's s_{t+1} inside an episode: encoded only at the batch's first
        # step and after each episode end (reset observations), not once more per transition.
        p_now = torch.empty_like(p_next)
        p_now[..., 1:, :] = p_next[..., :-1, :]
        fresh = torch.zeros(p_next.shape[:-1], dtype=torch.bool, device=p_next.device)
        fresh[..., 0] = True
        fresh[..., 1:] = nxt.get("done")[..., :-1, 0]
        p_now[fresh] = self._progress(data[fresh])
        data.set(t.progress_key, p_now)
        nxt.set(t.progress_key, p_next)
        t.write_reward(nxt, t.reward_from(p_now, p_next))
        if self.oracle_lateral:
            lateral = nxt.get("observation")[..., :2].norm(dim=-1, keepdim=True).clamp(max=ORACLE_LATERAL_CAP)
            nxt.set("reward", nxt.get("reward") - self.oracle_lateral * lateral)
        if self.oracle_rotation:
            rotation = nxt.get("observation")[..., 3:6].norm(dim=-1, keepdim=True)
            nxt.set("reward", nxt.get("reward") - self.oracle_rotation * rotation)
        if self.oracle_pose_error:
            nxt.set("reward", nxt.get("reward") - self.oracle_pose_error * pose_error(nxt.get("observation")))
        self._episode_returns(data)
        return data.exclude(*self.image_keys, *(("next", key) for key in self.image_keys))

    def _progress(self, data: TensorDictBase) -> torch.Tensor:
        """p of the observations in ``data``; with ``oracle_progress``, on the ground-truth progress's base."""
        if not self.oracle_progress:
            return self.transform.progress_of(data)
        error = pose_error(data.get("observation"))
        return self.transform.progress_of(data, 1.0 - TASKS["lap_joint"].distance_gamma * error)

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


def dense_reward_options(
    *,
    novelty_weight: float | None = None,
    novelty: str | None = None,
    demo_weight: float | None = None,
    demo_tolerance: float | None = None,
    demo_mode: str | None = None,
    demo_modality: str | None = None,
    precision: str | None = None,
    progress_mode: str | None = None,
    reward_scale: float | None = None,
    views_reduce: str | None = None,
    views_weights=None,
) -> dict:
    """The learned reward's options as :func:`make_environment` names them (``None``: the default), in the names of
    :meth:`ProgressRewardTransform.from_checkpoint <tvr_rl.rewards.ProgressRewardTransform.from_checkpoint>`."""
    return {
        "novelty_weight": novelty_weight,
        "novelty": novelty,
        "demo_weight": demo_weight,
        "demo_tolerance": demo_tolerance,
        "demo_mode": demo_mode,
        "demo_modality": demo_modality,
        "precision": precision or "float32",
        "mode": progress_mode or "progress",
        "scale": 1.0 if reward_scale is None else reward_scale,
        "views_reduce": views_reduce or "min",
        "views_weights": None if views_weights is None else list(views_weights),
    }


VIEW_KEYS = ("model", "novelty_weight", "novelty", "demo_weight", "demo_tolerance", "demo_mode", "demo_modality")
"""What a ``reward_views`` entry may say: its checkpoint and its own options (as :func:`make_environment` names
them; the precision, mode and scale are the reward's, shared)."""


def reward_view_members(task: str, reward_model: str | os.PathLike | None, reward_views) -> list[tuple[str, str, dict]]:
    """``reward_views`` (``[{"model": <checkpoint>, "novelty_weight": 0, ...}]``) as ``(checkpoint, camera, options)``
    of :func:`~tvr_rl.rewards.make_reward_transform`: each view's camera is the one its model's demos were rendered
    with, which must differ from ``reward_model``'s and every other view's (same camera quality otherwise)."""
    from tvr_rl.training.checkpoint import checkpoint_render_options, load_checkpoint

    views = list(reward_views or ())
    if not views:
        return []
    if "extra_cameras" not in task_options(task):
        raise ValueError(f"reward_views need a task that renders extra cameras (the door); {task!r} has none")

    def render_of(path) -> dict:
        if not os.path.exists(path):
            raise FileNotFoundError(
                f"reward model {path} does not exist; train one with `tvr-rl train` or fix the path"
            )
        render = dict(checkpoint_render_options(load_checkpoint(path)["config"]))
        render.setdefault("camera_name", task_option_defaults(task)["camera_name"])
        return render

    main = render_of(reward_model)
    cameras = [main["camera_name"]]
    out = []
    for view in views:
        view = dict(view)
        unknown = sorted(set(view) - set(VIEW_KEYS))
        if "model" not in view or unknown:
            raise ValueError(
                f"a reward_views entry is {{model: <checkpoint>, ...}} with keys from {list(VIEW_KEYS)}; got {view}"
            )
        path = str(view.pop("model"))
        render = render_of(path)
        camera = render.pop("camera_name")
        if camera in cameras:
            raise ValueError(
                f"reward view {path} sees camera {camera!r}, as another of the reward's models does: each view needs "
                f"its own camera (train one on demos recorded with --env-option camera_name=<another camera>)"
            )
        others = {k: v for k, v in main.items() if k != "camera_name"}
        if render != others:
            raise ValueError(
                f"reward view {path} was rendered with {render}, reward_model {reward_model} with {others}: "
                "the env renders every camera alike; use models whose demos share those settings"
            )
        cameras.append(camera)
        options = dense_reward_options(**view)
        out.append(
            (
                path,
                camera,
                {k: options[k] for k in VIEW_KEYS[1:]},
            )
        )
    return out


def make_batched_reward(
    task: str,
    reward_model: str | os.PathLike,
    *,
    success_bonus: float | None = None,
    device: str = "cpu",
    reward_views=(),
    oracle_lateral: float | None = None,
    oracle_rotation: float | None = None,
    oracle_progress: bool = False,
    oracle_pose_error: float | None = None,
    **options,
) -> BatchedReward:
    """The :class:`BatchedReward` of a ``tvr-rl train`` checkpoint (checked against ``task``); ``options`` are the
    learned reward's, as :func:`make_environment` takes them (:func:`dense_reward_options`), and ``reward_views``
    its more cameras' models (:func:`make_environment`); ``oracle_lateral``, ``oracle_rotation``,
    ``oracle_pose_error`` and ``oracle_progress`` are :class:`BatchedReward`'s diagnostics (not methods)."""
    return BatchedReward(
        make_reward_transform(
            "dense",
            task=task,
            reward_model=reward_model,
            device=device,
            success_bonus=success_bonus,
            views=reward_view_members(task, reward_model, reward_views),
            **dense_reward_options(**options),
        ),
        oracle_lateral=oracle_lateral,
        oracle_rotation=oracle_rotation,
        oracle_progress=oracle_progress,
        oracle_pose_error=oracle_pose_error,
    )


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
    novelty: str | None = None,
    demo_weight: float | None = None,
    demo_tolerance: float | None = None,
    demo_mode: str | None = None,
    demo_modality: str | None = None,
    precision: str | None = None,
    progress_mode: str | None = None,
    reward_scale: float | None = None,
    success_bonus: float | None = None,
    reward_views=(),
    views_reduce: str | None = None,
    views_weights=None,
    reward_mode: str = "step",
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
        novelty: ``dense`` only: how novelty is measured (ours): ``"recon"`` (``None``, the autoencoder's
            reconstruction error) or ``"demo"`` (the image distance to the nearest demo frame).
        demo_weight: ``dense`` only: v of the near-goal demo discount (ours; ``None``/0: off; see
            :func:`tvr_rl.rewards.progress.progress`).
        demo_tolerance: ``dense`` only: kappa of that discount (ours; ``None``: 1): the demo distance is free up
            to ``kappa * anchors["demo_ref"]``.
        demo_mode: ``dense`` only: how that discount applies, ``"subtract"`` (``None``) or ``"scale"`` (ours).
        demo_modality: ``dense`` only: what that discount compares with the demos' frames, ``"images"`` (``None``)
            or ``"pose"`` (ours; the lap joint's B pose, :class:`tvr_rl.rewards.demo_distance.PoseDistance`).
        precision: ``dense`` only: ``"float32"`` (``None``) or ``"bfloat16"`` (ours, for speed: the reward model under
            ``torch.autocast``; :data:`tvr_rl.rewards.progress.PRECISIONS`).
        progress_mode: ``dense`` only: ``"progress"`` (``None``: the reward is p of s_{t+1}, Eq. (1)) or ``"delta"``
            (p_{t+1} - p_t, potential-based shaping).
        reward_scale: ``dense`` only: multiplies the learned reward (``None``: 1).
        success_bonus: any reward: b added on every transition into a successful state (ours; ``None``/0: off).
        reward_views: ``dense`` only (ours): more models, ``[{"model": <checkpoint>, "novelty_weight": ..., ...}]``
            (:data:`VIEW_KEYS`), each trained on demos from another camera; the env renders those cameras too and the
            reward is the smallest of all the models' p (:class:`~tvr_rl.rewards.MinProgressRewardTransform`).
        views_reduce: with ``reward_views`` (ours): ``"min"`` (``None``: the default) or ``"mean"`` of the models' p.
        views_weights: with ``views_reduce="mean"`` (ours): one weight per model, ``reward_model``'s first, then each
            view's (``None``: equal): the mean is weighted (:class:`~tvr_rl.rewards.MinProgressRewardTransform`).
        reward_mode: ``dense`` only: ``"step"`` (the reward transform inside the env) or ``"batched"`` (the env
            keeps the model's images and emits its own reward; :class:`BatchedReward` labels its batches).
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
    check_reward_mode(reward_mode)
    options = base_env_options(
        task,
        camera=reward == "dense",
        image_size=image_size,
        horizon=horizon,
        terminate_on_success=terminate_on_success,
    )
    if reward_views and reward != "dense":
        raise ValueError(f"reward_views (more cameras' learned rewards) go with reward=dense, not {reward!r}")
    views = reward_view_members(task, reward_model, reward_views) if reward == "dense" else []
    if views:
        options["extra_cameras"] = [camera for _, camera, _ in views]
    if reward == "dense" and reward_model is not None and os.path.exists(reward_model):
        # The camera as the reward model's demos saw it (e.g. the door's camera_quality), not the env's default.
        from tvr_rl.training.checkpoint import checkpoint_render_options, load_checkpoint

        valid = task_options(task)
        render = checkpoint_render_options(load_checkpoint(reward_model)["config"])
        options.update({key: value for key, value in render.items() if key in valid})
    if num_envs == 1:
        base: EnvBase = make_env(task, **options)
    else:
        base = ParallelEnv(num_envs, partial(make_env, task, **options))
    dense_options = (
        dense_reward_options(
            novelty_weight=novelty_weight,
            novelty=novelty,
            demo_weight=demo_weight,
            demo_tolerance=demo_tolerance,
            demo_mode=demo_mode,
            demo_modality=demo_modality,
            precision=precision,
            progress_mode=progress_mode,
            reward_scale=reward_scale,
            views_reduce=views_reduce,
            views_weights=views_weights,
        )
        if reward == "dense"
        else {}
    )
    batched = reward == "dense" and reward_mode == "batched"
    # batched: the transform only names the keys to keep (BatchedReward runs the model on the learner), so it loads
    # on the CPU: a collector worker without a GPU (collector.backend=ray, device=cuda) can build this env too.
    reward_transform = make_reward_transform(
        reward,
        task=task,
        reward_model=reward_model,
        device="cpu" if batched else device,
        success_bonus=success_bonus,
        views=views,
        **dense_options,
    )
    keep = KEEP_KEYS + tuple(reward_transform.in_keys) if batched else KEEP_KEYS
    emitted = list(base.observation_spec.keys())
    dropped = [key for key in emitted if key not in keep]
    transforms = [] if batched else [reward_transform]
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
