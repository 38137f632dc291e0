"""Static and dynamic modality encoders (paper Section III-B, items 1 and 2).

``StaticEncoder`` is :math:`\\mathbf{E^s}` (learns :math:`h_\\phi`, Eq. (2)) from the fixed RGB-D camera;
``DynamicEncoder`` is :math:`\\mathbf{\\bar E^d}` (learns :math:`\\Delta h_\\psi`, Eq. (2)) from the F/T window and the
velocity. Both are plain ``nn.Module``s that take the env's TensorDict layout (see ``docs/representation.md``) with
any number of leading batch dimensions; :mod:`tvr_rl.models.assembly` wraps them as ``TensorDictModule``s.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

MODALITIES: dict[str, tuple[str, ...]] = {
    "rgb": ("pixels",),
    "depth": ("depth",),
    "rgbd": ("pixels", "depth"),
    "rgbd+pose": ("pixels", "depth", "pose"),
}
"""Static modality presets: the name a user passes, and the TensorDict keys it reads. The paper learns
:math:`h_\\phi` from "static modalities such as images, depth maps and poses" (Sec. III-B); ``pose`` is the
manipulated object's pose, ``[..., 6]`` (position in metres, rotation vector in radians, in the task's fixed
frame), encoded but not reconstructed (the decoder and the reconstruction error are on the images)."""

CHANNELS: dict[str, int] = {"pixels": 3, "depth": 1}
"""Channels of each image key, channels-last in the TensorDict (``[..., H, W, C]``)."""

VECTOR_SIZES: dict[str, int] = {"pose": 6}
"""Size of each vector-valued static key (``[..., D]``)."""

POSE_SCALE = 0.05
"""Metres (and radians) mapped to 1.0 at the pose encoder's input: the lap joint's workspace is +-0.1 m."""

MIN_IMAGE_SIZE, MAX_IMAGE_SIZE = 64, 256
IMAGE_SIZES = (64, 128, 256)
"""The working resolutions of the static modalities: the decoder doubles a 4x4 map up to one of them."""

# Lee et al. 2019 ("Making sense of vision and touch"), image encoder: six stride-2 convolutions.
_KERNELS = (7, 5, 5, 3, 3, 3)
_CONV_CHANNELS = (16, 32, 64, 64, 128)  # the sixth layer has ``latent_dim`` channels (the paper's z)


def static_keys(modalities: str) -> tuple[str, ...]:
    """The TensorDict keys read for ``modalities`` (``"rgb"``, ``"depth"``, ``"rgbd"`` or ``"rgbd+pose"``)."""
    if modalities not in MODALITIES:
        raise ValueError(f"modalities must be one of {sorted(MODALITIES)}, got {modalities!r}")
    return MODALITIES[modalities]


def image_keys(modalities: str) -> tuple[str, ...]:
    """The image keys among :func:`static_keys`: what the decoder reconstructs and the demo distance compares."""
    return tuple(key for key in static_keys(modalities) if key in CHANNELS)


def check_image_size(image_size: int) -> int:
    """Validate the working resolution of the static modalities (square, a power of two in [64, 256])."""
    if not isinstance(image_size, int) or image_size not in IMAGE_SIZES:
        raise ValueError(
            f"image_size must be 64, 128 or 256 (the decoder doubles a 4x4 map up to it), got {image_size!r}; "
            "inputs of another size are resized to image_size inside the model"
        )
    return image_size


def preprocess_static(
    key: str, value: torch.Tensor, image_size: int, depth_scale: float
) -> tuple[torch.Tensor, torch.Size]:
    """Turn one static modality from the env layout into a normalised channels-first float batch.

    Args:
        key: ``"pixels"``, ``"depth"`` or ``"pose"``.
        value: ``pixels`` ``[..., H, W, 3]`` uint8 (or float already in [0, 1]); ``depth`` ``[..., H, W, 1]`` float
            metric depth in metres; ``pose`` ``[..., 6]`` (divided by :data:`POSE_SCALE`, returned ``[B, 6]``).
        image_size: working resolution; inputs of another size are resized (bilinear, antialiased).
        depth_scale: depth is divided by it and clamped to [0, 1], so depths beyond ``depth_scale`` metres saturate.

    Returns:
        ``(x, batch_shape)``: ``x`` is ``[B, C, image_size, image_size]`` float32 in [0, 1] with the leading dims
        flattened into ``B``; ``batch_shape`` restores them.
    """
    if key in VECTOR_SIZES:
        size = VECTOR_SIZES[key]
        if value.ndim < 1 or value.shape[-1] != size:
            raise ValueError(f"{key!r} must be [..., {size}], got shape {tuple(value.shape)}")
        return value.reshape(-1, size).float() / POSE_SCALE, value.shape[:-1]
    channels = CHANNELS[key]
    if value.ndim < 3 or value.shape[-1] != channels:
        raise ValueError(
            f"{key!r} must be channels-last [..., H, W, {channels}], got shape {tuple(value.shape)}; "
            "permute a channels-first image with x.movedim(-3, -1)"
        )
    batch_shape = value.shape[:-3]
    x = value.reshape(-1, *value.shape[-3:]).movedim(-1, 1)
    if key == "pixels":
        x = x.float() / 255.0 if x.dtype == torch.uint8 else x.float()
    else:
        x = (x.float() / depth_scale).clamp(0.0, 1.0)
    if x.shape[-2:] != (image_size, image_size):
        x = F.interpolate(x, size=(image_size, image_size), mode="bilinear", antialias=True, align_corners=False)
        x = x.clamp(0.0, 1.0)
    return x, batch_shape


class _ImageConvNet(nn.Module):
    """Six stride-2 convolutions (Lee et al. 2019) and a linear layer: ``[B, C, H, W]`` -> ``[B, latent_dim]``.

    An adaptive average pool to 2x2 before the linear layer makes any input size from 64 to 256 px work
    (the last feature map is 1x1 at 64 px, 2x2 at 128 px, 4x4 at 256 px).
    """

    def __init__(self, in_channels: int, latent_dim: int) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        channels = (in_channels, *_CONV_CHANNELS, latent_dim)
        for k, c_in, c_out in zip(_KERNELS, channels[:-1], channels[1:], strict=True):
            layers += [nn.Conv2d(c_in, c_out, k, stride=2, padding=k // 2), nn.LeakyReLU(0.1, inplace=True)]
        self.convs = nn.Sequential(*layers)
        self.pool = nn.AdaptiveAvgPool2d(2)
        self.fc = nn.Linear(4 * latent_dim, latent_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.pool(self.convs(x)).flatten(1))


class _VectorNet(nn.Module):
    """A two-layer MLP for a vector-valued static modality (the pose): ``[B, D]`` -> ``[B, latent_dim]``."""

    def __init__(self, size: int, latent_dim: int) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(size, 64), nn.LeakyReLU(0.1), nn.Linear(64, latent_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class StaticEncoder(nn.Module):
    """:math:`\\mathbf{E^s}`: static modalities (RGB and/or depth) -> embedding :math:`h_\\phi(s)` (Eq. (2)).

    One six-layer CNN per image modality (a small MLP for the pose), fused by an MLP into a ``latent_dim`` (64 in
    the paper) embedding.

    Args:
        modalities: ``"rgb"`` (reads ``pixels``), ``"depth"`` (reads ``depth``), ``"rgbd"`` (both) or
            ``"rgbd+pose"`` (both and ``pose``, the object's pose ``[..., 6]``).
        latent_dim: embedding size (64 in the paper).
        image_size: working resolution (64, 128 or 256); inputs of another size are resized.
        depth_scale: metres mapped to 1.0; depth is ``clamp(depth / depth_scale, 0, 1)``.

    Shapes:
        ``pixels`` ``[..., H, W, 3]`` uint8, ``depth`` ``[..., H, W, 1]`` float32 -> ``[..., latent_dim]``.

    Examples:
        >>> enc = StaticEncoder("rgbd", image_size=64)
        >>> enc(pixels=torch.zeros(2, 64, 64, 3, dtype=torch.uint8), depth=torch.ones(2, 64, 64, 1)).shape
        torch.Size([2, 64])
    """

    def __init__(
        self, modalities: str = "rgbd", latent_dim: int = 64, image_size: int = 128, depth_scale: float = 2.0
    ) -> None:
        super().__init__()
        self.keys = static_keys(modalities)
        self.modalities = modalities
        self.latent_dim = latent_dim
        self.image_size = check_image_size(image_size)
        if depth_scale <= 0:
            raise ValueError(f"depth_scale must be > 0 metres, got {depth_scale}")
        self.depth_scale = float(depth_scale)
        self.nets = nn.ModuleDict(
            {
                key: _VectorNet(VECTOR_SIZES[key], latent_dim)
                if key in VECTOR_SIZES
                else _ImageConvNet(CHANNELS[key], latent_dim)
                for key in self.keys
            }
        )
        self.fusion = nn.Sequential(
            nn.Linear(len(self.keys) * latent_dim, 128), nn.LeakyReLU(0.1), nn.Linear(128, latent_dim)
        )

    def preprocess(self, **static: torch.Tensor) -> tuple[dict[str, torch.Tensor], torch.Size]:
        """Normalised channels-first inputs ``{key: [B, C, S, S]}`` (also the reconstruction targets) and batch shape."""
        out: dict[str, torch.Tensor] = {}
        batch_shape = None
        for key in self.keys:
            if static.get(key) is None:
                raise ValueError(
                    f"StaticEncoder(modalities={self.modalities!r}) needs {key!r}; got {sorted(static)}. "
                    f"Pass it, or choose modalities among {sorted(MODALITIES)} to match the data"
                )
            out[key], shape = preprocess_static(key, static[key], self.image_size, self.depth_scale)
            if batch_shape is not None and shape != batch_shape:
                raise ValueError(f"static modalities disagree on batch shape: {tuple(batch_shape)} vs {tuple(shape)}")
            batch_shape = shape
        return out, batch_shape

    def encode(self, inputs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Embed already preprocessed inputs ``{key: [B, C, S, S]}`` -> ``[B, latent_dim]``."""
        return self.fusion(torch.cat([self.nets[key](inputs[key]) for key in self.keys], dim=-1))

    def forward(
        self, pixels: torch.Tensor | None = None, depth: torch.Tensor | None = None, pose: torch.Tensor | None = None
    ) -> torch.Tensor:
        inputs, batch_shape = self.preprocess(pixels=pixels, depth=depth, pose=pose)
        return self.encode(inputs).reshape(*batch_shape, self.latent_dim)


def normalize_force_torque(force_torque: torch.Tensor) -> torch.Tensor:
    """Sign-log transform ``sign(x) * log1p(|x|)``: F/T spans hundreds of N at contact and ~0 in free motion.

    Monotonic, scale-free and exact at 0, so no dataset statistics need to travel with a checkpoint.
    """
    return torch.sign(force_torque) * torch.log1p(force_torque.abs())


class CausalConv1d(nn.Conv1d):
    """1-D convolution padded on the left only, so output at time t depends only on inputs at times <= t.

    Shapes: ``[B, C_in, T]`` -> ``[B, C_out, T]``.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, dilation: int = 1) -> None:
        super().__init__(in_channels, out_channels, kernel_size, dilation=dilation)
        self.left_pad = (kernel_size - 1) * dilation

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(F.pad(x, (self.left_pad, 0)))


class DynamicEncoder(nn.Module):
    """:math:`\\mathbf{\\bar E^d}`: F/T window and velocity -> L2-normalised latent change :math:`\\Delta h_\\psi(s)`.

    A four-layer causal convolution over the F/T window (kernel 3, dilations 1, 2, 4, 8: a receptive field of 31
    of the 32 readings), its output at the newest reading concatenated with the velocity and fused by an MLP into
    ``latent_dim``; the result is L2-normalised (Section III-B, "we are applying L2 normalization").

    Args:
        latent_dim: output size (64 in the paper).
        window: F/T readings per observation (32 in the paper); other lengths work too.
        ft_channels: F/T channels (6: force xyz, torque xyz).
        velocity_dim: velocity size (6: linear + angular).

    Shapes:
        ``force_torque`` ``[..., window, 6]`` (newest last), ``velocity`` ``[..., 6]`` -> ``[..., latent_dim]``
        with unit L2 norm.

    Examples:
        >>> enc = DynamicEncoder()
        >>> h = enc(torch.randn(5, 32, 6), torch.randn(5, 6))
        >>> h.shape, torch.allclose(h.norm(dim=-1), torch.ones(5))
        (torch.Size([5, 64]), True)
    """

    def __init__(self, latent_dim: int = 64, window: int = 32, ft_channels: int = 6, velocity_dim: int = 6) -> None:
        super().__init__()
        self.latent_dim = latent_dim
        self.window = window
        self.ft_channels = ft_channels
        self.velocity_dim = velocity_dim
        channels = (ft_channels, 16, 32, 64, 64)
        layers: list[nn.Module] = []
        for i, (c_in, c_out) in enumerate(zip(channels[:-1], channels[1:], strict=True)):
            layers += [CausalConv1d(c_in, c_out, kernel_size=3, dilation=2**i), nn.LeakyReLU(0.1)]
        self.causal_convs = nn.Sequential(*layers)
        self.fusion = nn.Sequential(
            nn.Linear(channels[-1] + velocity_dim, 128), nn.LeakyReLU(0.1), nn.Linear(128, latent_dim)
        )

    def features(self, force_torque: torch.Tensor) -> torch.Tensor:
        """Causal features at every time step: ``[B, T, 6]`` -> ``[B, 64, T]`` (input already normalised)."""
        return self.causal_convs(force_torque.movedim(-1, -2))

    def forward(self, force_torque: torch.Tensor, velocity: torch.Tensor) -> torch.Tensor:
        if force_torque.ndim < 2 or force_torque.shape[-1] != self.ft_channels:
            raise ValueError(
                f"force_torque must be [..., window, {self.ft_channels}] (newest reading last), "
                f"got shape {tuple(force_torque.shape)}"
            )
        if velocity.shape[-1] != self.velocity_dim or velocity.shape[:-1] != force_torque.shape[:-2]:
            raise ValueError(
                f"velocity must be [..., {self.velocity_dim}] with the batch dims of force_torque "
                f"{tuple(force_torque.shape[:-2])}, got shape {tuple(velocity.shape)}"
            )
        batch_shape = force_torque.shape[:-2]
        ft = normalize_force_torque(force_torque.reshape(-1, *force_torque.shape[-2:]).float())
        last = self.features(ft)[..., -1]  # the newest reading summarises the whole (causal) window
        fused = self.fusion(torch.cat([last, velocity.reshape(-1, self.velocity_dim).float()], dim=-1))
        return F.normalize(fused, dim=-1).reshape(*batch_shape, self.latent_dim)
