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
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule

from tvr_rl.models.encoders import CHANNELS, preprocess_static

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
        self.chunk_size = int(chunk_size)

    def _flat(self, **static: torch.Tensor) -> torch.Tensor:
        enc = self.encoder
        x = [preprocess_static(key, static[key], enc.image_size, enc.depth_scale)[0] for key in self.keys]
        return torch.cat([v.flatten(1) for v in x], 1)

    @torch.no_grad()
    def forward(self, **static: torch.Tensor) -> torch.Tensor:
        batch_shape = static[self.keys[0]].shape[:-3]
        x = self._flat(**{key: static[key] for key in self.keys})
        out = [
            torch.cdist(chunk, self.frames).pow(2).min(1).values / self.frames.shape[1]
            for chunk in x.split(self.chunk_size)
        ]
        return (torch.cat(out) if out else x.new_zeros(0)).reshape(batch_shape)


class _EmbedAndDemoError(torch.nn.Module):
    def __init__(self, model: torch.nn.Module, distance: DemoDistance, with_recon: bool = False):
        super().__init__()
        self.model, self.distance, self.with_recon = model, distance, bool(with_recon)

    def forward(
        self, pixels: torch.Tensor | None = None, depth: torch.Tensor | None = None, pose: torch.Tensor | None = None
    ):
        static = {k: v for k, v in (("pixels", pixels), ("depth", depth), ("pose", pose)) if v is not None}
        if self.with_recon:
            return (*self.model.embed_with_recon_error(**static), self.distance(**static))
        return self.model.embed(**static), self.distance(**static)


def make_demo_novelty_module(
    model: torch.nn.Module,
    frames: dict[str, torch.Tensor],
    out_keys: tuple[str, ...] | None = None,
    *,
    with_recon: bool = False,
) -> TensorDictModule:
    """:math:`h_\\phi` and the demo distance as a ``TensorDictModule``: reads the model's static keys, writes
    ``out_keys`` (``("embedding", "demo_error")``: ``[..., Z]`` and ``[...]``; no decoder, cheaper than the
    reconstruction-error novelty). ``with_recon=True`` also writes the reconstruction error
    (``("embedding", "recon_error", "demo_error")``), for the reconstruction novelty with the near-goal demo
    discount."""
    if out_keys is None:
        out_keys = ("embedding", "recon_error", "demo_error") if with_recon else ("embedding", "demo_error")
    module = _EmbedAndDemoError(model, DemoDistance(model.static_encoder, frames), with_recon)
    return TensorDictModule(module, in_keys={key: key for key in model.static_keys}, out_keys=list(out_keys))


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
    return out


def frames_from_anchors(anchors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The demo frames a checkpoint's anchors carry (``{"pixels": ..., "depth": ...}``, whichever are there)."""
    return {key[len("demo_") :]: value for key, value in anchors.items() if key in ("demo_pixels", "demo_depth")}


def novelty_embedder(model: torch.nn.Module, anchors: dict[str, torch.Tensor], novelty: str = "recon"):
    """``(embed, e_ref)``: ``embed(**static) -> (h, e)`` with the novelty measure's error ``e`` (``"recon"``: the
    autoencoder's reconstruction error, ``"demo"``: the distance to the nearest demo frame), and its reference
    from ``anchors`` (``None`` when the checkpoint lacks it)."""
    if novelty == "recon":
        return model.embed_with_recon_error, anchors.get("recon_ref")
    if novelty != "demo":
        raise ValueError(f"novelty must be 'recon' or 'demo', got {novelty!r}")
    frames = frames_from_anchors(anchors)
    if not frames:
        return (lambda **static: (model.embed(**static), None)), None
    device = next(model.parameters()).device
    distance = DemoDistance(model.static_encoder, frames).to(device)
    return (lambda **static: (model.embed(**static), distance(**static))), anchors.get("demo_ref")


def demo_discount(model: torch.nn.Module, anchors: dict[str, torch.Tensor], demo_weight: float, demo_tolerance: float):
    """``(distance, demo_ref)`` of the near-goal demo discount (``demo_weight`` v > 0; ours): a :class:`DemoDistance`
    over the checkpoint's demo frames and ``kappa * anchors["demo_ref"]`` (kappa: ``demo_tolerance``), on the model's
    device; ``(None, None)`` when ``demo_weight`` is 0. A checkpoint without the demo frames is refused."""
    if not demo_weight:
        return None, None
    frames = frames_from_anchors(anchors)
    if "demo_ref" not in anchors or not frames:
        raise ValueError(
            f"demo_weight={demo_weight} needs the demo frames and anchors['demo_ref'] in the checkpoint; retrain it "
            "with `tvr-rl train` (or add them with tvr_rl.rewards.demo_distance.demo_anchors)"
        )
    device = next(model.parameters()).device
    return DemoDistance(model.static_encoder, frames).to(device), anchors["demo_ref"].to(device) * demo_tolerance
