"""VIP's value-implicit objective (Ma et al., ICLR 2023) as a TorchRL ``LossModule``, and its batch sampler.

A second representation objective beside :class:`~tvr_rl.objectives.TemporalVariantLoss`: the same static encoder
:math:`\\mathbf{E^s}` (same classes, same modalities) trained as VIP's goal-conditioned value
:math:`V(o; g) = -\\lVert\\phi(o) - \\phi(g)\\rVert_2` from the same demos, read as videos. Written after the
authors' code (``facebookresearch/vip``: ``vip/trainer.py``, ``vip/models/model_vip.py``,
``vip/utils/data_loaders.py``); what is kept of it and what is not is said in :class:`VIPLoss` and :func:`vip_batch`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from tvr_rl.models.assembly import TemporalVariantModel
from tvr_rl.models.encoders import MODALITIES

GROUPS: tuple[str, ...] = ("initial", "current", "next", "goal")
"""The four observations of a VIP sample, :math:`(o_0, o_t, o_{t+1}, o_g)`, in the order they are encoded."""

EPSILON = 1e-8
"""The authors' :math:`\\epsilon` inside the log of the log-mean-exp term (``vip/trainer.py``)."""


class VIPLoss(LossModule):
    """VIP's objective over samples :math:`(o_0, o_t, o_{t+1}, o_g)` of one demo each (Ma et al., ICLR 2023).

    .. math::

        V(o; g) &= -\\lVert \\phi(o) - \\phi(g) \\rVert_2, \\qquad \\phi = \\mathbf{E^s}
                   \\qquad r(o_t; g) = \\mathbb{1}[o_t = g] - 1 \\\\
        L_{VIP}(\\phi) &= (1 - \\gamma)\\, \\mathbb{E}\\left[-V(o_0; g)\\right]
            + \\log\\left(\\epsilon + \\mathbb{E}\\left[\\exp\\left(-\\left(r(o_t; g) + \\gamma V(o_{t+1}; g)
            - V(o_t; g)\\right)\\right)\\right]\\right) \\\\
        L_{neg} &= \\log\\left(\\epsilon + \\mathbb{E}_{k, \\sigma_k}\\left[\\exp\\left(-\\left(-1
            + \\gamma V(o_{\\sigma_k(t)+1}; g) - V(o_{\\sigma_k(t)}; g)\\right)\\right)\\right]\\right) \\\\
        L &= L_{VIP} + L_{neg} + \\lambda_2\\, \\mathbb{E}\\lVert\\phi\\rVert_2 + \\lambda_1\\, \\mathbb{E}\\lVert\\phi\\rVert_1

    This is the authors' ``Trainer.update`` term for term: the means are over the batch; :math:`\\epsilon = 10^{-8}`
    (:data:`EPSILON`), the log-mean-exp computed as ``logaddexp(logsumexp(x) - log B, log eps)``, the same value
    without overflow. Of its extra terms all are kept, as options off by default (the defaults of the repository's
    ``config_vip.yaml``; its released Ego4D model used ``num_negatives=3``, ``l1_weight = l2_weight = 0.001``):

    * ``num_negatives`` (:math:`L_{neg}`, ``num_negatives`` shuffles :math:`\\sigma_k` of the batch): the
      :math:`(o_t, o_{t+1})` pairs of other samples, each against this sample's goal with reward -1; with two demos
      the shuffled pairs come from other sub-trajectories, the nearest thing to VIP's other videos;
    * ``l1_weight``, ``l2_weight``: :math:`\\lambda_1, \\lambda_2`, the authors' penalties on the mean L1 and L2
      norms of all :math:`4B` embeddings (they keep :math:`\\phi` from growing; VIP's distances have no scale).

    Not kept: the authors' ResNet, resizing to 224 px and ImageNet normalisation (:math:`\\phi` is this project's
    :math:`\\mathbf{E^s}`, with its own preprocessing), and their optimiser (the trainer's). The dynamic encoder and
    the decoder are not used: no gradient reaches them.

    On short demos the objective has no lower bound in :math:`\\phi`'s scale: for
    :math:`V = -c \\cdot (\\text{steps to } g)` it falls like :math:`c\\,((1-\\gamma)\\,\\mathbb{E}[g - s] - 1)`,
    which is negative where :math:`\\mathbb{E}[g - s] < 1 / (1 - \\gamma)` (50 steps at 0.98; :func:`vip_batch`
    gives :math:`\\approx (T + 3) / 4`): ``loss_vip`` then keeps falling while ``embedding_l2`` grows. The penalties
    (:math:`\\lambda_1 = \\lambda_2 = 0.1` held it over 150 steps on the synthetic square demos; 0.001 did not) or a
    smaller :math:`\\gamma` bound it.

    Args:
        model: a :class:`~tvr_rl.models.TemporalVariantModel` (or the ``TensorDictModule`` wrapping one).
        gamma: :math:`\\gamma` in [0, 1) (VIP's 0.98).
        num_negatives: shuffled negative passes, >= 0 (VIP's default 0).
        l1_weight: :math:`\\lambda_1` >= 0 (0 by default).
        l2_weight: :math:`\\lambda_2` >= 0 (0 by default).

    Input TensorDict (batch ``[B]`` or any batch shape; :func:`vip_batch` writes one), for each static key of the
    model's ``modalities`` (``pixels``, ``depth``, ``pose``):

    * ``key``: :math:`o_t` (TorchRL's transition layout: the current observation at the top level),
    * ``("next", key)``: :math:`o_{t+1}`,
    * ``("initial", key)``: :math:`o_0`, the start of the sample's (sub-)trajectory,
    * ``("goal", key)``: :math:`o_g`, its end;
    * optionally ``reward`` ``[B]`` (or ``[B, 1]``): :math:`r(o_t; g)`; without it, -1, and 0 where :math:`o_t`
      equals :math:`o_g` in every static key (VIP's ``float(s0_ind == end_ind) - 1``).

    Key names can be changed with :meth:`set_keys` (``pixels``, ``depth``, ``pose``, ``initial``, ``goal``,
    ``reward``).

    Returns:
        A TensorDict of scalars, in TorchRL's convention (the ``loss_*`` entries sum to the total;
        :func:`~tvr_rl.objectives.total_loss`):

        * ``loss_vip``: :math:`L`, with gradients (the authors' ``full_loss``);
        * detached, for logging: ``vip_initial`` (:math:`(1-\\gamma) \\mathbb{E}[-V(o_0; g)]`),
          ``vip_log_mean_exp`` (the second term of :math:`L_{VIP}`), ``vip_negatives`` (:math:`L_{neg}`, 0 without
          negatives), ``embedding_l1``, ``embedding_l2`` (:math:`\\mathbb{E}\\lVert\\phi\\rVert_{1,2}`, unweighted),
          ``v_initial``, ``v_current``, ``v_next`` (the means of :math:`V(o_0; g)`, :math:`V(o_t; g)`,
          :math:`V(o_{t+1}; g)`) and ``vip_td`` (the mean of :math:`r + \\gamma V(o_{t+1}; g) - V(o_t; g)`).

    Examples:
        >>> from tvr_rl.models import TemporalVariantModel
        >>> from tvr_rl.objectives import total_loss
        >>> frames = torch.randint(0, 256, (6, 64, 64, 3), dtype=torch.uint8)
        >>> demo = TensorDict({"pixels": frames[:5], "next": {"pixels": frames[1:]}}, batch_size=[5])
        >>> batch = vip_batch([demo], 8, torch.Generator().manual_seed(0))
        >>> loss_fn = VIPLoss(TemporalVariantModel("rgb", image_size=64))
        >>> out = loss_fn(batch)
        >>> total_loss(out).backward()
        >>> sorted(key for key in out.keys() if key.startswith("loss_"))
        ['loss_vip']
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable TensorDict keys; ``("next", key)`` is read for :math:`o_{t+1}`.

        Attributes:
            pixels: RGB image ``[..., H, W, 3]`` uint8.
            depth: depth map ``[..., H, W, 1]`` float32, metres.
            pose: the object's pose ``[..., 6]`` (modalities ``"rgbd+pose"``).
            initial: the sub-TensorDict holding :math:`o_0`.
            goal: the sub-TensorDict holding :math:`o_g`.
            reward: :math:`r(o_t; g)` ``[...]``, optional.
        """

        pixels: NestedKey = "pixels"
        depth: NestedKey = "depth"
        pose: NestedKey = "pose"
        initial: NestedKey = "initial"
        goal: NestedKey = "goal"
        reward: NestedKey = "reward"

    default_keys = _AcceptedKeys
    out_keys = [
        "loss_vip",
        "vip_initial",
        "vip_log_mean_exp",
        "vip_negatives",
        "embedding_l1",
        "embedding_l2",
        "v_initial",
        "v_current",
        "v_next",
        "vip_td",
    ]

    def __init__(
        self,
        model: TemporalVariantModel | TensorDictModule,
        gamma: float = 0.98,
        num_negatives: int = 0,
        l1_weight: float = 0.0,
        l2_weight: float = 0.0,
    ) -> None:
        super().__init__()
        if isinstance(model, TensorDictModule):
            model = model.module
        if not isinstance(model, TemporalVariantModel):
            raise TypeError(
                f"model must be a TemporalVariantModel (or a TensorDictModule wrapping one), got {type(model).__name__}"
            )
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1) (VIP uses 0.98), got {gamma}")
        if isinstance(num_negatives, bool) or not isinstance(num_negatives, int) or num_negatives < 0:
            raise ValueError(f"num_negatives must be an int >= 0 (VIP's default 0), got {num_negatives!r}")
        for name, weight in (("l1_weight", l1_weight), ("l2_weight", l2_weight)):
            if not weight >= 0:
                raise ValueError(f"{name} must be >= 0 (VIP's default 0), got {weight}")
        self.model = model
        self.gamma = float(gamma)
        self.num_negatives = num_negatives
        self.l1_weight = float(l1_weight)
        self.l2_weight = float(l2_weight)
        self._set_in_keys()

    @property
    def functional(self) -> bool:
        # Plain parameters updated by one optimizer: no target networks, no vmap over parameter copies.
        return False

    def _set_in_keys(self) -> None:
        self.in_keys = [self._key(group, key) for group in GROUPS for key in self.model.static_keys]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._set_in_keys()  # no value estimator here; only the in_keys follow set_keys

    def _key(self, group: str, key: str) -> NestedKey:
        """The TensorDict key of static ``key`` for ``group`` (one of :data:`GROUPS`)."""
        td_key = getattr(self.tensor_keys, key)
        prefix = {"current": (), "next": ("next",), "initial": _tuple(self.tensor_keys.initial)}
        prefix["goal"] = _tuple(self.tensor_keys.goal)
        return (*prefix[group], *_tuple(td_key)) if prefix[group] else td_key

    def _read(self, td: TensorDictBase) -> dict[str, torch.Tensor]:
        """``{static key: [4, n, ...]}``: the :data:`GROUPS` of every sample, the batch flattened to ``n``."""
        n = td.batch_size.numel()
        out = {}
        for key in self.model.static_keys:
            values = []
            for group in GROUPS:
                td_key = self._key(group, key)
                value = td.get(td_key, None)
                if value is None:
                    raise KeyError(
                        f"VIPLoss needs {td_key!r} (modalities={self.model.config['modalities']!r}); the TensorDict "
                        f"holds {sorted(map(str, td.keys(True, True)))}. Sample a batch with vip_batch(...), rename "
                        "with loss.set_keys(...) or build the model with modalities matching the data"
                    )
                values.append(value.reshape(n, *value.shape[td.batch_dims :]))
            out[key] = torch.stack(values)
        return out

    def _reward(self, td: TensorDictBase, obs: dict[str, torch.Tensor], n: int, device: torch.device) -> torch.Tensor:
        """:math:`r(o_t; g)` ``[n]``: the TensorDict's ``reward``, else -1 and 0 where :math:`o_t = o_g`."""
        reward = td.get(self.tensor_keys.reward, None)
        if reward is None:
            at_goal = torch.stack([(v[1] == v[3]).reshape(n, -1).all(1) for v in obs.values()]).all(0)
            return at_goal.to(device, torch.float32) - 1.0
        if reward.numel() != n:
            raise ValueError(
                f"reward {self.tensor_keys.reward!r} must hold one value per sample ({n}), got shape {tuple(reward.shape)}"
            )
        return reward.reshape(n).to(device, torch.float32)

    def _negatives(self, e_t: torch.Tensor, e_next: torch.Tensor, e_goal: torch.Tensor) -> torch.Tensor:
        """:math:`L_{neg}`: ``num_negatives`` shuffles of the :math:`(o_t, o_{t+1})` pairs, reward -1 (as VIP)."""
        v_t, v_next = [], []
        for _ in range(self.num_negatives):
            perm = torch.randperm(e_t.shape[0], device=e_t.device)
            v_t.append(vip_value(e_t[perm], e_goal))
            v_next.append(vip_value(e_next[perm], e_goal))
        return log_mean_exp(-(-1.0 + self.gamma * torch.cat(v_next) - torch.cat(v_t)))

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        obs = self._read(tensordict)
        n = tensordict.batch_size.numel()
        enc = self.model.static_encoder
        # E^s on the 4n observations in one pass (no batch statistics anywhere, so this equals four passes).
        x, _ = enc.preprocess(**{key: v.reshape(4 * n, *v.shape[2:]) for key, v in obs.items()})
        phi = enc.encode(x)
        e_0, e_t, e_next, e_goal = phi.reshape(4, n, -1).unbind(0)
        reward = self._reward(tensordict, obs, n, phi.device)

        v_0, v_t, v_next = vip_value(e_0, e_goal), vip_value(e_t, e_goal), vip_value(e_next, e_goal)
        initial = (1.0 - self.gamma) * (-v_0).mean()
        td_error = reward + self.gamma * v_next - v_t
        lme = log_mean_exp(-td_error)
        total = initial + lme
        negatives = self._negatives(e_t, e_next, e_goal) if self.num_negatives > 0 else torch.zeros_like(lme)
        if self.num_negatives > 0:
            total = total + negatives
        l1 = torch.linalg.vector_norm(phi, ord=1, dim=-1).mean()
        l2 = torch.linalg.vector_norm(phi, ord=2, dim=-1).mean()
        if self.l2_weight > 0:
            total = total + self.l2_weight * l2
        if self.l1_weight > 0:
            total = total + self.l1_weight * l1
        diagnostics = {
            "vip_initial": initial,
            "vip_log_mean_exp": lme,
            "vip_negatives": negatives,
            "embedding_l1": l1,
            "embedding_l2": l2,
            "v_initial": v_0.mean(),
            "v_current": v_t.mean(),
            "v_next": v_next.mean(),
            "vip_td": td_error.mean(),
        }
        return TensorDict(
            {"loss_vip": total, **{key: term.detach() for key, term in diagnostics.items()}}, batch_size=[]
        )


def vip_value(embedding: torch.Tensor, goal_embedding: torch.Tensor) -> torch.Tensor:
    """VIP's value :math:`V(o; g) = -\\lVert\\phi(o) - \\phi(g)\\rVert_2` (the authors' ``VIP.sim``): ``[...]``."""
    return -torch.linalg.vector_norm(embedding - goal_embedding, ord=2, dim=-1)


def log_mean_exp(x: torch.Tensor) -> torch.Tensor:
    """:math:`\\log(\\epsilon + \\mathrm{mean}(e^x))` over every element of ``x``, without overflow."""
    lme = torch.logsumexp(x.reshape(-1), dim=0) - math.log(x.numel())
    return torch.logaddexp(lme, torch.tensor(math.log(EPSILON), dtype=lme.dtype, device=lme.device))


def vip_batch(
    demos: Sequence[TensorDictBase] | TensorDictBase,
    batch_size: int,
    generator: torch.Generator | None = None,
    *,
    keys: Sequence[str] | None = None,
    sub_trajectories: bool = True,
) -> TensorDict:
    """Sample a :class:`VIPLoss` batch from recorded demos, as VIP samples its videos (``VIPBuffer._sample``).

    A demo ``[T]`` is a video of ``N = T + 1`` observations, ``demo[key][0..T-1]`` then ``demo["next", key][T-1]``
    (:func:`tvr_rl.evaluation.metrics.demo_observations`). Per sample: a demo, uniformly (not by length, as VIP
    picks a video); then, with ``sub_trajectories`` (VIP's sampling), a sub-trajectory: its start ``s`` uniform in
    ``[0, N-2]``, its end ``g`` uniform in ``[s+1, N-1]``; ``t`` uniform in ``[s, g-1]``; the sample is
    :math:`(o_s, o_t, o_{t+1}, o_g)` with reward ``1[t = g] - 1``, always -1 since ``t < g`` (as in VIP). VIP's
    start stops at ``N-3`` (``np.random.randint(0, vidlen - 2)``); here it may be ``N-2`` too, so a 2-observation
    demo is usable. Without ``sub_trajectories``, ``s = 0`` and ``g = N-1``: every sample starts at the demo's
    first observation and ends at its last (the goal the reward is later measured against).

    Args:
        demos: TensorDicts ``[T]`` (or one), each with ``keys`` and ``("next", key)``, ``T >= 1``.
        batch_size: samples ``B >= 1``.
        generator: a ``torch.Generator`` for reproducible batches (torch's global RNG without it).
        keys: the static keys to sample; by default the static modality keys (``pixels``, ``depth``, ``pose``)
            the first demo holds.
        sub_trajectories: VIP's sub-trajectory sampling (default), or whole demos.

    Returns:
        TensorDict ``[B]`` in :class:`VIPLoss`'s layout: ``key`` (:math:`o_t`), ``("next", key)``,
        ``("initial", key)``, ``("goal", key)``, ``reward`` (float32), and the int64 indices ``demo_index``,
        ``initial_index``, ``current_index``, ``goal_index`` (observation indices in ``[0, T]``).

    Raises:
        ValueError: no demos, a demo of fewer than 2 observations, ``batch_size < 1``, keys of different shapes
            across demos (one line each).
        KeyError: a missing key.
        TypeError: a ``generator`` that is not a ``torch.Generator``.
    """
    demos = _check_demos(demos)
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size must be an int >= 1, got {batch_size!r}")
    if generator is not None and not isinstance(generator, torch.Generator):
        raise TypeError(f"generator must be a torch.Generator or None, got {type(generator).__name__}")
    keys = _check_keys(demos, keys)
    steps = torch.tensor([demo.shape[0] for demo in demos])  # T: observations 0..T
    demo_index = torch.randint(len(demos), (batch_size,), generator=generator)
    last = steps[demo_index]
    if sub_trajectories:
        start = _uniform(torch.zeros_like(last), last - 1, generator)
        goal = _uniform(start + 1, last, generator)
    else:
        start, goal = torch.zeros_like(last), last
    current = _uniform(start, goal - 1, generator)
    indices = {"initial": start, "current": current, "next": current + 1, "goal": goal}
    frames = {group: _gather(demos, keys, demo_index, index) for group, index in indices.items()}
    batch = TensorDict(frames["current"], batch_size=[batch_size])
    for group in ("next", "initial", "goal"):
        batch[group] = TensorDict(frames[group], batch_size=[batch_size])
    batch["reward"] = (current == goal).float() - 1.0
    batch["demo_index"] = demo_index
    for group in ("initial", "current", "goal"):
        batch[f"{group}_index"] = indices[group]
    return batch


def vip_pair_batch(pairs: TensorDictBase, *, keys: Sequence[str]) -> TensorDict:
    """TVFS pairs ``[M]`` (``key`` :math:`s`, ``("next", key)`` :math:`s'`) as :class:`VIPLoss` samples of
    2-observation trajectories: :math:`(o_0, o_t, o_{t+1}, o_g) = (s, s, s', s')`, reward -1, in
    :func:`vip_batch`'s layout (``demo_index`` -1: not a demo; observation indices 0, 0, 1). VIP's objective on them
    asks one step between :math:`s` and :math:`s'`, off the demos' path, where the reward is later read.

    Raises:
        KeyError: a pair lacks ``key`` or ``("next", key)`` (one line).
    """
    m = int(pairs.shape[0])
    frames = {}
    for group, source in (("current", ()), ("next", ("next",))):
        out = {}
        for key in keys:
            td_key = (*source, key) if source else key
            if td_key not in pairs.keys(True):
                raise KeyError(f"the TVFS pairs lack {td_key}; pass keys the pairs hold, e.g. pixels, depth")
            out[key] = pairs.get(td_key)
        frames[group] = out
    batch = TensorDict(dict(frames["current"]), batch_size=[m])
    batch["next"] = TensorDict(dict(frames["next"]), batch_size=[m])
    batch["initial"] = TensorDict(dict(frames["current"]), batch_size=[m])
    batch["goal"] = TensorDict(dict(frames["next"]), batch_size=[m])
    batch["reward"] = torch.full((m,), -1.0)
    batch["demo_index"] = torch.full((m,), -1, dtype=torch.int64)
    zeros = torch.zeros(m, dtype=torch.int64)
    batch["initial_index"], batch["current_index"], batch["goal_index"] = zeros, zeros.clone(), zeros + 1
    return batch


def _check_demos(demos: Sequence[TensorDictBase] | TensorDictBase) -> list[TensorDictBase]:
    demos = [demos] if isinstance(demos, TensorDictBase) else list(demos)
    if not demos:
        raise ValueError("vip_batch needs at least one demo, got none")
    for i, demo in enumerate(demos):
        if not isinstance(demo, TensorDictBase) or demo.batch_dims != 1:
            shape = tuple(demo.shape) if isinstance(demo, TensorDictBase) else type(demo).__name__
            raise ValueError(f"demo {i} must be a TensorDict of batch size [T], got {shape}")
        if demo.shape[0] < 1:
            raise ValueError(
                f"demo {i} has {demo.shape[0] + 1} observation (T={demo.shape[0]}); VIP needs a demo of >= 2 "
                "observations (T >= 1)"
            )
    return demos


def _check_keys(demos: list[TensorDictBase], keys: Sequence[str] | None) -> tuple[str, ...]:
    if keys is None:
        keys = [key for key in MODALITIES["rgbd+pose"] if key in demos[0].keys()]
    keys = tuple(keys)
    if not keys:
        raise ValueError(
            f"demo 0 holds no static key among {list(MODALITIES['rgbd+pose'])} (has {sorted(demos[0].keys())}); "
            "pass keys=..."
        )
    for i, demo in enumerate(demos):
        for key in keys:
            for td_key in (key, ("next", key)):
                if td_key not in demo.keys(True):
                    raise KeyError(f"demo {i} lacks {td_key!r} (has {sorted(map(str, demo.keys()))})")
            if demo.get(key).shape[1:] != demos[0].get(key).shape[1:]:
                raise ValueError(
                    f"demo {i}'s {key!r} is {tuple(demo.get(key).shape[1:])} per step, demo 0's "
                    f"{tuple(demos[0].get(key).shape[1:])}; record the demos at one resolution"
                )
    return keys


def _uniform(low: torch.Tensor, high: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    """Integers uniform in ``[low, high]`` (inclusive, per element)."""
    u = torch.rand(low.shape, generator=generator, dtype=torch.float64)
    return torch.minimum(low + (u * (high - low + 1)).long(), high)


def _gather(
    demos: list[TensorDictBase], keys: tuple[str, ...], demo_index: torch.Tensor, index: torch.Tensor
) -> dict[str, torch.Tensor]:
    """Observation ``index[b]`` (in ``[0, T]``) of demo ``demo_index[b]``, for every key: ``{key: [B, ...]}``."""
    out = {}
    for key in keys:
        first = demos[0].get(key)
        values = torch.empty((index.shape[0], *first.shape[1:]), dtype=first.dtype)
        for d in demo_index.unique().tolist():
            rows = (demo_index == d).nonzero().squeeze(1)
            demo, i = demos[d], index[rows]
            steps = demo.shape[0]
            frames = torch.as_tensor(demo.get(key)[i.clamp(max=steps - 1)]).clone()
            final = i == steps
            if bool(final.any()):
                frames[final] = demo.get(("next", key))[steps - 1]
            values[rows] = frames
        out[key] = values
    return out


def _tuple(key: NestedKey) -> tuple[str, ...]:
    return key if isinstance(key, tuple) else (key,)
