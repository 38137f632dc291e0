"""The three rewards of the paper's comparison as TorchRL transforms: dense (learned), distance, sparse.

Each reads observations of ``("next", ...)`` and writes the reward under ``out_key`` (default
``"reward"``); when it overwrites ``"reward"`` it keeps the env's own reward as ``"env_reward"``, and
``progress_gt`` / ``success`` pass through untouched, so runs always compare on the same yardstick.
``forward(td)`` relabels stored transitions (``td`` with root and ``"next"`` observations) with the
values the transform gives online; ``env_reward`` stays the env's own (a relabel of transitions that already
carry it never overwrites it with an older reward).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from tvr_rl.envs import TASKS
from tvr_rl.rewards.progress import (
    DISTANCES,
    NOVELTY_REF_KEY,
    check_demo_mode,
    check_demo_tolerance,
    check_demo_weight,
    check_novelty,
    check_novelty_weight,
    check_precision,
    latent_distance,
    progress,
    resolve_novelty_weight,
)

ENV_REWARD_KEY = "env_reward"
SUCCESS_KEY = "success"


def _base_task(env) -> str | None:
    """The tvr_rl task under ``env`` when it can be known without starting workers (else None)."""
    from torchrl.envs import TransformedEnv

    from tvr_rl.envs.base import SimEnv

    while isinstance(env, TransformedEnv):
        env = env.base_env
    return env.task if isinstance(env, SimEnv) else None


def check_success_bonus(success_bonus: float | None) -> float:
    """``None`` -> 0 (off); refuse a negative or non-finite bonus."""
    bonus = 0.0 if success_bonus is None else float(success_bonus)
    if not (bonus >= 0 and math.isfinite(bonus)):
        raise ValueError(
            f"success_bonus must be >= 0 (added on every successful step; 0/None: off), got {success_bonus}"
        )
    return bonus


class _ObservationReward(Transform):
    """Base: a reward computed from observations, written at step time (and by ``forward``).

    ``success_bonus`` b (ours, not the paper's; 0: off) adds ``b * success`` to the reward of every transition whose
    s_{t+1} is a success (the ``success`` flag every task emits, the sparse reward's signal).
    """

    def __init__(self, in_keys: Sequence[NestedKey], out_key: str = "reward", success_bonus: float | None = 0.0):
        super().__init__(in_keys=list(in_keys), out_keys=[out_key])
        self.out_key = out_key
        self.success_bonus = check_success_bonus(success_bonus)

    # -- what a subclass defines
    def _reward(self, tensordict: TensorDictBase | None, next_tensordict: TensorDictBase) -> torch.Tensor:
        raise NotImplementedError

    def _extra_reset(self, tensordict_reset: TensorDictBase) -> None:
        """Keys a subclass writes at reset (so that they are in every observation)."""

    def _extra_specs(self, observation_spec: Composite) -> None:
        """Specs of what ``_extra_reset`` and ``_reward`` write besides the reward."""

    # -- TorchRL plumbing
    def _write(self, tensordict, next_tensordict) -> TensorDictBase:
        for key in self.in_keys:
            if key not in next_tensordict.keys(True):
                raise KeyError(
                    f"{type(self).__name__} reads {key!r}, which is missing; "
                    f"keys present: {sorted(map(str, next_tensordict.keys(True, True)))}"
                )
        return self.write_reward(next_tensordict, self._reward(tensordict, next_tensordict))

    def write_reward(self, next_tensordict: TensorDictBase, reward: torch.Tensor) -> TensorDictBase:
        """Write ``reward`` (plus the success bonus) under ``out_key``; the env's own reward moves to ``env_reward``
        once."""
        keys = next_tensordict.keys()
        if self.success_bonus:
            if SUCCESS_KEY not in keys:
                raise KeyError(
                    f"success_bonus={self.success_bonus:g} reads {SUCCESS_KEY!r}, which is missing; keys present: "
                    f"{sorted(map(str, next_tensordict.keys(True, True)))}"
                )
            reward = reward + self.success_bonus * next_tensordict.get(SUCCESS_KEY).to(reward.dtype)
        if self.out_key == "reward" and "reward" in keys and ENV_REWARD_KEY not in keys:
            # The env's own reward, kept once: a relabel of stored transitions finds it already there
            # (and "reward" holding an older training reward).
            next_tensordict.set(ENV_REWARD_KEY, next_tensordict.get("reward"))
        next_tensordict.set(self.out_key, reward.to(torch.float32))
        return next_tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._write(tensordict, next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if self.out_key == "reward":
            tensordict_reset.set(
                ENV_REWARD_KEY, torch.zeros((*tensordict_reset.batch_size, 1), device=tensordict_reset.device)
            )
        self._extra_reset(tensordict_reset)
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Relabel stored transitions: ``tensordict`` holds s_t at the root and s_{t+1} under ``"next"``."""
        self._write(tensordict, tensordict.get("next"))
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        missing = [key for key in self.in_keys if key not in observation_spec.keys(True, True)]
        if missing:
            raise ValueError(
                f"{type(self).__name__} reads {missing}, which the env does not emit; "
                f"its observation keys are {sorted(observation_spec.keys(True, True))}"
            )
        batch, device = observation_spec.shape, observation_spec.device
        if self.out_key == "reward":
            observation_spec[ENV_REWARD_KEY] = Unbounded(shape=(*batch, 1), dtype=torch.float32, device=device)
        self._extra_specs(observation_spec)
        return observation_spec

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        batch = reward_spec.shape
        reward_spec[self.out_key] = Unbounded(shape=(*batch, 1), dtype=torch.float32, device=reward_spec.device)
        return reward_spec


class _ProgressReward(_ObservationReward):
    """Base of the learned rewards: p of s_{t+1} (``mode="progress"``) or p_{t+1} - p_t (``"delta"``), then ``clip``
    and ``scale``; every observation also carries p under ``progress_key``. A subclass defines ``progress_of``."""

    def __init__(
        self,
        in_keys: Sequence[NestedKey],
        out_key: str = "reward",
        *,
        mode: str = "progress",
        clip: tuple[float, float] | None = None,
        scale: float = 1.0,
        progress_key: str = "progress",
        chunk_size: int = 64,
        success_bonus: float | None = 0.0,
    ):
        if mode not in ("progress", "delta"):
            raise ValueError(f"mode must be 'progress' or 'delta', got {mode!r}")
        if clip is not None and not clip[0] < clip[1]:
            raise ValueError(f"clip must be (low, high) with low < high, got {clip}")
        if not int(chunk_size) >= 1:
            raise ValueError(f"chunk_size must be >= 1 images per forward pass, got {chunk_size}")
        super().__init__(in_keys, out_key, success_bonus)
        self.mode, self.clip, self.scale = mode, clip, float(scale)
        self.progress_key = progress_key
        self.chunk_size = int(chunk_size)

    def progress_of(self, tensordict: TensorDictBase) -> torch.Tensor:
        """p of the observations in ``tensordict`` (any batch shape), ``[..., 1]``."""
        raise NotImplementedError

    task: str | None = None  # the task the model(s) were trained on (a subclass sets it); checked against the env's

    def set_container(self, container) -> None:
        super().set_container(container)
        env_task = _base_task(self.parent) if self.parent is not None else None
        if self.task is not None and env_task is not None and env_task != self.task:
            raise ValueError(
                f"this reward model was trained on task {self.task!r}, the env is {env_task!r}; train one on {env_task!r}"
            )

    def _reward(self, tensordict, next_tensordict) -> torch.Tensor:
        p_next = self.progress_of(next_tensordict)
        next_tensordict.set(self.progress_key, p_next)
        p_now = None
        if self.mode == "delta":
            p_now = tensordict.get(self.progress_key, None) if tensordict is not None else None
            if p_now is None:
                p_now = self.progress_of(tensordict)
        return self.reward_from(p_now, p_next)

    def reward_from(self, p_now: torch.Tensor | None, p_next: torch.Tensor) -> torch.Tensor:
        """The reward of a transition from p of s_t (used by ``mode="delta"`` only) and p of s_{t+1}."""
        reward = p_next if self.mode == "progress" else p_next - p_now
        if self.clip is not None:
            reward = reward.clamp(*self.clip)
        return reward * self.scale

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.mode == "delta":
            tensordict.set(self.progress_key, self.progress_of(tensordict))
        return super().forward(tensordict)

    def _extra_reset(self, tensordict_reset: TensorDictBase) -> None:
        tensordict_reset.set(self.progress_key, self.progress_of(tensordict_reset))

    def _extra_specs(self, observation_spec: Composite) -> None:
        batch = observation_spec.shape
        observation_spec[self.progress_key] = Unbounded(
            shape=(*batch, 1), dtype=torch.float32, device=observation_spec.device
        )


class ProgressRewardTransform(_ProgressReward):
    """The learned dense reward: p = 1 - d(h(s), h(s_g)) / d(h(s_0), h(s_g))  (Eq. (1)).

    Args:
        embedding: a ``TensorDictModule`` reading the static modalities (its ``in_keys``, nested keys kept whole)
            and writing the embedding ``[..., Z]`` under its first out_key (``"embedding"`` with
            ``tvr_rl.models.make_embedding_module``).
        h_0, h_g: the start and goal anchors ``[Z]`` (saved in the checkpoint).
        out_key: where the reward goes (``"reward"``: the env's own moves to ``"env_reward"``).
        distance: ``"l2"`` or ``"cosine"``.
        mode: ``"progress"`` (reward p_{t+1}) or ``"delta"`` (p_{t+1} - p_t, potential-based shaping).
        clip: optional ``(low, high)`` applied to the reward before ``scale``.
        scale: multiplies the reward.
        task: the task the model was trained on; attaching to an env of another task raises.
        novelty_weight: w of the novelty-discounted progress ``p - w * max(0, ln(e / recon_ref))`` (ours, not the
            paper's; :func:`tvr_rl.rewards.progress.progress`); needs ``embedding`` to write ``"recon_error"`` too
            (``tvr_rl.models.make_novelty_module``) and ``recon_ref``. 0: Eq. (1) alone.
        recon_ref: the novelty's reference error ``e_ref`` (``anchors["recon_ref"]``, or ``anchors["demo_ref"]`` for
            the demo-distance novelty, whose module writes ``"demo_error"``).
        demo_weight: v of the near-goal demo discount ``- v * clip(p, 0, 1) * max(0, ln(e_demo / demo_ref))`` (ours,
            :func:`tvr_rl.rewards.progress.progress`): needs ``embedding`` to write ``"demo_error"``
            (``make_demo_novelty_module(..., with_recon=True)`` beside the reconstruction novelty). 0: off.
        demo_mode: how that discount applies (ours): ``"subtract"`` or ``"scale"``
            (:func:`tvr_rl.rewards.progress.progress`).
        demo_ref: its reference distance (``anchors["demo_ref"]``; ``from_checkpoint(..., demo_tolerance=kappa)``
            passes ``kappa * anchors["demo_ref"]``: with kappa < 1 the discount starts closer to the demos' frames).
        chunk_size: most images per forward pass of the encoder (a relabel of a collected batch runs in
            chunks of this size: batched inference at a bounded memory).
        precision: ``"float32"`` or ``"bfloat16"`` (ours, for speed: :data:`PRECISIONS`); Eq. (1) and the
            discounts are computed in float32 from the model's outputs either way.
        success_bonus: b added on every transition into a successful state, after ``clip`` and ``scale`` (ours;
            0: off; every reward of this module has it).
        camera: read the images of the env's extra camera of that name (``pixels_<camera>``, ``depth_<camera>``: the
            door's ``extra_cameras``) instead of ``pixels``/``depth`` (ours; ``None``: the env's own camera), for a
            model whose demos saw that camera (:class:`MinProgressRewardTransform`).

    ``from_checkpoint(path, novelty="recon" | "demo", novelty_weight=None)`` picks the novelty measure (ours:
    ``demo`` is the image distance to the nearest demo frame, :mod:`tvr_rl.rewards.demo_distance`) and takes
    ``novelty_weight=DEFAULT_NOVELTY_WEIGHT`` (2) for checkpoints that carry
    ``recon_ref``: off the demos' path Eq. (1) alone ranks states the wrong way (docs/results/reward_quality.md).
    ``from_checkpoint(path, demo_weight=v, demo_modality="pose")`` makes the near-goal demo discount compare the
    env's ``pose`` with the demo frames' poses instead of the images (ours; :class:`tvr_rl.rewards.demo_distance.
    PoseDistance`; the module then reads ``pose`` too).

    Every observation also carries ``"progress"`` ``[1]``, p of that state. The encoder runs in eval
    mode under ``no_grad``; outside a ``ParallelEnv`` it encodes the whole batch in one forward pass.

    Two ways to use it: in the env (``TransformedEnv(env, transform)``: the reward at every step, one image
    per forward pass), or on collected transitions (``transform(batch)``, e.g. once per collector batch:
    the same numbers up to float round-off, the encoder at its batched speed; ``tvr_rl.rl.BatchedReward``
    is the SAC recipe's default, ``reward_mode=batched``).

    Examples:
        With the lap-joint model committed with the docs (run from the repository root; any ``tvr-rl train``
        output works the same):

        >>> from tvr_rl.envs import make_env
        >>> from torchrl.envs import TransformedEnv
        >>> reward = ProgressRewardTransform.from_checkpoint("docs/results/models/lap_joint")
        >>> env = TransformedEnv(make_env("lap_joint", image_size=64, seed=0), reward)
        >>> td = env.rollout(3)
        >>> td["next", "reward"].shape, td["next", "env_reward"].shape
        (torch.Size([3, 1]), torch.Size([3, 1]))
    """

    def __init__(
        self,
        embedding: torch.nn.Module,
        h_0: torch.Tensor,
        h_g: torch.Tensor,
        *,
        out_key: str = "reward",
        distance: str = "l2",
        mode: str = "progress",
        clip: tuple[float, float] | None = None,
        scale: float = 1.0,
        task: str | None = None,
        progress_key: str = "progress",
        novelty_weight: float = 0.0,
        recon_ref: torch.Tensor | float | None = None,
        demo_weight: float = 0.0,
        demo_ref: torch.Tensor | float | None = None,
        demo_mode: str = "subtract",
        chunk_size: int = 64,
        precision: str = "float32",
        success_bonus: float | None = 0.0,
        camera: str | None = None,
    ):
        check_precision(precision)
        if distance not in DISTANCES:
            raise ValueError(f"distance must be one of {DISTANCES}, got {distance!r}")
        if camera is not None and not (isinstance(camera, str) and camera.isidentifier()):
            raise ValueError(f"camera must be the name of an extra camera of the env (e.g. 'birdview'), got {camera!r}")
        h_0, h_g = torch.as_tensor(h_0, dtype=torch.float32), torch.as_tensor(h_g, dtype=torch.float32)
        span = float(latent_distance(h_0, h_g, distance))
        if not span > 1e-6:
            raise ValueError(
                f"the anchors coincide: d(h(s_0), h(s_g)) = {span:.3g} under {distance!r}, so Eq. (1) is undefined; "
                "retrain the model (or use demos whose first and last observations differ)"
            )
        novelty_weight = check_novelty_weight(novelty_weight)
        error_keys = [key for key in ("recon_error", "demo_error") if key in embedding.out_keys]
        if novelty_weight > 0 and (recon_ref is None or not error_keys):
            raise ValueError(
                f"novelty_weight={novelty_weight} needs recon_ref and an embedding module that writes 'recon_error' "
                "(tvr_rl.models.make_novelty_module) or 'demo_error' (tvr_rl.rewards.demo_distance."
                f"make_demo_novelty_module); got recon_ref={recon_ref}, out_keys={embedding.out_keys}"
            )
        self.error_key = error_keys[0] if error_keys else None
        demo_weight = check_demo_weight(demo_weight)
        if demo_weight > 0 and (demo_ref is None or "demo_error" not in embedding.out_keys):
            raise ValueError(
                f"demo_weight={demo_weight} needs demo_ref and an embedding module that writes 'demo_error' "
                "(tvr_rl.rewards.demo_distance.make_demo_novelty_module(..., with_recon=True)); "
                f"got demo_ref={demo_ref}, out_keys={embedding.out_keys}"
            )
        if demo_weight > 0 and novelty_weight > 0 and self.error_key == "demo_error":
            raise ValueError(
                "demo_weight > 0 goes with novelty='recon' (novelty='demo' already discounts by the demo "
                "distance everywhere); pass one of them"
            )
        # The model's image keys, and the env's keys they are read from (``pixels_<camera>`` for an extra camera).
        self.model_keys = list(embedding.in_keys)
        env_keys = self.model_keys if camera is None else [f"{key}_{camera}" for key in self.model_keys]
        super().__init__(
            env_keys,
            out_key,
            mode=mode,
            clip=clip,
            scale=scale,
            progress_key=progress_key,
            chunk_size=chunk_size,
            success_bonus=success_bonus,
        )
        self.camera = camera
        self.embedding_key: NestedKey = embedding.out_keys[0]
        self.embedding = embedding.eval()
        self.embedding.requires_grad_(False)
        self.register_buffer("h_0", h_0)
        self.register_buffer("h_g", h_g)
        self.distance = distance
        self.task = task
        self.novelty_weight = float(novelty_weight)
        self.novelty = "demo" if self.error_key == "demo_error" else "recon"
        self.precision = precision
        self.demo_weight = demo_weight
        self.demo_mode = check_demo_mode(demo_mode)
        self.register_buffer("demo_ref", torch.as_tensor(1.0 if demo_ref is None else demo_ref, dtype=torch.float32))
        self.register_buffer("recon_ref", torch.as_tensor(1.0 if recon_ref is None else recon_ref, dtype=torch.float32))

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, device=None, **options) -> ProgressRewardTransform:
        """Build the transform from a ``tvr-rl train`` checkpoint (file or directory)."""
        from tvr_rl.models import make_embedding_module, make_novelty_module
        from tvr_rl.rewards.demo_distance import (
            check_demo_modality,
            frames_from_anchors,
            make_demo_novelty_module,
            pose_anchors,
        )
        from tvr_rl.training import load_checkpoint, load_model
        from tvr_rl.training.checkpoint import checkpoint_task

        model, anchors = load_model(path, device=device or "cpu")
        task = options.pop("task", None) or checkpoint_task(load_checkpoint(path)["config"])
        novelty = check_novelty(options.pop("novelty", None) or "recon")
        weight = resolve_novelty_weight(options.pop("novelty_weight", None), anchors, path, novelty)
        demo_weight = check_demo_weight(options.pop("demo_weight", None))
        demo_tolerance = check_demo_tolerance(options.pop("demo_tolerance", None))
        demo_modality = check_demo_modality(options.pop("demo_modality", None))
        poses, demo_ref = None, anchors.get("demo_ref")
        if demo_weight > 0 and demo_modality == "pose":  # the pose demo distance (ours)
            poses, demo_ref = pose_anchors(anchors, path)
        if demo_weight > 0 and demo_ref is None:
            raise ValueError(
                f"{path} has no anchors['demo_ref'], so demo_weight={demo_weight} cannot be applied; "
                "retrain it with `tvr-rl train` (or add them with tvr_rl.rewards.demo_distance.demo_anchors)"
            )
        if demo_weight > 0:
            # beside the recon novelty; with novelty="demo" the constructor refuses the pair (one demo error)
            module = make_demo_novelty_module(
                model, frames_from_anchors(anchors), with_recon=weight > 0 and novelty == "recon", poses=poses
            )
        elif weight == 0:
            module = make_embedding_module(model)
        elif novelty == "recon":
            module = make_novelty_module(model)
        else:
            module = make_demo_novelty_module(model, frames_from_anchors(anchors))
        transform = cls(
            module,
            anchors["h_0"],
            anchors["h_g"],
            task=task,
            novelty_weight=weight,
            recon_ref=anchors.get(NOVELTY_REF_KEY[novelty]),
            demo_weight=demo_weight,
            demo_ref=demo_ref * demo_tolerance if demo_ref is not None else None,
            **options,
        )
        return transform if device is None else transform.to(device)

    def train(self, mode: bool = True):
        super().train(mode)
        self.embedding.eval()  # a reward model never trains inside an env
        return self

    @torch.no_grad()
    def progress_of(self, tensordict: TensorDictBase, base: torch.Tensor | None = None) -> torch.Tensor:
        """p of the observations in ``tensordict`` (any batch shape), ``[..., 1]``, ``chunk_size`` images at a time.

        ``base`` (``[..., 1]``, optional): a progress that takes Eq. (1)'s place under the novelty and demo discounts
        (:func:`tvr_rl.rewards.progress.progress`; the diagnostic ``oracle_progress``, not a method)."""
        inputs = tensordict.select(*self.in_keys)
        if self.camera is not None:  # the extra camera's images under the names the model reads
            for env_key, model_key in zip(self.in_keys, self.model_keys, strict=True):
                inputs.rename_key_(env_key, model_key)
        shape = inputs.batch_size
        flat = inputs.reshape(-1)
        bases = None if base is None else base.reshape(-1).to(self.h_0.device)
        chunks = [
            self._progress_flat(
                flat[i : i + self.chunk_size], None if bases is None else bases[i : i + self.chunk_size]
            )
            for i in range(0, flat.shape[0], self.chunk_size)
        ]
        p = torch.cat(chunks) if chunks else torch.zeros(0, device=self.h_0.device)
        return p.reshape(*shape, 1).to(tensordict.device)

    def _progress_flat(self, inputs: TensorDictBase, base: torch.Tensor | None = None) -> torch.Tensor:
        device = self.h_0.device
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=self.precision == "bfloat16"):
            out = self.embedding(inputs.to(device))
        if self.precision != "float32":
            out = out.apply(lambda x: x.float() if x.is_floating_point() else x)
        return progress(
            out[self.embedding_key],
            self.h_0,
            self.h_g,
            self.distance,
            recon_error=out.get(self.error_key, None) if self.error_key else None,
            recon_ref=self.recon_ref,
            novelty_weight=self.novelty_weight,
            demo_error=out.get("demo_error", None) if self.demo_weight else None,
            demo_ref=self.demo_ref,
            demo_weight=self.demo_weight,
            demo_mode=self.demo_mode,
            base=base,
        )


VIEWS_REDUCE = ("min", "mean")
"""How :class:`MinProgressRewardTransform` combines its views' p: ``min`` (the default: every view must see progress)
or ``mean`` (ours, for views of different things, e.g. one that sees the arm's approach and one that sees only the
door, ``handleview_masked``: the approach pays through the first, the door's state through the second)."""


def check_view_weights(weights: Sequence[float] | None, n: int, reduce: str) -> list[float] | None:
    """``weights`` of a ``reduce="mean"`` of ``n`` views as floats, or a one-line error naming the bad value."""
    if weights is None:
        return None
    weights = list(weights)
    if reduce != "mean":
        raise ValueError(f"view weights {weights} weight a mean; pass reduce='mean' (reward_views_reduce=mean) too")
    if len(weights) != n:
        raise ValueError(
            f"view weights {weights} need one weight per model ({n}: reward_model first, then each reward_views entry)"
        )
    try:
        weights = [float(w) for w in weights]
    except (TypeError, ValueError):
        raise ValueError(f"view weights {weights} must be numbers >= 0 with a positive sum") from None
    if not all(w >= 0 for w in weights) or not sum(weights) > 0:
        raise ValueError(f"view weights {weights} must be numbers >= 0 with a positive sum, e.g. [0.1, 0.9]")
    return weights


class MinProgressRewardTransform(_ProgressReward):
    """A learned reward several views must agree on (ours, not the paper's): p = min_k p_k over learned rewards that
    each see the scene from their own camera, then ``mode``, ``clip`` and ``scale`` as in
    :class:`ProgressRewardTransform`.

    One camera's progress can be fooled by a state the other ranks low (on the door, measured: the side camera
    pays a closed door with the gripper at the handle 0.99, the camera above pays the arm stretched away from the
    door 0.6-0.9; each such state gets far less from the other camera, docs/results/door_sac.md): the minimum is
    high only where every view sees progress.

    Args:
        members: the learned rewards (each a :class:`ProgressRewardTransform` reading its own camera's keys, e.g.
            ``camera="birdview"`` for a model trained on that camera's demos); their own ``mode``, ``clip``,
            ``scale`` and ``success_bonus`` are not used, only their ``progress_of``.
        mode, clip, scale, out_key, progress_key, success_bonus: as in :class:`ProgressRewardTransform`.
        reduce: ``"min"`` (the default) or ``"mean"`` of the members' p (:data:`VIEWS_REDUCE`).
        weights: with ``reduce="mean"`` (ours): one weight >= 0 per member, the mean then sum_k w_k p_k / sum_k w_k
            (``None``: equal weights), e.g. ``[0.1, 0.9]`` to keep a view that can be fooled by the arm's pose to a
            tenth of the reward.

    Every observation carries ``"progress"``, the minimum (:meth:`members_progress` gives each member's).
    :meth:`from_checkpoints` builds it from ``tvr-rl train`` checkpoints of the same task.
    """

    def __init__(
        self,
        members: Sequence[ProgressRewardTransform],
        *,
        out_key: str = "reward",
        mode: str = "progress",
        clip: tuple[float, float] | None = None,
        scale: float = 1.0,
        progress_key: str = "progress",
        success_bonus: float | None = 0.0,
        reduce: str = "min",
        weights: Sequence[float] | None = None,
    ):
        members = list(members)
        if reduce not in VIEWS_REDUCE:
            raise ValueError(f"reduce must be one of {list(VIEWS_REDUCE)} (how the views' p combine), got {reduce!r}")
        weights = check_view_weights(weights, len(members), reduce)
        if len(members) < 2 or not all(isinstance(m, ProgressRewardTransform) for m in members):
            raise ValueError(
                f"MinProgressRewardTransform needs >= 2 ProgressRewardTransforms (one per camera), got {members!r}"
            )
        tasks = {m.task for m in members if m.task is not None}
        if len(tasks) > 1:
            raise ValueError(f"the members' models were trained on different tasks {sorted(tasks)}; use one task's")
        keys = [list(m.in_keys) for m in members]
        if any(a == b for i, a in enumerate(keys) for b in keys[i + 1 :]):
            raise ValueError(
                f"two members read the same images {keys}: give each its own camera (camera=<extra camera>)"
            )
        in_keys = [key for member_keys in keys for key in member_keys]
        super().__init__(
            in_keys,
            out_key,
            mode=mode,
            clip=clip,
            scale=scale,
            progress_key=progress_key,
            chunk_size=min(m.chunk_size for m in members),
            success_bonus=success_bonus,
        )
        self.members = torch.nn.ModuleList(members)
        self.task = next(iter(tasks), None)
        self.reduce = reduce
        self.weights = weights
        if weights is not None:
            w = torch.tensor(weights, dtype=torch.float32)
            self.register_buffer("_weights", w / w.sum(), persistent=False)

    @classmethod
    def from_checkpoints(
        cls,
        paths: Sequence[str | os.PathLike],
        cameras: Sequence[str | None],
        device=None,
        member_options: Sequence[dict] | None = None,
        **options,
    ) -> MinProgressRewardTransform:
        """One member per checkpoint, ``cameras[k]`` the extra camera member k reads (``None``: the env's own
        camera). ``options`` are :meth:`ProgressRewardTransform.from_checkpoint`'s for every member (``mode``,
        ``clip``, ``scale``, ``success_bonus``, ``progress_key``: this transform's), ``member_options[k]`` member
        k's own (e.g. ``{"novelty_weight": 0}``: Eq. (1) alone for that camera)."""
        member_options = list(member_options) if member_options is not None else [{} for _ in paths]
        if not len(paths) == len(cameras) == len(member_options):
            raise ValueError(
                f"one camera and one options dict per checkpoint: got {len(paths)} checkpoints, "
                f"cameras={list(cameras)}, {len(member_options)} member_options"
            )
        own = {
            key: options.pop(key)
            for key in ("mode", "clip", "scale", "success_bonus", "progress_key", "out_key", "reduce", "weights")
            if key in options
        }
        members = [
            ProgressRewardTransform.from_checkpoint(path, device=device, camera=camera, **{**options, **mine})
            for path, camera, mine in zip(paths, cameras, member_options, strict=True)
        ]
        return cls(members, **own)

    def train(self, mode: bool = True):
        super().train(mode)
        self.members.eval()
        return self

    @torch.no_grad()
    def members_progress(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Each member's p of the observations in ``tensordict``, ``[..., 1, K]``."""
        return torch.stack([m.progress_of(tensordict) for m in self.members], dim=-1)

    @torch.no_grad()
    def progress_of(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The smallest of the members' p (``reduce="mean"``: their mean, weighted with ``weights``), ``[..., 1]``."""
        p = self.members_progress(tensordict)
        if self.reduce == "min":
            return p.amin(dim=-1)
        if self.weights is None:
            return p.mean(dim=-1)
        return (p * self._weights.to(p.dtype)).sum(dim=-1)


class DistanceRewardTransform(_ObservationReward):
    """The hand-crafted baseline: -gamma * ||x_t - x_g||_2 (paper, Sec. IV-B).

    Args:
        position_key, goal_key: the two ``[3]`` keys (our tasks emit ``position`` and ``goal_position``).
        gamma: the scale (per task: :attr:`tvr_rl.envs.TaskInfo.distance_gamma`, 10 for the lap joint, whose
            start is ~0.1 m from the seat, 2 for the door).
        out_key: where the reward goes.
        success_bonus: b added on every transition into a successful state (ours; 0: off).
    """

    def __init__(
        self,
        position_key: str = "position",
        goal_key: str = "goal_position",
        *,
        gamma: float = 10.0,
        out_key: str = "reward",
        success_bonus: float | None = 0.0,
    ):
        if not gamma > 0:
            raise ValueError(f"gamma must be > 0, got {gamma}")
        super().__init__([position_key, goal_key], out_key, success_bonus)
        self.position_key, self.goal_key = position_key, goal_key
        self.gamma = float(gamma)

    def _reward(self, tensordict, next_tensordict) -> torch.Tensor:
        gamma = self.gamma
        x, goal = next_tensordict.get(self.position_key), next_tensordict.get(self.goal_key)
        return -gamma * (x - goal).norm(dim=-1, keepdim=True)


class SparseRewardTransform(_ObservationReward):
    """The sparse baseline: ``scale`` on success, else 0 — the only reward that reads ``success`` (besides the
    ``success_bonus`` option of every reward)."""

    def __init__(
        self,
        success_key: str = SUCCESS_KEY,
        *,
        scale: float = 1.0,
        out_key: str = "reward",
        success_bonus: float | None = 0.0,
    ):
        super().__init__([success_key], out_key, success_bonus)
        self.success_key, self.scale = success_key, float(scale)

    def _reward(self, tensordict, next_tensordict) -> torch.Tensor:
        return next_tensordict.get(self.success_key).to(torch.float32) * self.scale


class EnvRewardTransform(_ObservationReward):
    """The task's own reward, kept as the training reward (a reference row: the door's is robosuite's shaped
    reward; the lap joint's is 1 on success, like ``sparse``). Also copied to ``env_reward`` like the others."""

    def __init__(self, out_key: str = "reward", success_bonus: float | None = 0.0):
        super().__init__([], out_key, success_bonus)

    def _reward(self, tensordict, next_tensordict) -> torch.Tensor:
        return next_tensordict.get("reward")


class PoseErrorRewardTransform(_ObservationReward):
    """A diagnostic reference, **not a method** (ours): the ground-truth pose error as the reward,
    ``-gamma * (||x - x_g|| + rot_weight * ||theta||)`` with ``theta`` the held object's rotation vector relative to
    the goal (the lap joint's ``pose``: B's position and rotation vector; the seat is unrotated). It is the distance
    baseline completed with the rotation, the error the lap joint's ``progress_gt`` is made of (``1 - error / the
    episode's initial error``), unclipped: privileged state, dense and right everywhere, so it measures what SAC does
    at a preset with a reward no learned one can be expected to beat.

    Args:
        pose_key: ``[..., 6]`` position and rotation vector (the lap joint emits ``pose``).
        goal_key: ``[..., 3]`` the goal position.
        gamma: the scale (per task, as the distance baseline's: :attr:`~tvr_rl.envs.TaskInfo.distance_gamma`, 10 for
            the lap joint).
        rot_weight: metres per radian (0.05: the lap joint's ``PROGRESS_ROT_WEIGHT``, as in ``progress_gt``).
    """

    def __init__(
        self,
        pose_key: str = "pose",
        goal_key: str = "goal_position",
        *,
        gamma: float = 10.0,
        rot_weight: float = 0.05,
        out_key: str = "reward",
        success_bonus: float | None = 0.0,
    ):
        if not gamma > 0 or not rot_weight >= 0:
            raise ValueError(f"gamma must be > 0 and rot_weight >= 0, got gamma={gamma}, rot_weight={rot_weight}")
        super().__init__([pose_key, goal_key], out_key, success_bonus)
        self.pose_key, self.goal_key = pose_key, goal_key
        self.gamma, self.rot_weight = float(gamma), float(rot_weight)

    def _reward(self, tensordict, next_tensordict) -> torch.Tensor:
        pose, goal = next_tensordict.get(self.pose_key), next_tensordict.get(self.goal_key)
        error = (pose[..., :3] - goal).norm(dim=-1, keepdim=True) + self.rot_weight * pose[..., 3:6].norm(
            dim=-1, keepdim=True
        )
        return -self.gamma * error


REWARDS = ("dense", "distance", "sparse", "env", "pose_error")
"""The paper's three rewards, ``env``: the task's own reward (a reference, e.g. robosuite's shaped door reward), and
``pose_error``: the ground-truth pose error (a diagnostic ceiling, privileged state, lap joint; not a method)."""


def make_reward_transform(
    kind: str,
    *,
    task: str | None = None,
    reward_model: str | os.PathLike | None = None,
    device=None,
    views: Sequence[tuple[str | os.PathLike, str, dict]] = (),
    **options,
) -> Transform:
    """The reward transform of the comparison by name: ``dense`` (needs ``reward_model``), ``distance``, ``sparse``,
    or ``env`` (the task's own reward, a reference).

    ``views`` (``dense`` only; ours): more learned rewards as ``(checkpoint, camera, options)``, each reading the
    env's extra camera ``camera``; the reward is then a :class:`MinProgressRewardTransform` of ``reward_model`` (the
    env's own camera, ``options``) and the views (``options`` updated by their own).

    ``task`` picks the distance baseline's ``gamma`` (its :attr:`~tvr_rl.envs.TaskInfo.distance_gamma`; the
    transform's default for no or an unregistered task) and is checked against the reward model's task for ``dense``.
    """
    if kind == "dense":
        if reward_model is None:
            raise ValueError("reward 'dense' needs reward_model=<checkpoint of tvr-rl train>")
        if not os.path.exists(reward_model):
            raise FileNotFoundError(f"reward model {reward_model} does not exist; train one with `tvr-rl train`")
        reduce = options.pop("views_reduce", None) or "min"
        weights = options.pop("views_weights", None)
        if (reduce != "min" or weights is not None) and not views:
            what = f"views_reduce={reduce!r}" if weights is None else f"views_weights={list(weights)}"
            raise ValueError(f"{what} combines several views' rewards; pass views (reward_views) too")
        for path, _, _ in views:
            if not os.path.exists(path):
                raise FileNotFoundError(f"reward view model {path} does not exist; train one with `tvr-rl train`")
        if views:
            transform = MinProgressRewardTransform.from_checkpoints(
                [reward_model, *(path for path, _, _ in views)],
                [None, *(camera for _, camera, _ in views)],
                device=device,
                member_options=[{}, *(mine for _, _, mine in views)],
                reduce=reduce,
                weights=weights,
                **options,
            )
        else:
            transform = ProgressRewardTransform.from_checkpoint(reward_model, device=device, **options)
        if task is not None and transform.task is not None and transform.task != task:
            raise ValueError(f"reward model {reward_model} was trained on task {transform.task!r}, not {task!r}")
        return transform
    if views:
        raise ValueError(f"views (more cameras' learned rewards) go with reward 'dense', not {kind!r}")
    if kind in ("distance", "pose_error") and task in TASKS:
        options.setdefault("gamma", TASKS[task].distance_gamma)  # pose_error: the distance baseline + rotation
    if kind == "distance":
        return DistanceRewardTransform(**options)
    if kind == "sparse":
        return SparseRewardTransform(**options)
    if kind == "env":
        return EnvRewardTransform(**options)
    if kind == "pose_error":
        return PoseErrorRewardTransform(**options)
    raise ValueError(f"unknown reward {kind!r}; valid rewards: {list(REWARDS)}")
