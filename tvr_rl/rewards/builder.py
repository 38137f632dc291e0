"""One builder: a :class:`~tvr_rl.rewards.RewardSpec` -> the composed reward transform.

:func:`make_reward_transform` reads each checkpoint once. For ``kind="dense"`` it returns a
:class:`LearnedReward`: a ``Compose`` of, per view, :class:`LatentEmbedding` -> :class:`ProgressRewardTransform`
(Eq. (1)) -> :class:`NoveltyDiscount` -> :class:`DemoDiscount`, then :class:`MultiViewProgress` for several views,
then :class:`RewardShaping`. What an env must render for it (the keys it reads, the camera settings its model's demos
were recorded with, the extra cameras of more views) is :attr:`LearnedReward.inputs`; :func:`reward_inputs` gives
the same without building the model.

Examples:
    With the lap-joint model committed with the docs (run from the repository root):

    >>> from torchrl.envs import TransformedEnv
    >>> from tvr_rl.envs import make_env
    >>> spec = RewardSpec(kind="dense", model="docs/results/models/lap_joint_seated", demo_weight=2.0)
    >>> reward = make_reward_transform(spec, task="lap_joint")
    >>> env = TransformedEnv(make_env("lap_joint", image_size=64, seed=0), reward)
    >>> td = env.rollout(3)
    >>> td["next", "reward"].shape, td["next", "env_reward"].shape
    (torch.Size([3, 1]), torch.Size([3, 1]))
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import torch
from torchrl.envs import Compose
from torchrl.envs.transforms import Transform

from tvr_rl.rewards.progress import NOVELTY_REF_KEY, resolve_novelty_weight
from tvr_rl.rewards.spec import RewardSpec, ViewSpec
from tvr_rl.rewards.transforms import (
    DemoDiscount,
    DistanceRewardTransform,
    LatentEmbedding,
    MultiViewProgress,
    NoveltyDiscount,
    ProgressRewardTransform,
    RewardShaping,
    StateTransform,
)

VALUE_KEY = "progress"
"""Where the learned reward's progress of each state goes (every observation carries it)."""


@dataclass
class RewardInputs:
    """What an env must emit for a reward: the observation keys it reads, and how to render the images."""

    keys: list[str] = field(default_factory=list)
    render: dict[str, Any] = field(default_factory=dict)  # make_env options: camera settings, extra_cameras


@dataclass
class RewardModel:
    """A ``tvr-rl train`` checkpoint, read once: the model (eval mode), its anchors, its task, its demos' camera."""

    path: str
    model: torch.nn.Module
    anchors: dict[str, torch.Tensor]
    task: str | None
    render: dict[str, Any]
    step: int = 0  # the training step the checkpoint was written at


def load_reward_model(path: str | os.PathLike, device: str | torch.device = "cpu", *, weights: bool = True):
    """Read a checkpoint once; ``weights=False`` skips loading the weights (for :func:`reward_inputs`)."""
    from tvr_rl.models import TemporalVariantModel
    from tvr_rl.training.checkpoint import checkpoint_render_options, checkpoint_task, load_checkpoint

    if not os.path.exists(path):
        raise FileNotFoundError(f"reward model {path} does not exist; train one with `tvr-rl train` or fix the path")
    ckpt = load_checkpoint(path, map_location=device)
    model = TemporalVariantModel(**ckpt["model_config"])
    if weights:
        model.load_state_dict(ckpt["model"])
    model = model.to(device).eval()
    anchors = {key: value.to(device) for key, value in ckpt["anchors"].items()}
    config = ckpt.get("config") or {}
    task, render = checkpoint_task(config), checkpoint_render_options(config)
    return RewardModel(str(path), model, anchors, task, render, int(ckpt.get("step", 0)))


class LearnedReward(Compose):
    """The learned reward: the state transforms (ending in ``"progress"``: :meth:`label_states`), then
    :attr:`shaping`, then any transform appended after it. ``task`` is the models' task, :attr:`inputs` what the
    env must render."""

    def __init__(self, states: list[StateTransform], shaping: RewardShaping, *, task: str | None, inputs: RewardInputs):
        super().__init__(*states, shaping)
        self.task, self.inputs = task, inputs

    @property
    def shaping(self) -> RewardShaping:
        return next(t for t in self.transforms if isinstance(t, RewardShaping))

    def _split(self) -> tuple[list[Transform], list[Transform]]:
        transforms = list(self.transforms)
        i = transforms.index(self.shaping)
        return transforms[:i], transforms[i + 1 :]

    def label_states(self, td):
        """Write the state transforms' keys (``"progress"`` last) into ``td``, one state per batch entry."""
        for t in self._split()[0]:
            td = t._call(td)
        return td

    def after_shaping(self, td):
        """Apply the transforms appended after the shaping step (e.g. a diagnostic term) to stored transitions."""
        for t in self._split()[1]:
            td = t(td)
        return td

    @property
    def input_keys(self) -> list:
        """Every observation key the reward reads (the images, and ``pose`` for the pose demo distance)."""
        keys = [key for t in self._split()[0] if isinstance(t, LatentEmbedding) for key in t.in_keys]
        return list(dict.fromkeys(keys))

    @property
    def compile_seconds(self) -> float:
        """Seconds its views spent compiling the model (``compile=True``), one compilation per input shape."""
        return sum(t.compile_seconds for t in self.transforms if isinstance(t, LatentEmbedding))

    def part(self, kind: type) -> Transform | None:
        """The first transform of type ``kind`` in the chain (e.g. ``reward.part(NoveltyDiscount)``), or None."""
        return next((t for t in self.transforms if isinstance(t, kind)), None)

    @property
    def intermediate_keys(self) -> list:
        """Keys the state transforms write besides ``"progress"`` (embeddings, errors, per-view progress)."""
        keys = [key for t in self._split()[0] for key in t.out_keys]
        return list(dict.fromkeys(key for key in keys if key != VALUE_KEY))


def as_spec(reward: RewardSpec | str) -> RewardSpec:
    """``reward`` as a :class:`RewardSpec`; a kind's name (``"distance"``, ``"sparse"``, ``"env"``) is its defaults."""
    if isinstance(reward, RewardSpec):
        return reward
    if isinstance(reward, str):
        return RewardSpec(kind=reward)
    raise TypeError(f"reward must be a tvr_rl.rewards.RewardSpec or a kind's name, got {type(reward).__name__}")


def make_reward_transform(spec: RewardSpec | str, *, task: str | None = None, device=None) -> Transform:
    """The composed transform of ``spec``, of any kind: ``dense`` (the learned reward), ``distance``, ``sparse`` or
    ``env``. A baseline may be given by its name: ``make_reward_transform("distance")``. ``task`` picks the distance
    baseline's gamma and is checked against a learned reward's models."""
    spec = as_spec(spec)
    shaping = dict(mode=spec.mode, scale=spec.scale, success_bonus=spec.success_bonus)
    if spec.kind == "dense":
        return make_learned_reward(spec, task=task, device=device)
    if spec.kind == "distance":
        from tvr_rl.envs import TASKS

        gamma = spec.gamma or (TASKS[task].distance_gamma if task in TASKS else 10.0)
        return Compose(DistanceRewardTransform(gamma=gamma), RewardShaping("distance_reward", **shaping))
    if spec.kind == "sparse":
        return Compose(RewardShaping("success", **shaping))
    return Compose(RewardShaping("reward", **shaping))  # env: the task's own reward


def make_learned_reward(
    spec: RewardSpec, *, task: str | None = None, device=None, models: list[RewardModel] | None = None
) -> LearnedReward:
    """The learned reward of a ``dense`` spec; ``models``: its views' checkpoints already read
    (:func:`load_reward_model`), else each is read here, once."""
    device = torch.device(device or "cpu")
    views = spec.learned_views()
    loaded = models if models is not None else [load_reward_model(view.model, device) for view in views]
    if len(loaded) != len(views):
        raise ValueError(f"one loaded model per view: {len(views)} views, {len(loaded)} models")
    inputs = _inputs(loaded, task, views)
    cameras = [None, *inputs.render.get("extra_cameras", [])]
    tags = [""] if len(views) == 1 else [loaded[0].render.get("camera_name", "main"), *cameras[1:]]
    states: list[StateTransform] = []
    for view, model, camera, tag in zip(views, loaded, cameras, tags, strict=True):
        states += _view_chain(view, model, spec, camera=camera, tag=tag)
    if len(views) > 1:
        states.append(
            MultiViewProgress([f"{VALUE_KEY}_{tag}" for tag in tags], reduce=spec.reduce, weights=spec.weights)
        )
    shaping = RewardShaping(VALUE_KEY, mode=spec.mode, scale=spec.scale, success_bonus=spec.success_bonus)
    return LearnedReward(states, shaping, task=loaded[0].task, inputs=inputs).to(device)


def _view_chain(view: ViewSpec, loaded: RewardModel, spec: RewardSpec, *, camera, tag: str) -> list[StateTransform]:
    """One view's LatentEmbedding -> Eq. (1) -> discounts, writing ``progress[_<tag>]``."""
    from tvr_rl.models import make_embedding_module, make_novelty_module
    from tvr_rl.models.demo_distance import frames_from_anchors, make_demo_novelty_module, pose_anchors

    model, anchors, path = loaded.model, loaded.anchors, loaded.path
    weight = resolve_novelty_weight(view.novelty_weight, anchors, path, view.novelty)
    poses, demo_ref = None, anchors.get("demo_ref")
    if view.demo_weight and view.demo_modality == "pose":
        poses, demo_ref = pose_anchors(anchors, path)
    if view.demo_weight and demo_ref is None:
        raise ValueError(
            f"{path} has no anchors['demo_ref'], so demo_weight={view.demo_weight:g} cannot be applied; retrain it "
            "with `tvr-rl train`, or set demo_weight=0"
        )
    if view.demo_weight:
        recon = weight > 0 and view.novelty == "recon"
        module = make_demo_novelty_module(model, frames_from_anchors(anchors), with_recon=recon, poses=poses)
    elif weight == 0:
        module = make_embedding_module(model)
    elif view.novelty == "recon":
        module = make_novelty_module(model)
    else:
        module = make_demo_novelty_module(model, frames_from_anchors(anchors))
    t = f"_{tag}" if tag else ""
    embedding = LatentEmbedding(
        module,
        camera=camera,
        suffix=tag,
        precision=spec.precision,
        compile=spec.compile,
        task=loaded.task,
        latent_dim=model._config["latent_dim"],
    )
    discounts = bool(weight) or bool(view.demo_weight)
    p_eq1, p = (f"progress_eq1{t}", f"progress{t}") if discounts else (f"progress{t}",) * 2
    chain: list[StateTransform] = [
        embedding,
        ProgressRewardTransform(
            anchors["h_0"], anchors["h_g"], distance=spec.distance, in_key=f"embedding{t}", out_key=p_eq1
        ),
    ]
    current = p_eq1
    if weight:
        error = "recon_error" if view.novelty == "recon" or view.demo_weight else "demo_error"
        ref = anchors.get(NOVELTY_REF_KEY[view.novelty])
        chain.append(NoveltyDiscount(weight, ref, error_key=f"{error}{t}", in_key=current, out_key=p))
        current = p
    if view.demo_weight:
        ref = demo_ref * view.demo_tolerance
        chain.append(
            DemoDiscount(
                view.demo_weight,
                ref,
                mode=view.demo_mode,
                error_key=f"demo_error{t}",
                eq1_key=p_eq1,
                in_key=current,
                out_key=p,
            )
        )
    return chain


def _reads(view: ViewSpec, model: torch.nn.Module) -> list[str]:
    """The observation keys one view reads: its model's, and ``pose`` for the pose demo distance."""
    keys = list(model.static_keys)
    return keys + ["pose"] if view.demo_weight and view.demo_modality == "pose" and "pose" not in keys else keys


def _inputs(loaded: list[RewardModel], task: str | None, views: list[ViewSpec]) -> RewardInputs:
    """The image keys and the camera settings of the views' models; each extra view needs its own camera."""
    from tvr_rl.envs import task_option_defaults, task_options

    tasks = {m.task for m in loaded if m.task is not None}
    if len(tasks) > 1:
        raise ValueError(f"the reward's models were trained on different tasks {sorted(tasks)}; use one task's")
    if task is not None and tasks and tasks != {task}:
        raise ValueError(f"reward model {loaded[0].path} was trained on task {next(iter(tasks))!r}, not {task!r}")
    main = dict(loaded[0].render)
    keys = _reads(views[0], loaded[0].model)
    if len(loaded) == 1:
        return RewardInputs(keys, main)
    task = task or next(iter(tasks), None)
    if task is None or "extra_cameras" not in task_options(task):
        raise ValueError(f"more views need a task that renders extra cameras (the door); {task!r} has none")
    default_camera = task_option_defaults(task)["camera_name"]
    main.setdefault("camera_name", default_camera)
    others = {k: v for k, v in main.items() if k != "camera_name"}
    cameras = [main["camera_name"]]
    for view in loaded[1:]:
        render = dict(view.render)
        camera = render.pop("camera_name", default_camera)
        if camera in cameras:
            raise ValueError(
                f"reward view {view.path} sees camera {camera!r}, as another of the reward's models does: each view "
                "needs its own camera (train one on demos recorded with --env-option camera_name=<another camera>)"
            )
        if render != others:
            raise ValueError(
                f"reward view {view.path} was rendered with {render}, the main model with {others}: the env renders "
                "every camera alike; use models whose demos share those settings"
            )
        cameras.append(camera)
        keys += [f"{key}_{camera}" for key in view.model.static_keys]  # pose: one, not per camera
    return RewardInputs(keys, {**main, "extra_cameras": cameras[1:]})


def reward_inputs(spec: RewardSpec, task: str | None = None) -> RewardInputs:
    """What an env must render for ``spec`` (nothing but ``dense`` reads images), without loading model weights."""
    spec = as_spec(spec)
    if spec.kind != "dense":
        return RewardInputs()
    views = spec.learned_views()
    return _inputs([load_reward_model(view.model, weights=False) for view in views], task, views)


def resolve_model_paths(spec: RewardSpec, resolve) -> RewardSpec:
    """``spec`` with every model path passed through ``resolve`` (e.g. Hydra's ``to_absolute_path``)."""
    from dataclasses import replace

    if spec.kind != "dense":
        return spec
    views = [replace(view, model=str(resolve(view.model))) for view in spec.views]
    return replace(spec, model=str(resolve(spec.model)), views=views)


__all__ = [
    "LearnedReward",
    "as_spec",
    "RewardInputs",
    "RewardModel",
    "load_reward_model",
    "make_learned_reward",
    "make_reward_transform",
    "resolve_model_paths",
    "reward_inputs",
]
