"""Every reward (learned ``dense``, ``distance``, ``sparse``, ``env``) as small TorchRL transforms, one job each.

The learned reward reads like the method::

    LatentEmbedding          the model's latent h(s) (and its novelty errors) of each state's images
    ProgressRewardTransform  p = 1 - d(h(s), h(s_g)) / d(h(s_0), h(s_g))          Eq. (1), the paper's reward
    NoveltyDiscount          p - w * max(0, ln(e_recon / e_ref))                    ours
    DemoDiscount             p - v * clip(p_eq1, 0, 1) * max(0, ln(e_demo / ref))   ours
    MultiViewProgress        min or weighted mean of several cameras' p             ours
    RewardShaping            the transition's reward: p or its delta, clip, scale, success bonus

The baselines are a state value and the same shaping step: ``DistanceRewardTransform`` (-gamma ||x - x_g||) then
``RewardShaping``; sparse is ``RewardShaping`` of ``success``; ``env`` is ``RewardShaping`` of the env's own reward.
:func:`tvr_rl.rewards.make_reward_transform` composes them from a :class:`~tvr_rl.rewards.RewardSpec`.

The state transforms write their keys at reset and at every step (on s_{t+1}); on stored transitions
(``transform(td)``, ``td`` holding s_t at the root and s_{t+1} under ``"next"``) they write both states'.
``RewardShaping`` writes ``("next", "reward")`` and keeps the env's own reward as ``env_reward``; ``progress_gt``
and ``success`` pass through untouched, so runs always compare on the same yardstick.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from tvr_rl.rewards.progress import latent_distance, novelty

ENV_REWARD_KEY = "env_reward"
SUCCESS_KEY = "success"


def _missing(keys: Sequence[NestedKey], td: TensorDictBase, who: str) -> None:
    present = set(td.keys(True))
    missing = [key for key in keys if key not in present]
    if missing:
        raise KeyError(
            f"{who} reads {missing}, which are missing; keys present: {sorted(map(str, td.keys(True, True)))}"
        )


class StateTransform(Transform):
    """Base of the state transforms: ``out_keys`` of a state from its ``in_keys``, ``[..., 1]`` float32 values by
    default (a subclass defines :meth:`compute`, and :meth:`out_specs` for other shapes)."""

    def compute(self, td: TensorDictBase) -> dict[NestedKey, torch.Tensor]:
        raise NotImplementedError

    def _call(self, td: TensorDictBase) -> TensorDictBase:
        _missing(self.in_keys, td, type(self).__name__)
        for key, value in self.compute(td).items():
            td.set(key, value)
        return td

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(next_tensordict)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Stored transitions: s_t at the root, s_{t+1} under ``"next"`` (both labelled); a lone state: itself."""
        self._call(tensordict)
        if "next" in tensordict.keys():
            self._call(tensordict.get("next"))
        return tensordict

    def out_specs(self, batch: torch.Size, device) -> dict[NestedKey, Unbounded]:
        return {key: Unbounded(shape=(*batch, 1), dtype=torch.float32, device=device) for key in self.out_keys}

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        missing = [key for key in self.in_keys if key not in observation_spec.keys(True, True)]
        if missing:
            raise ValueError(
                f"{type(self).__name__} reads {missing}, which the env does not emit; "
                f"its observation keys are {sorted(map(str, observation_spec.keys(True, True)))}"
            )
        for key, spec in self.out_specs(observation_spec.shape, observation_spec.device).items():
            observation_spec[key] = spec
        return observation_spec


class LatentEmbedding(StateTransform):
    """The model's latent ``h(s)`` of each state's images, and the errors its novelty discounts read.

    Args:
        module: a ``TensorDictModule`` reading the model's image keys and writing the embedding ``[..., Z]`` first,
            then scalar errors (``tvr_rl.models.make_embedding_module``, ``make_novelty_module``,
            ``tvr_rl.models.demo_distance.make_demo_novelty_module``).
        camera: read the env's extra camera of that name (``pixels_<camera>``) instead of ``pixels``.
        suffix: appended to every key written (``"embedding_<suffix>"``), one per view of a multi-view reward.
        chunk_size: most images per forward pass (a batch is encoded in chunks: bounded memory).
        precision: ``"float32"`` or ``"bfloat16"`` (the model under ``torch.autocast``; outputs in float32).
        task: the task the model was trained on; attaching to an env of another task raises.
        latent_dim: Z, for the embedding's spec.
        compile: run the module through ``torch.compile``: compiled on the first chunk, and once more, with a dynamic
            batch size, when a chunk of another size comes (torch's automatic dynamic shapes), so a batched reward
            compiles twice however its batches vary. The first call of each chunk size is timed into
            :attr:`compile_seconds` (any later recompilation included).

    The model runs in eval mode under ``no_grad``; the outputs land on the input's device.
    """

    def __init__(
        self,
        module: torch.nn.Module,
        *,
        camera: str | None = None,
        suffix: str = "",
        chunk_size: int = 64,
        precision: str = "float32",
        task: str | None = None,
        latent_dim: int | None = None,
        compile: bool = False,
    ):
        if camera is not None and not (isinstance(camera, str) and camera.isidentifier()):
            raise ValueError(f"camera={camera!r} must be the name of an extra camera of the env (e.g. 'birdview')")
        if not int(chunk_size) >= 1:
            raise ValueError(f"chunk_size={chunk_size} must be >= 1 images per forward pass")
        self.model_keys = list(module.in_keys)
        self.module_keys = list(module.out_keys)
        tail = f"_{suffix}" if suffix else ""
        super().__init__(
            in_keys=[f"{key}_{camera}" if camera and key in ("pixels", "depth") else key for key in self.model_keys],
            out_keys=[f"{key}{tail}" for key in self.module_keys],
        )
        self.module = module.eval()
        self.module.requires_grad_(False)
        self.camera, self.chunk_size, self.precision, self.task = camera, int(chunk_size), precision, task
        self.latent_dim = latent_dim
        self.compile = bool(compile)
        self.compile_seconds = 0.0  # time of the first call of each input shape, with compile
        self._compiled_shapes: set[tuple] = set()

    def __getstate__(self):  # a compiled function is not copied (clone, a worker's env): it is made again there
        state = super().__getstate__()
        state.pop("_compiled", None)
        return state

    def _forward(self, inputs: TensorDictBase) -> TensorDictBase:
        """The module on one chunk, compiled with ``compile`` (the first call of a new shape timed)."""
        if not self.compile:
            return self.module(inputs)
        compiled = self.__dict__.get("_compiled")
        if compiled is None:  # kept out of the module tree: not a submodule, not in the state dict
            compiled = self.__dict__["_compiled"] = torch.compile(self.module)
        shape = tuple(inputs.batch_size)
        if shape in self._compiled_shapes:
            return compiled(inputs)
        start = time.perf_counter()
        try:
            out = compiled(inputs)
        except torch._dynamo.exc.BackendCompilerFailed as err:  # inductor's C++ toolchain missing or failing
            raise RuntimeError(
                f"torch.compile of the reward model failed ({type(err).__name__}: {str(err).splitlines()[0][:200]}); "
                "set reward.compile=false, or install a C++ compiler for torch's inductor"
            ) from err
        self.compile_seconds += time.perf_counter() - start
        self._compiled_shapes.add(shape)
        return out

    def train(self, mode: bool = True):
        super().train(mode)
        self.module.eval()  # a reward model never trains inside an env
        return self

    def set_container(self, container) -> None:
        super().set_container(container)
        self._check_task()

    def _check_task(self) -> None:
        try:
            parent = self.parent
        except (IndexError, AttributeError):  # a Compose being assembled: checked again when the env builds its specs
            return
        env_task = _base_task(parent) if parent is not None else None
        if self.task is not None and env_task is not None and env_task != self.task:
            raise ValueError(
                f"this reward model was trained on task {self.task!r}, the env is {env_task!r}; train one on {env_task!r}"
            )

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        self._check_task()
        return super().transform_observation_spec(observation_spec)

    @torch.no_grad()
    def compute(self, td: TensorDictBase) -> dict[NestedKey, torch.Tensor]:
        inputs = td.select(*self.in_keys)
        for env_key, model_key in zip(self.in_keys, self.model_keys, strict=True):
            if env_key != model_key:  # the extra camera's images under the names the model reads
                inputs.rename_key_(env_key, model_key)
        shape = inputs.batch_size
        flat = inputs.reshape(-1)
        device = next(self.module.parameters()).device
        chunks = [
            self._embed(flat[i : i + self.chunk_size], device) for i in range(0, max(1, flat.shape[0]), self.chunk_size)
        ]
        out = torch.cat(chunks) if len(chunks) > 1 else chunks[0]
        values = {}
        for module_key, key in zip(self.module_keys, self.out_keys, strict=True):
            value = out.get(module_key)
            value = value.reshape(*shape, *value.shape[1:]) if value.ndim > 1 else value.reshape(*shape, 1)
            values[key] = value.to(td.device) if td.device is not None else value
        return values

    def _embed(self, inputs: TensorDictBase, device: torch.device) -> TensorDictBase:
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=self.precision == "bfloat16"):
            out = self._forward(inputs.to(device)).select(*self.module_keys)
        if self.precision != "float32":
            out = out.apply(lambda x: x.float() if x.is_floating_point() else x)
        return out

    def out_specs(self, batch, device):
        specs = super().out_specs(batch, device)
        if self.latent_dim is not None:
            specs[self.out_keys[0]] = Unbounded(shape=(*batch, self.latent_dim), dtype=torch.float32, device=device)
        return specs


class ProgressRewardTransform(StateTransform):
    """Eq. (1), the paper's dense reward: ``p = 1 - d(h(s), h(s_g)) / d(h(s_0), h(s_g))``; 0 at the start anchor, 1
    at the goal anchor, below 0 farther from the goal than the start.

    Args:
        h_0, h_g: the start and goal anchors ``[Z]`` (a checkpoint's ``anchors``).
        distance: ``"l2"`` or ``"cosine"``.
        in_key: the embedding (written by :class:`LatentEmbedding`).
        out_key: where p goes.

    Examples:
        >>> from tensordict import TensorDict
        >>> t = ProgressRewardTransform(torch.zeros(2), torch.tensor([3.0, 4.0]))
        >>> t(TensorDict(embedding=torch.tensor([[3.0, 4.0], [0.0, 0.0]]), batch_size=[2]))["progress"]
        tensor([[1.],
                [0.]])
    """

    def __init__(
        self,
        h_0: torch.Tensor,
        h_g: torch.Tensor,
        *,
        distance: str = "l2",
        in_key: NestedKey = "embedding",
        out_key: NestedKey = "progress",
    ):
        h_0, h_g = torch.as_tensor(h_0, dtype=torch.float32), torch.as_tensor(h_g, dtype=torch.float32)
        span = float(latent_distance(h_0, h_g, distance))
        if not span > 1e-6:
            raise ValueError(
                f"the anchors coincide: d(h(s_0), h(s_g)) = {span:.3g} under {distance!r}, so Eq. (1) is undefined; "
                "retrain the model (or use demos whose first and last observations differ)"
            )
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        self.register_buffer("h_0", h_0)
        self.register_buffer("h_g", h_g)
        self.distance = distance

    def compute(self, td):
        h = td.get(self.in_keys[0])
        h_0, h_g = self.h_0.to(h.device), self.h_g.to(h.device)
        p = 1.0 - latent_distance(h, h_g, self.distance) / latent_distance(h_0, h_g, self.distance)
        return {self.out_keys[0]: p.unsqueeze(-1)}


class NoveltyDiscount(StateTransform):
    """The reconstruction-novelty discount (ours): ``p - w * max(0, ln(e / e_ref))``.

    Off the demos' path Eq. (1) alone ranks states the wrong way: an image unlike any training image embeds near the
    middle of the latent (p ~ 0.5) whatever the state. The autoencoder's reconstruction error ``e`` flags exactly
    those images; ``e_ref`` is the 95th percentile of it over the training pairs (``anchors["recon_ref"]``).

    Args:
        weight: w > 0.
        ref: ``e_ref``.
        error_key: the error (``recon_error``; ``demo_error`` for the demo-distance novelty).
        in_key, out_key: the progress discounted, and where the result goes.
    """

    def __init__(
        self,
        weight: float,
        ref: torch.Tensor | float,
        *,
        error_key: NestedKey = "recon_error",
        in_key: NestedKey = "progress",
        out_key: NestedKey = "progress",
    ):
        if not float(weight) > 0:
            raise ValueError(f"NoveltyDiscount weight={weight} must be > 0 (leave the transform out for none)")
        super().__init__(in_keys=[in_key, error_key], out_keys=[out_key])
        self.weight = float(weight)
        self.register_buffer("ref", torch.as_tensor(ref, dtype=torch.float32))

    def compute(self, td):
        p, error = (td.get(key) for key in self.in_keys)
        return {self.out_keys[0]: p - self.weight * novelty(error, self.ref)}


class DemoDiscount(StateTransform):
    """The near-goal demo discount (ours): ``p - v * clip(p_eq1, 0, 1) * max(0, ln(e_demo / ref))``.

    Near the goal Eq. (1) pays an off-centre or turned part as much as the aligned one; ``e_demo``, the distance to
    the nearest demo frame, flags those states, and weighting by Eq. (1) itself keeps it silent far from the goal.
    ``mode="scale"`` applies it as ``p - max(p_eq1, 0) * (1 - exp(-v * n))``: an off-path state still gains by
    approaching, less than an on-path one.

    Args:
        weight: v > 0.
        ref: the reference distance (``kappa * anchors["demo_ref"]``).
        mode: ``"subtract"`` or ``"scale"``.
        error_key: the demo distance.
        eq1_key: Eq. (1)'s p, which weights the discount.
        in_key, out_key: the progress discounted, and where the result goes.
    """

    def __init__(
        self,
        weight: float,
        ref: torch.Tensor | float,
        *,
        mode: str = "subtract",
        error_key: NestedKey = "demo_error",
        eq1_key: NestedKey = "progress_eq1",
        in_key: NestedKey = "progress",
        out_key: NestedKey = "progress",
    ):
        if not float(weight) > 0:
            raise ValueError(f"DemoDiscount weight={weight} must be > 0 (leave the transform out for none)")
        if mode not in ("subtract", "scale"):
            raise ValueError(f"DemoDiscount mode={mode!r} is not one of ['subtract', 'scale']")
        keys = [in_key, error_key] + ([eq1_key] if eq1_key != in_key else [])
        super().__init__(in_keys=keys, out_keys=[out_key])
        self.weight, self.mode, self.eq1_key = float(weight), mode, eq1_key
        self.register_buffer("ref", torch.as_tensor(ref, dtype=torch.float32))

    def compute(self, td):
        p, error, p_eq1 = td.get(self.in_keys[0]), td.get(self.in_keys[1]), td.get(self.eq1_key)
        n = novelty(error, self.ref)
        if self.mode == "subtract":
            return {self.out_keys[0]: p - self.weight * p_eq1.clamp(0.0, 1.0) * n}
        return {self.out_keys[0]: p - p_eq1.clamp_min(0.0) * (1.0 - torch.exp(-self.weight * n))}


class MultiViewProgress(StateTransform):
    """Several cameras' progress as one (ours): their minimum (every view must see progress) or their mean,
    weighted by ``weights``.

    One camera's progress can be fooled by a state another ranks low (on the door, the side camera pays a closed door
    with the gripper at the handle 0.99): the minimum is high only where every view sees progress; a weighted mean
    keeps a view that can be fooled to a fraction of the reward.

    Args:
        in_keys: each view's progress.
        reduce: ``"min"`` or ``"mean"``.
        weights: with ``"mean"``, one weight >= 0 per view (``None``: equal).
        out_key: where the combined progress goes.
    """

    def __init__(
        self,
        in_keys: Sequence[NestedKey],
        *,
        reduce: str = "min",
        weights: Sequence[float] | None = None,
        out_key: NestedKey = "progress",
    ):
        if len(in_keys) < 2:
            raise ValueError(f"MultiViewProgress combines >= 2 views' progress, got in_keys={list(in_keys)}")
        if reduce not in ("min", "mean") or (
            weights is not None and (reduce != "mean" or len(weights) != len(in_keys))
        ):
            raise ValueError(
                f"reduce={reduce!r}, weights={weights}: reduce is 'min' or 'mean', weights one per view with 'mean'"
            )
        super().__init__(in_keys=list(in_keys), out_keys=[out_key])
        self.reduce = reduce
        self.weights = None if weights is None else [float(w) for w in weights]
        if weights is not None:
            w = torch.tensor(self.weights, dtype=torch.float32)
            self.register_buffer("_weights", w / w.sum(), persistent=False)

    def compute(self, td):
        p = torch.stack([td.get(key) for key in self.in_keys], dim=-1)
        if self.reduce == "min":
            return {self.out_keys[0]: p.amin(dim=-1)}
        if self.weights is None:
            return {self.out_keys[0]: p.mean(dim=-1)}
        return {self.out_keys[0]: (p * self._weights.to(p.dtype)).sum(dim=-1)}


class DistanceRewardTransform(StateTransform):
    """The paper's hand-crafted baseline's state value: ``-gamma * ||x - x_g||`` (Sec. IV-B).

    Args:
        position_key, goal_key: the two ``[3]`` keys (our tasks emit ``position`` and ``goal_position``).
        gamma: the scale (per task, :attr:`tvr_rl.envs.TaskInfo.distance_gamma`: 10 for the lap joint, 2 the door).
        out_key: where the value goes (:class:`RewardShaping` makes it the reward).
    """

    def __init__(
        self,
        position_key: str = "position",
        goal_key: str = "goal_position",
        *,
        gamma: float = 10.0,
        out_key: NestedKey = "distance_reward",
    ):
        if not gamma > 0:
            raise ValueError(f"gamma={gamma} must be > 0")
        super().__init__(in_keys=[position_key, goal_key], out_keys=[out_key])
        self.gamma = float(gamma)

    def compute(self, td):
        x, goal = (td.get(key) for key in self.in_keys)
        return {self.out_keys[0]: -self.gamma * (x - goal).norm(dim=-1, keepdim=True)}


class RewardShaping(Transform):
    """A transition's reward from a state value ``v`` (progress, a distance, success, the env's reward).

    ``mode="progress"``: ``v(s_{t+1})`` (the paper's); ``"delta"``: ``v(s_{t+1}) - v(s_t)`` (potential-based
    shaping). Then ``clip`` (optional ``(low, high)``), ``* scale``, and ``+ success_bonus * success`` (ours: the
    sparse signal added; 0: off). Writing ``"reward"`` keeps the env's own reward as ``env_reward`` (once: a relabel
    of stored transitions finds it there).

    Args:
        in_key: the state value (``"reward"``: the env's own reward of the transition).
        mode, clip, scale, success_bonus: as above.
        out_key: where the reward goes.
    """

    def __init__(
        self,
        in_key: NestedKey = "progress",
        *,
        mode: str = "progress",
        clip: tuple[float, float] | None = None,
        scale: float = 1.0,
        success_bonus: float = 0.0,
        out_key: NestedKey = "reward",
    ):
        if mode not in ("progress", "delta"):
            raise ValueError(f"mode={mode!r} is not one of ['progress', 'delta']")
        if clip is not None and not clip[0] < clip[1]:
            raise ValueError(f"clip={clip} must be (low, high) with low < high")
        if not float(success_bonus) >= 0:
            raise ValueError(f"success_bonus={success_bonus} must be >= 0 (0: off)")
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        self.in_key, self.out_key = in_key, out_key
        self.mode, self.clip, self.scale, self.success_bonus = mode, clip, float(scale), float(success_bonus)

    def reward(self, value_now: torch.Tensor | None, value_next: torch.Tensor) -> torch.Tensor:
        reward = value_next if self.mode == "progress" else value_next - value_now
        if self.clip is not None:
            reward = reward.clamp(*self.clip)
        return reward * self.scale

    def _value(self, td: TensorDictBase) -> torch.Tensor:
        if self.in_key == "reward" and ENV_REWARD_KEY in td.keys():
            return td.get(ENV_REWARD_KEY)  # stored transitions: "reward" may hold an earlier training reward
        _missing([self.in_key], td, type(self).__name__)
        return td.get(self.in_key).to(torch.float32)

    def write(self, tensordict: TensorDictBase | None, next_tensordict: TensorDictBase) -> TensorDictBase:
        value_next = self._value(next_tensordict)
        value_now = self._value(tensordict) if self.mode == "delta" else None
        reward = self.reward(value_now, value_next)
        keys = next_tensordict.keys()
        if self.success_bonus:
            _missing([SUCCESS_KEY], next_tensordict, f"success_bonus={self.success_bonus:g}")
            reward = reward + self.success_bonus * next_tensordict.get(SUCCESS_KEY).to(reward.dtype)
        if self.out_key == "reward" and "reward" in keys and ENV_REWARD_KEY not in keys:
            next_tensordict.set(ENV_REWARD_KEY, next_tensordict.get("reward"))
        next_tensordict.set(self.out_key, reward.to(torch.float32))
        return next_tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self.write(tensordict, next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if self.out_key == "reward":
            batch = tensordict_reset.batch_size
            tensordict_reset.set(ENV_REWARD_KEY, torch.zeros((*batch, 1), device=tensordict_reset.device))
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Relabel stored transitions: ``tensordict`` holds s_t at the root and s_{t+1} under ``"next"``."""
        self.write(tensordict, tensordict.get("next"))
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self.out_key == "reward":
            observation_spec[ENV_REWARD_KEY] = Unbounded(
                shape=(*observation_spec.shape, 1), dtype=torch.float32, device=observation_spec.device
            )
        return observation_spec

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        reward_spec[self.out_key] = Unbounded(
            shape=(*reward_spec.shape, 1), dtype=torch.float32, device=reward_spec.device
        )
        return reward_spec


def _base_task(env) -> str | None:
    """The tvr_rl task under ``env`` when it can be known without starting workers (else None)."""
    from torchrl.envs import TransformedEnv

    from tvr_rl.envs.base import SimEnv

    while isinstance(env, TransformedEnv):
        env = env.base_env
    return env.task if isinstance(env, SimEnv) else None


__all__ = [
    "DemoDiscount",
    "DistanceRewardTransform",
    "ENV_REWARD_KEY",
    "LatentEmbedding",
    "MultiViewProgress",
    "NoveltyDiscount",
    "ProgressRewardTransform",
    "RewardShaping",
    "StateTransform",
]
