"""The on-disk TVFS pair dataset: chunks while sampling, one TensorDict memmap when done.

Layout of a dataset directory ``DIR`` (``format_version`` 1)::

    DIR/
        config.json    # the run's resolved options and demo list, written first; a resume must match it
        chunks/        # while sampling: one TensorDict memmap per completed unit, renamed into place
            demo_0000_demo/       #   the demo's own T transitions
            demo_0000_seed_0003/  #   the N*K pairs of seed 3 of demo 0
        pairs/         # when done: TensorDict memmap [num_pairs] (TensorDict.load_memmap(DIR / "pairs"))
        meta.json      # when done: format_version, config, demos, counts, checksum, package versions
        summary.json   # when done: pairs, seeds, demos, seconds (what the CLI prints)

A dataset is complete when ``meta.json`` exists; ``chunks/`` is removed once ``pairs/`` and
``meta.json`` are written. Pairs are ordered demo by demo: the demo's T transitions, then seed by
seed, branch by branch, step by step — the order does not depend on the number of workers.

Examples:
    >>> from tvr_rl.sampling import load_pairs, pair_loader  # doctest: +SKIP
    >>> pairs = load_pairs("data/lap_joint")                   # doctest: +SKIP
    >>> batch = pair_loader(pairs, batch_size=64, seed=0).sample()  # doctest: +SKIP
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

from tvr_rl.demos.storage import write_json_atomic  # noqa: F401 - re-exported for the sampler

PAIRS_FORMAT_VERSION = 1
CHUNK_RE = re.compile(r"^demo_(\d{4,})_(demo|seed_(\d{4,}))$")


def chunk_name(demo_id: int, seed_index: int | None) -> str:
    """Directory name of a chunk: the demo's own transitions (``seed_index=None``) or one seed."""
    return f"demo_{demo_id:04d}_demo" if seed_index is None else f"demo_{demo_id:04d}_seed_{seed_index:04d}"


def write_chunk(chunks_dir: Path, name: str, td: TensorDictBase) -> Path:
    """Write ``td`` as the memmap ``chunks_dir/name`` atomically (temporary name, then rename).

    A run killed mid-write leaves only a ``.tmp-*`` directory, which :func:`completed_chunks`
    ignores and :func:`clean_partial_chunks` removes.
    """
    chunks_dir = Path(chunks_dir)
    final = chunks_dir / name
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}.tmp-", dir=chunks_dir))
    try:
        td.memmap(tmp / "td")
        os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def completed_chunks(chunks_dir: Path) -> set[str]:
    """Names of the chunks fully written under ``chunks_dir``."""
    chunks_dir = Path(chunks_dir)
    if not chunks_dir.is_dir():
        return set()
    return {p.name for p in chunks_dir.iterdir() if p.is_dir() and CHUNK_RE.match(p.name) and (p / "td").is_dir()}


def clean_partial_chunks(chunks_dir: Path) -> None:
    """Remove what a killed :func:`write_chunk` left behind."""
    chunks_dir = Path(chunks_dir)
    if chunks_dir.is_dir():
        for p in chunks_dir.iterdir():
            if p.name.startswith("."):
                shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)


def load_chunk(chunks_dir: Path, name: str) -> TensorDict:
    """A completed chunk as a memmapped TensorDict ``[n]``."""
    return TensorDict.load_memmap(Path(chunks_dir) / name / "td")


def consolidate(chunks_dir: Path, names: Iterable[str], pairs_dir: Path) -> TensorDict:
    """Concatenate the chunks ``names`` (in that order) into one memmap at ``pairs_dir``.

    The memmap is allocated once and filled chunk by chunk, so the dataset never has to fit in RAM.
    Written under a temporary name and renamed, like the chunks.
    """
    names = list(names)
    chunks = [load_chunk(chunks_dir, n) for n in names]
    total = sum(c.shape[0] for c in chunks)
    pairs_dir = Path(pairs_dir)
    if pairs_dir.exists():
        shutil.rmtree(pairs_dir)
    tmp = Path(tempfile.mkdtemp(prefix=".pairs.tmp-", dir=pairs_dir.parent))
    try:
        template = chunks[0][0]
        out = template.expand(total).memmap_like(tmp / "td")
        start = 0
        for chunk in chunks:
            out[start : start + chunk.shape[0]] = chunk
            start += chunk.shape[0]
        out.memmap_()  # flush metadata
        del out
        os.rename(tmp / "td", pairs_dir)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return TensorDict.load_memmap(pairs_dir)


def pairs_checksum(td: TensorDictBase, chunk: int = 4096) -> str:
    """SHA-256 over every leaf of ``td`` (sorted keys, raw bytes), read ``chunk`` rows at a time."""
    h = hashlib.sha256()
    keys = sorted(td.keys(True, True), key=lambda k: k if isinstance(k, tuple) else (k,))
    for key in keys:
        h.update(repr(key).encode())
        value = td.get(key)
        h.update(f"{tuple(value.shape)}{value.dtype}".encode())
        for start in range(0, max(value.shape[0], 1), chunk):
            block = value[start : start + chunk].contiguous()
            h.update(
                block.view(torch.uint8).numpy().tobytes() if block.dtype != torch.bool else block.numpy().tobytes()
            )
    return h.hexdigest()


def load_pairs_meta(directory: str | os.PathLike) -> dict[str, Any]:
    """The ``meta.json`` of a complete TVFS dataset, checked for its format version."""
    directory = Path(directory)
    meta_file = directory / "meta.json"
    if not meta_file.is_file():
        hint = (
            " (sampling unfinished: rerun `tvr-rl sample` with the same options to resume)"
            if (directory / "chunks").is_dir()
            else ""
        )
        raise FileNotFoundError(f"{directory} is not a complete TVFS dataset: {meta_file} is missing{hint}")
    meta = json.loads(meta_file.read_text())
    if meta.get("format_version") != PAIRS_FORMAT_VERSION:
        raise ValueError(
            f"{meta_file} has format_version {meta.get('format_version')}, this tvr_rl reads {PAIRS_FORMAT_VERSION}; "
            "resample the demos with this version"
        )
    return meta


def load_pairs(directory: str | os.PathLike) -> TensorDict:
    """The pairs of a complete TVFS dataset as a memory-mapped TensorDict ``[num_pairs]`` (no copy).

    Keys: every observation modality at ``s_t`` and under ``("next", ...)`` at ``s_{t+1}``
    (``pixels, depth, force_torque, velocity, observation, position, goal_position, progress_gt,
    success``; no ``sim_state``), ``action``, ``demo_action``, ``("next", "reward"/"done"/...)``
    and the branch metadata ``demo_id, seed_index, branch_index, step_in_branch, demo_step, tau,
    theta, cos_sim, is_demo`` (each ``[1]``; ``-1`` indices for the demo's own transitions).
    """
    directory = Path(directory)
    meta = load_pairs_meta(directory)
    td = TensorDict.load_memmap(directory / "pairs")
    if td.shape[0] != meta["counts"]["pairs"]:
        raise ValueError(
            f"{directory / 'pairs'} holds {td.shape[0]} pairs but meta.json says {meta['counts']['pairs']}; "
            "the dataset is corrupted, resample with overwrite=True"
        )
    return td


def pair_loader(
    pairs: TensorDictBase | str | os.PathLike,
    batch_size: int,
    *,
    seed: int | None = None,
    drop_last: bool = False,
    keys: Iterable[str | tuple[str, ...]] | None = None,
):
    """A TorchRL replay buffer that yields shuffled batches of pairs straight from the memmap.

    Each epoch visits every pair once (``SamplerWithoutReplacement``); iterating the buffer goes
    through one epoch, ``.sample()`` draws the next batch. Nothing is copied into memory but the
    batches.

    Args:
        pairs: a TensorDict from :func:`load_pairs`, or a dataset directory.
        batch_size: pairs per batch.
        seed: seed of the shuffling generator (``None``: torch's global RNG).
        drop_last: drop the last incomplete batch of an epoch.
        keys: keep only these keys in the batches (e.g. ``["pixels", ("next", "pixels")]``).
    """
    from torchrl.data import TensorDictReplayBuffer, TensorStorage
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement

    if not isinstance(pairs, TensorDictBase):
        pairs = load_pairs(pairs)
    if keys is not None:
        pairs = pairs.select(*keys)
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    generator = None if seed is None else torch.Generator().manual_seed(seed)
    buffer = TensorDictReplayBuffer(
        storage=TensorStorage(pairs),
        sampler=SamplerWithoutReplacement(drop_last=drop_last, shuffle=True),
        batch_size=batch_size,
        generator=generator,
    )
    return buffer
