"""The replay buffer: uniform sampling over a RAM (``LazyTensorStorage``) or disk (``LazyMemmapStorage``) store."""

from __future__ import annotations

import os

from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers import RandomSampler


def make_replay_buffer(
    *,
    buffer_size: int,
    batch_size: int,
    storage: str = "tensor",
    scratch_dir: str | os.PathLike | None = None,
    prefetch: int | None = None,
    device: str = "cpu",
) -> TensorDictReplayBuffer:
    """A uniform replay buffer of ``buffer_size`` transitions sampling ``batch_size`` at a time.

    Args:
        storage: ``"tensor"`` (RAM) or ``"memmap"`` (memory-mapped files in ``scratch_dir``, for
            buffers larger than RAM; the page cache keeps the hot part in memory).
        prefetch: batches sampled ahead in a thread (None: off; sampling is cheap at these sizes).
        device: where the sampled batches land.
    """
    if buffer_size < 1 or batch_size < 1:
        raise ValueError(f"buffer_size and batch_size must be >= 1, got {buffer_size} and {batch_size}")
    if storage == "tensor":
        store = LazyTensorStorage(buffer_size, device=device)
    elif storage == "memmap":
        if scratch_dir is not None:
            os.makedirs(scratch_dir, exist_ok=True)
        store = LazyMemmapStorage(buffer_size, scratch_dir=scratch_dir, device=device, existsok=True)
    else:
        raise ValueError(f"storage must be 'tensor' or 'memmap', got {storage!r}")
    return TensorDictReplayBuffer(storage=store, sampler=RandomSampler(), batch_size=batch_size, prefetch=prefetch)
