"""The representation network (paper Fig. 3) and its ``TensorDictModule`` wrappers."""

from __future__ import annotations

from typing import Any

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from tvr_rl.models.decoder import StaticDecoder
from tvr_rl.models.encoders import DynamicEncoder, StaticEncoder, image_keys, static_keys

DYNAMIC_KEYS: tuple[str, ...] = ("force_torque", "velocity")


class TemporalVariantModel(nn.Module):
    """:math:`\\mathbf{E^s}`, :math:`\\mathbf{\\bar E^d}` and :math:`\\mathbf{D^s}` together (Section III-B).

    Args:
        modalities: static modalities, ``"rgb"``, ``"depth"``, ``"rgbd"`` or ``"rgbd+pose"`` (the paper's "images,
            depth maps and poses": ``pose`` ``[..., 6]`` is encoded, the images are also reconstructed).
        latent_dim: size of :math:`h_\\phi` and :math:`\\Delta h_\\psi` (64 in the paper).
        image_size: working resolution of the static modalities (64, 128 or 256); inputs of another size are
            resized inside the model, so one checkpoint serves any camera resolution.
        depth_scale: metres mapped to 1.0 (depth is ``clamp(depth / depth_scale, 0, 1)``).
        ft_window: F/T readings per observation (32 in the paper).

    ``forward`` reads (keyword arguments, as ``TensorDictModule`` passes them):
        ``pixels`` ``[..., H, W, 3]`` uint8, ``depth`` ``[..., H, W, 1]`` float32 (those ``modalities`` names),
        ``force_torque`` ``[..., ft_window, 6]``, ``velocity`` ``[..., 6]``;
    and returns, in :attr:`out_keys` order:
        ``embedding`` :math:`\\mathbf{E^s}(s)` ``[..., latent_dim]``,
        ``delta_embedding`` :math:`\\mathbf{\\bar E^d}(s)` ``[..., latent_dim]`` (unit norm),
        ``recon_<key>`` :math:`\\mathbf{D^s}(\\mathbf{E^s}(s))` ``[..., S, S, C]`` float in [0, 1] at
        ``S = image_size``, channels-last like the inputs.

    Examples:
        >>> model = TemporalVariantModel("rgbd", image_size=64)
        >>> module = make_representation_module(model)
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"pixels": torch.zeros(4, 64, 64, 3, dtype=torch.uint8), "depth": torch.ones(4, 64, 64, 1),
        ...                  "force_torque": torch.zeros(4, 32, 6), "velocity": torch.zeros(4, 6)}, batch_size=[4])
        >>> module(td)["recon_pixels"].shape
        torch.Size([4, 64, 64, 3])
    """

    def __init__(
        self,
        modalities: str = "rgbd",
        latent_dim: int = 64,
        image_size: int = 128,
        depth_scale: float = 2.0,
        ft_window: int = 32,
    ) -> None:
        super().__init__()
        if latent_dim < 1:
            raise ValueError(f"latent_dim must be >= 1, got {latent_dim}")
        self._config = {
            "modalities": modalities,
            "latent_dim": int(latent_dim),
            "image_size": int(image_size),
            "depth_scale": float(depth_scale),
            "ft_window": int(ft_window),
        }
        self.static_encoder = StaticEncoder(modalities, latent_dim, image_size, depth_scale)
        self.dynamic_encoder = DynamicEncoder(latent_dim, window=ft_window)
        self.static_decoder = StaticDecoder(modalities, latent_dim, image_size)
        # Channels-last convolutions are ~1.4x faster on CPU (oneDNN) and on recent GPUs; the env already
        # delivers images channels-last, so the input needs no copy.
        self.to(memory_format=torch.channels_last)

    # ---- description -------------------------------------------------------------------------------------------
    @property
    def config(self) -> dict[str, Any]:
        """Constructor arguments; ``TemporalVariantModel(**model.config)`` rebuilds the same architecture."""
        return dict(self._config)

    @property
    def static_keys(self) -> tuple[str, ...]:
        """Static TensorDict keys read (``pixels`` and/or ``depth``, and ``pose`` for ``"rgbd+pose"``)."""
        return static_keys(self._config["modalities"])

    @property
    def image_keys(self) -> tuple[str, ...]:
        """The image keys among :attr:`static_keys`: what the decoder reconstructs."""
        return image_keys(self._config["modalities"])

    @property
    def in_keys(self) -> tuple[str, ...]:
        return (*self.static_keys, *DYNAMIC_KEYS)

    @property
    def out_keys(self) -> tuple[str, ...]:
        return ("embedding", "delta_embedding", *(f"recon_{key}" for key in self.image_keys))

    # ---- computation -------------------------------------------------------------------------------------------
    def embed(
        self, pixels: torch.Tensor | None = None, depth: torch.Tensor | None = None, pose: torch.Tensor | None = None
    ) -> torch.Tensor:
        """:math:`h_\\phi(s) = \\mathbf{E^s}(s)` (Eq. (1), (2)) from the static modalities: ``[..., latent_dim]``."""
        return self.static_encoder(pixels=pixels, depth=depth, pose=pose)

    def embed_with_recon_error(
        self, pixels: torch.Tensor | None = None, depth: torch.Tensor | None = None, pose: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """:math:`\\mathbf{E^s}(s)` ``[..., latent_dim]`` and the autoencoder's reconstruction error of ``s``
        ``[...]``: the MSE of :math:`\\mathbf{D^s}(\\mathbf{E^s}(s))` against the normalised inputs, over every
        channel of every pixel (Eq. (6) for one observation). High on images unlike the training data: the
        novelty of :func:`tvr_rl.rewards.progress.novelty`."""
        enc = self.static_encoder
        x, batch_shape = enc.preprocess(pixels=pixels, depth=depth, pose=pose)
        h = enc.encode(x)
        recon = self.static_decoder(h)
        sq = sum((recon[key] - x[key]).pow(2).flatten(1).sum(1) for key in self.image_keys)
        numel = sum(x[key][0].numel() for key in self.image_keys)
        return h.reshape(*batch_shape, -1), (sq / numel).reshape(batch_shape)

    def decode(self, embedding: torch.Tensor) -> dict[str, torch.Tensor]:
        """:math:`\\mathbf{D^s}`: ``[..., latent_dim]`` -> ``{key: [..., S, S, C]}`` channels-last, clamped to [0, 1]."""
        batch_shape = embedding.shape[:-1]
        out = self.static_decoder(embedding.reshape(-1, embedding.shape[-1]))
        return {
            key: value.clamp(0.0, 1.0).movedim(1, -1).reshape(*batch_shape, *value.shape[2:], value.shape[1])
            for key, value in out.items()
        }

    def forward(
        self,
        force_torque: torch.Tensor,
        velocity: torch.Tensor,
        pixels: torch.Tensor | None = None,
        depth: torch.Tensor | None = None,
        pose: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, ...]:
        embedding = self.embed(pixels=pixels, depth=depth, pose=pose)
        delta = self.dynamic_encoder(force_torque, velocity)
        recon = self.decode(embedding)
        return (embedding, delta, *(recon[key] for key in self.image_keys))


def make_representation_module(model: TemporalVariantModel) -> TensorDictModule:
    """The full network as a ``TensorDictModule``.

    in_keys: ``pixels`` / ``depth`` (per ``modalities``), ``force_torque``, ``velocity``;
    out_keys: ``embedding``, ``delta_embedding``, ``recon_pixels`` / ``recon_depth``.
    """
    return TensorDictModule(model, in_keys={key: key for key in model.in_keys}, out_keys=list(model.out_keys))


def make_embedding_module(model: TemporalVariantModel, out_key: str = "embedding") -> TensorDictModule:
    """:math:`h_\\phi` alone as a ``TensorDictModule``: reads ``pixels`` / ``depth``, writes ``out_key``.

    This is what a reward transform needs (Eq. (1)): no F/T, no decoder.

    Examples:
        >>> model = TemporalVariantModel("rgb", image_size=64)
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"pixels": torch.zeros(3, 128, 128, 3, dtype=torch.uint8)}, batch_size=[3])
        >>> make_embedding_module(model)(td)["embedding"].shape
        torch.Size([3, 64])
    """
    return TensorDictModule(model, in_keys={key: key for key in model.static_keys}, out_keys=[out_key], method="embed")


def make_novelty_module(
    model: TemporalVariantModel, out_keys: tuple[str, str] = ("embedding", "recon_error")
) -> TensorDictModule:
    """:math:`h_\\phi` and the reconstruction error as a ``TensorDictModule``: reads ``pixels`` / ``depth``, writes
    ``out_keys`` (``[..., Z]`` and ``[...]``). What a novelty-discounted reward needs (encoder and decoder)."""
    return TensorDictModule(
        model, in_keys={key: key for key in model.static_keys}, out_keys=list(out_keys), method="embed_with_recon_error"
    )
