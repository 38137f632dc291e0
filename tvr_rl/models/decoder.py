"""Static modality decoder :math:`\\mathbf{D^s}` (paper Section III-B, item 3)."""

from __future__ import annotations

import math

import torch
from torch import nn

from tvr_rl.models.encoders import CHANNELS, check_image_size, image_keys

_UP_CHANNELS = (128, 64, 32, 16, 8, 8)  # output channels of the successive 2x upsampling layers


class StaticDecoder(nn.Module):
    """:math:`\\mathbf{D^s}`: embedding -> reconstructed static modalities at the working resolution.

    A linear layer to a ``128 x 4 x 4`` map, then ``log2(image_size / 4)`` transposed convolutions (kernel 4,
    stride 2: each doubles the size) and a 3x3 convolution to the modality channels. The targets are normalised to
    [0, 1] (see :func:`tvr_rl.models.encoders.preprocess_static`) but the output is linear: the unit-norm
    :math:`\\mathbf{\\bar E^d}` of Eq. (3) makes embeddings reach magnitudes of tens, which saturates a sigmoid head
    and stops the reconstruction gradient (seen on the moving-square data: the loss froze at the background).
    :meth:`tvr_rl.models.TemporalVariantModel.decode` clamps to [0, 1] for display.

    Args:
        modalities: ``"rgb"``, ``"depth"`` or ``"rgbd"``: which images to reconstruct.
        latent_dim: embedding size.
        image_size: output resolution, 64, 128 or 256.

    Shapes:
        ``[B, latent_dim]`` -> ``{key: [B, C, image_size, image_size]}`` channels-first, unclamped (``C`` = 3
        for ``pixels``, 1 for ``depth``); :class:`tvr_rl.models.TemporalVariantModel` moves them channels-last.

    Examples:
        >>> dec = StaticDecoder("rgbd", image_size=64)
        >>> {k: tuple(v.shape) for k, v in dec(torch.zeros(2, 64)).items()}
        {'pixels': (2, 3, 64, 64), 'depth': (2, 1, 64, 64)}
    """

    def __init__(self, modalities: str = "rgbd", latent_dim: int = 64, image_size: int = 128) -> None:
        super().__init__()
        self.keys = image_keys(modalities)  # the images only (a pose is encoded, not reconstructed)
        self.image_size = check_image_size(image_size)
        self.latent_dim = latent_dim
        n_up = int(math.log2(image_size // 4))
        self.fc = nn.Sequential(nn.Linear(latent_dim, _UP_CHANNELS[0] * 16), nn.LeakyReLU(0.1, inplace=True))
        layers: list[nn.Module] = []
        c_in = _UP_CHANNELS[0]
        for c_out in _UP_CHANNELS[:n_up]:
            layers += [
                nn.ConvTranspose2d(c_in, c_out, kernel_size=4, stride=2, padding=1),
                nn.LeakyReLU(0.1, inplace=True),
            ]
            c_in = c_out
        self.deconvs = nn.Sequential(*layers)
        self.split = [CHANNELS[key] for key in self.keys]
        self.head = nn.Conv2d(c_in, sum(self.split), kernel_size=3, padding=1)

    def forward(self, embedding: torch.Tensor) -> dict[str, torch.Tensor]:
        x = self.fc(embedding).reshape(-1, _UP_CHANNELS[0], 4, 4)
        out = self.head(self.deconvs(x))
        return dict(zip(self.keys, out.split(self.split, dim=1), strict=True))
