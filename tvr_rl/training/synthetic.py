"""A tiny synthetic task (a square sliding across the image) in the on-disk layouts the trainer reads.

For tests and for trying the trainer without a simulator: the square moves one step right per frame, its
"velocity" and "F/T" say how fast, so :math:`\\mathbf{E^s}(s_t) + \\mathbf{\\bar E^d}(s_t) \\approx
\\mathbf{E^s}(s_{t+1})` (Eq. (2)) is learnable and the loss really decreases.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from tensordict import TensorDict

from tvr_rl.io import write_json_atomic
from tvr_rl.sampling.dataset import PAIRS_FORMAT_VERSION


def square_episode(
    length: int = 16, image_size: int = 64, row: int | None = None, speed: float = 1.0, seed: int = 0
) -> TensorDict:
    """One episode ``[length]`` with ``pixels, depth, force_torque, velocity`` and the same under ``"next"``.

    Args:
        length: transitions in the episode.
        image_size: image side in pixels.
        row: top row of the square (random if ``None``).
        speed: pixels the square moves per step, in units of ``image_size / (2 * length)``.
        seed: seeds the F/T noise and the random row.
    """
    g = torch.Generator().manual_seed(seed)
    side = max(image_size // 8, 2)
    if row is None:
        row = int(torch.randint(0, image_size - side, (1,), generator=g))
    step_px = speed * image_size / (2 * length)

    def frame(t: int) -> tuple[torch.Tensor, torch.Tensor]:
        pixels = torch.zeros(image_size, image_size, 3, dtype=torch.uint8)
        depth = torch.full((image_size, image_size, 1), 1.5)
        col = min(int(round(t * step_px)), image_size - side)
        pixels[row : row + side, col : col + side] = torch.tensor([255, 128, 0], dtype=torch.uint8)
        depth[row : row + side, col : col + side] = 0.8
        return pixels, depth

    frames = [frame(t) for t in range(length + 1)]
    pixels = torch.stack([f[0] for f in frames])
    depth = torch.stack([f[1] for f in frames])
    velocity = torch.zeros(length + 1, 6)
    velocity[:, 0] = speed
    force_torque = torch.randn(length + 1, 32, 6, generator=g) * 0.5
    force_torque[..., 0] += 20.0 * speed  # a push along x, as when sliding a part
    obs = {"pixels": pixels, "depth": depth, "force_torque": force_torque, "velocity": velocity}
    return TensorDict(
        {**{k: v[:-1] for k, v in obs.items()}, "next": {k: v[1:] for k, v in obs.items()}}, batch_size=[length]
    )


def square_demos(num: int = 2, length: int = 16, image_size: int = 64) -> list[TensorDict]:
    """``num`` demo episodes (fixed rows, speed 1), as :func:`tvr_rl.demos.load_demos` would return them."""
    return [square_episode(length, image_size, row=image_size // 4 + 4 * i, seed=1000 + i) for i in range(num)]


def write_square_pairs(
    data_dir: str | os.PathLike, episodes: int = 4, length: int = 16, image_size: int = 64, seed: int = 0
) -> Path:
    """Write ``data_dir/pairs`` (memmap ``[episodes * length]``) and ``data_dir/meta.json``; returns ``data_dir``.

    Episodes vary in row and speed (speed in [0.5, 1.5]), like TVFS branches around a demo.
    """
    data_dir = Path(data_dir)
    g = torch.Generator().manual_seed(seed)
    speeds = 0.5 + torch.rand(episodes, generator=g)
    eps = [square_episode(length, image_size, speed=float(s), seed=seed * 1000 + i) for i, s in enumerate(speeds)]
    pairs = torch.cat(eps)
    data_dir.mkdir(parents=True, exist_ok=True)
    pairs.memmap(data_dir / "pairs")
    # The meta.json of a TVFS dataset (what tvr_rl.sampling.load_pairs checks), marked as synthetic.
    meta = {
        "format_version": PAIRS_FORMAT_VERSION,
        "source": "tvr_rl.training.synthetic",
        "counts": {"pairs": int(pairs.shape[0]), "episodes": episodes},
        "config": {"length": length, "image_size": image_size, "seed": seed},
    }
    write_json_atomic(data_dir / "meta.json", meta)
    return data_dir
