"""The demo-distance novelty (ours, not the paper's): how far an observation is, in image space, from every frame of
the demos the reward was learned from.

Eq. (1) places every state on the latent's time axis, and near the goal it ranks by height alone: an off-centre or
turned beam above the seat embeds *later* than the demo's aligned one at the same height (it lies on the demos'
latent path, 0.3 % of d(h_0, h_g) from it), so climbing Eq. (1) pays for the misalignment that jams the joint
(``docs/results/reward_quality.md``). The autoencoder's reconstruction error does not see it either (it
generalises to those images). The demos' own frames do: the mean squared difference of the normalised images
(``pixels / 255``, ``depth / depth_scale``, as the encoder sees them) to the nearest demo frame is 0 on the demos'
path and grows with every millimetre and degree off it. :func:`tvr_rl.rewards.progress.novelty` turns it into
``max(0, ln(e / e_ref))`` with ``e_ref`` a quantile of the same distance over the TVFS pairs' ``s_{t+1}``.

The frames live in the checkpoint (``anchors["demo_pixels"]`` / ``["demo_depth"]``, every observation of every
training demo, in the env's layout) with ``anchors["demo_ref"]``: :func:`demo_anchors` computes them.

``demo_modality="pose"`` (ours) measures the same nearest-frame distance on the pose instead of the images
(:class:`PoseDistance`; the lap joint's ``pose``, B's position and rotation vector, what the robot holding B knows):
a twist of B about its long axis raises its edge 2-3 mm, under half a pixel at 64 px, so no image distance sees it,
while its pose is 3-6 degrees off every demo frame. Checkpoints of demos that carry ``pose`` hold
``anchors["demo_pose"]`` (every demo frame's pose) and ``["demo_pose_ref"]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule

from tvr_rl.models.encoders import CHANNELS, preprocess_static

POSE_UNITS = (1e-3, math.radians(1.0))
"""The pose distance's units: 1 mm of position counts as much as 1 degree of rotation (fixed before any SAC run,
from the probe of ``docs/results/reward_quality.md``: the twists that stall runs are 3-8 degrees, the TVFS
branches' poses are within 1.5 degrees and 6 mm of a demo frame at their 95th percentile)."""

DEMO_REF_QUANTILE = 0.9
"""Quantile of the TVFS pairs' demo distance that ``e_ref`` is (chosen on the tune block of the off-demo rollouts
and the near-seat probe of ``docs/results/reward_quality.md``)."""


def demo_frames(demos: Sequence[TensorDictBase], keys: Sequence[str]) -> dict[str, torch.Tensor]:
    """Every observation of ``demos`` (``s_0`` and each ``("next", key)``), stacked: ``{key: [N, H, W, C]}``."""
    out = {}
    for key in keys:
        frames = []
        for demo in demos:
            frames.append(demo[key][:1])
            frames.append(demo["next"][key] if "next" in demo.keys() else demo[key][1:])
        out[key] = torch.cat(frames).contiguous()
    return out


class DemoDistance(torch.nn.Module):
    """``e(s)``: the mean squared difference of ``s``'s normalised images to the nearest demo frame (a model's pose
    input, if it has one, is not part of it).

    Args:
        encoder: the model's static encoder (its ``preprocess`` normalises inputs and frames alike).
        frames: ``{key: [N, H, W, C]}`` demo frames in the env's layout (:func:`demo_frames`).
        chunk_size: observations compared at a time (a ``[chunk, N]`` distance matrix).
    """

    def __init__(self, encoder: torch.nn.Module, frames: dict[str, torch.Tensor], chunk_size: int = 256):
        super().__init__()
        self.encoder = encoder
        self.keys = [key for key in encoder.keys if key in CHANNELS]
        missing = [key for key in self.keys if key not in frames]
        if missing:
            raise ValueError(f"demo frames lack {missing} (have {sorted(frames)}); the model reads {self.keys}")
        self.register_buffer("frames", self._flat(**{key: frames[key] for key in self.keys}))
        # torch.cdist's matrix-product form, its frames' side built once instead of at every call (a copy of every
        # frame each time: 2.7-6x the cost at 64 px, measured): [frames, 1, ||frames||^2].
        norms = self.frames.pow(2).sum(-1, keepdim=True)
        self.register_buffer("frames_mm", torch.cat([self.frames, torch.ones_like(norms), norms], -1), persistent=False)
        self.chunk_size = int(chunk_size)

    def _flat(self, **static: torch.Tensor) -> torch.Tensor:
        enc = self.encoder
        x = [preprocess_static(key, static[key], enc.image_size, enc.depth_scale)[0] for key in self.keys]
        return torch.cat([v.flatten(1) for v in x], 1)

    @torch.no_grad()
    def forward(self, **static: torch.Tensor) -> torch.Tensor:
        batch_shape = static[self.keys[0]].shape[:-3]
        x = self._flat(**{key: static[key] for key in self.keys})
        out = [self._nearest(chunk) / self.frames.shape[1] for chunk in x.split(self.chunk_size)]
        return (torch.cat(out) if out else x.new_zeros(0)).reshape(batch_shape)

    def _nearest(self, x: torch.Tensor) -> torch.Tensor:
        """``torch.cdist(x, frames).pow(2).min(1).values``, bit for bit: for more than 25 rows on either side cdist
        computes ``[-2x, ||x||^2, 1] @ [frames, 1, ||frames||^2]^T`` (ATen's ``_euclidean_dist``), here with the frames'
        side built once; in float32 whatever the autocast (as cdist runs); smaller problems go to cdist itself."""
        if x.shape[0] <= 25 and self.frames.shape[0] <= 25:
            return torch.cdist(x, self.frames).pow(2).min(1).values
        with torch.autocast(x.device.type, enabled=False):
            norms = x.pow(2).sum(-1, keepdim=True)
            x_mm = torch.cat([x.mul(-2), norms, torch.ones_like(norms)], -1)
            return x_mm.matmul(self.frames_mm.mT).clamp_min_(0).sqrt_().pow(2).min(1).values


class PoseDistance(torch.nn.Module):
    """``e(s)``: the squared distance of ``s``'s pose (``[..., 6]``: position, rotation vector) to the nearest demo
    frame's pose, in :data:`POSE_UNITS` (1 mm and 1 degree are one unit each), over its 6 coordinates.

    Args:
        poses: ``[N, 6]`` every demo frame's pose (``anchors["demo_pose"]``).

    Called like :class:`DemoDistance` (``distance(**static)``); it reads ``pose`` only.
    """

    keys = ("pose",)

    def __init__(self, poses: torch.Tensor):
        super().__init__()
        poses = torch.as_tensor(poses, dtype=torch.float32)
        if poses.ndim != 2 or poses.shape[-1] != 6 or poses.shape[0] < 1:
            raise ValueError(f"demo poses must be [N, 6] (position, rotation vector), got {tuple(poses.shape)}")
        self.register_buffer("scale", torch.tensor([1 / POSE_UNITS[0]] * 3 + [1 / POSE_UNITS[1]] * 3))
        self.register_buffer("frames", poses * self.scale)

    @torch.no_grad()
    def forward(self, pose: torch.Tensor | None = None, **_: torch.Tensor) -> torch.Tensor:
        if pose is None:
            raise ValueError("the pose demo distance needs the env's 'pose' observation (the lap joint's)")
        x = pose.reshape(-1, 6).float() * self.scale
        return (torch.cdist(x, self.frames).pow(2).min(1).values / 6).reshape(pose.shape[:-1])


class _EmbedAndDemoError(torch.nn.Module):
    def __init__(self, model: torch.nn.Module, distance: DemoDistance, with_recon: bool = False):
        super().__init__()
        self.model, self.distance, self.with_recon = model, distance, bool(with_recon)

    def forward(
        self, pixels: torch.Tensor | None = None, depth: torch.Tensor | None = None, pose: torch.Tensor | None = None
    ):
        static = {k: v for k, v in (("pixels", pixels), ("depth", depth), ("pose", pose)) if v is not None}
        model_in = {k: v for k, v in static.items() if k in self.model.static_keys}  # pose may be the distance's only
        if self.with_recon:
            return (*self.model.embed_with_recon_error(**model_in), self.distance(**static))
        return self.model.embed(**model_in), self.distance(**static)


def make_demo_novelty_module(
    model: torch.nn.Module,
    frames: dict[str, torch.Tensor],
    out_keys: tuple[str, ...] | None = None,
    *,
    with_recon: bool = False,
    poses: torch.Tensor | None = None,
) -> TensorDictModule:
    """:math:`h_\\phi` and the demo distance as a ``TensorDictModule``: reads the model's static keys, writes
    ``out_keys`` (``("embedding", "demo_error")``: ``[..., Z]`` and ``[...]``; no decoder, cheaper than the
    reconstruction-error novelty). ``with_recon=True`` also writes the reconstruction error
    (``("embedding", "recon_error", "demo_error")``), for the reconstruction novelty with the near-goal demo
    discount. With ``poses`` (``[N, 6]``, ``anchors["demo_pose"]``) the demo distance is :class:`PoseDistance`
    (``demo_modality="pose"``, ours) and the module also reads ``pose``."""
    if out_keys is None:
        out_keys = ("embedding", "recon_error", "demo_error") if with_recon else ("embedding", "demo_error")
    distance = DemoDistance(model.static_encoder, frames) if poses is None else PoseDistance(poses)
    module = _EmbedAndDemoError(model, distance, with_recon)
    keys = list(model.static_keys) + (["pose"] if poses is not None and "pose" not in model.static_keys else [])
    return TensorDictModule(module, in_keys={key: key for key in keys}, out_keys=list(out_keys))


@torch.no_grad()
def demo_anchors(
    model: torch.nn.Module,
    demos: Sequence[TensorDictBase],
    pairs: TensorDictBase,
    *,
    quantile: float = DEMO_REF_QUANTILE,
    max_pairs: int = 1024,
) -> dict[str, torch.Tensor]:
    """What the demo-distance novelty needs in a checkpoint's anchors: the demo frames and ``demo_ref``, the
    ``quantile`` of the demo distance over (at most ``max_pairs``, evenly spaced) TVFS pairs' ``s_{t+1}``."""
    frames = demo_frames(demos, model.image_keys)
    distance = DemoDistance(model.static_encoder, frames)
    n = int(pairs.shape[0])
    if n < 1:
        raise ValueError("demo_anchors needs at least one TVFS pair")
    index = torch.linspace(0, n - 1, min(n, max_pairs)).round().long().unique()
    nxt = pairs["next"][index]
    errors = distance(**{key: nxt.get(key) for key in model.image_keys})
    out = {f"demo_{key}": value for key, value in frames.items()}
    out["demo_ref"] = torch.quantile(errors.double(), quantile).float()
    if all("pose" in demo.keys() for demo in demos) and "pose" in nxt.keys():  # the pose demo distance (ours)
        poses = demo_frames(demos, ["pose"])["pose"].float()
        out["demo_pose"] = poses
        out["demo_pose_ref"] = torch.quantile(PoseDistance(poses)(pose=nxt.get("pose")).double(), quantile).float()
    return out


def frames_from_anchors(anchors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The demo frames a checkpoint's anchors carry (``{"pixels": ..., "depth": ...}``, whichever are there)."""
    return {key[len("demo_") :]: value for key, value in anchors.items() if key in ("demo_pixels", "demo_depth")}


def pose_anchors(anchors: dict[str, torch.Tensor], where) -> tuple[torch.Tensor, torch.Tensor]:
    """``(anchors["demo_pose"], anchors["demo_pose_ref"])``, or a one-line error naming the checkpoint."""
    if "demo_pose" not in anchors or "demo_pose_ref" not in anchors:
        raise ValueError(
            f"{where} has no anchors['demo_pose'] / ['demo_pose_ref'], so demo_modality='pose' cannot be applied; "
            "retrain it with `tvr-rl train` on demos that carry 'pose' (the lap joint's)"
        )
    return anchors["demo_pose"], anchors["demo_pose_ref"]
