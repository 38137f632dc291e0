"""The on-disk TVFS pair dataset: one TensorDict memmap, filled in place part by part while sampling.

A dataset is made of parts: each demo's own ``T`` transitions, and each seed state's ``N * K`` branch
pairs. Layout of a dataset directory ``DIR`` (``format_version`` 2)::

    DIR/
        config.json    # the run's resolved options and demo list, written first; a resume must match it
        pairs.partial/ # while sampling: the TensorDict memmap [num_pairs], allocated when the first part ends
        chunks/        # while sampling: one marker per written part (rows, offset, sha256), written atomically
            demo_0000_demo.json       #   the demo's own T transitions
            demo_0000_seed_0003.json  #   the N*K pairs of seed state 3 of demo 0
        pairs/         # when done: pairs.partial renamed (TensorDict.load_memmap(DIR / "pairs"))
        meta.json      # when done: format_version, config, demos, counts, units (the parts), checksum, versions
        summary.json   # when done: pairs, seeds, demos, seconds (what the CLI prints)

(``chunks/`` and ``meta.json["units"]`` are the on-disk names of the parts, kept so that existing
datasets and unfinished runs stay readable.) Every part owns a fixed range of rows, known before
sampling starts, and whoever computes it (this process or a worker) writes its rows straight into the
memmap and then its marker; nothing is copied again at the end. A part killed mid-write has no marker
and is recomputed on resume. The dataset is complete when ``meta.json`` exists. Pairs are ordered demo
by demo: the demo's T transitions, then seed state by seed state, branch by branch, step by step — the
order does not depend on the number of workers. The checksum combines the parts' own SHA-256 digests
in that order (:func:`dataset_checksum` recomputes it from the files).

Examples:
    >>> from tvr_rl.sampling import load_pairs, pair_loader  # doctest: +SKIP
    >>> pairs = load_pairs("data/lap_joint")                   # doctest: +SKIP
    >>> batch = pair_loader(pairs, batch_size=64, seed=0).sample()  # doctest: +SKIP
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

from tvr_rl.demos.storage import check_finite, check_memmap_files
from tvr_rl.io import disk_full, is_disk_full, write_json_atomic

PAIRS_FORMAT_VERSION = 2
PARTIAL_NAME = "pairs.partial"  # the memmap while sampling
MARKERS_NAME = "chunks"  # the parts' markers while sampling
PART_RE = re.compile(r"^demo_(\d{4,})_(demo|seed_(\d{4,}))$")


def part_name(demo_id: int, seed_index: int | None) -> str:
    """Name of a part: the demo's own transitions (``seed_index=None``) or the branches of one seed state."""
    return f"demo_{demo_id:04d}_demo" if seed_index is None else f"demo_{demo_id:04d}_seed_{seed_index:04d}"


class PairWriter:
    """The dataset memmap of one sampling run, opened lazily (once per process) and written in place.

    Args:
        out_dir: the dataset directory.
        total: rows of the finished dataset (every part's size is known before sampling starts).
    """

    def __init__(self, out_dir: str | os.PathLike, total: int):
        self.out_dir = Path(out_dir)
        self.total = int(total)
        self._td: TensorDict | None = None

    @property
    def markers_dir(self) -> Path:
        return self.out_dir / MARKERS_NAME

    @property
    def path(self) -> Path:
        return self.out_dir / PARTIAL_NAME

    def open(self, template: TensorDictBase) -> TensorDict:
        """The memmap, allocated from ``template``'s keys, shapes and dtypes if no process has yet."""
        if self._td is None:
            if not self.path.is_dir():
                tmp = Path(tempfile.mkdtemp(prefix=".alloc-", dir=self.markers_dir))
                try:
                    template[0].expand(self.total).memmap_like(tmp / "td")
                    try:
                        os.rename(tmp / "td", self.path)
                    except OSError:
                        if not self.path.is_dir():  # not another worker's allocation that won the race
                            raise
                finally:
                    shutil.rmtree(tmp, ignore_errors=True)
            self._td = TensorDict.load_memmap(self.path)
            if self._td.shape[0] != self.total:
                raise RuntimeError(f"{self.path} holds {self._td.shape[0]} rows, this run needs {self.total}")
        return self._td

    def close(self) -> None:
        self._td = None


def write_part(writer: PairWriter, name: str, td: TensorDictBase, offset: int) -> Path:
    """Write part ``name`` (``td [n]``) into rows ``[offset, offset + n)`` of the dataset, then its marker.

    The marker (rows, offset, SHA-256 of ``td``) is written atomically after the rows, so a run killed
    mid-write leaves the part unmarked and a resume recomputes it.
    """
    n = int(td.shape[0])
    if offset < 0 or offset + n > writer.total:
        raise ValueError(f"part {name} ({n} rows at {offset}) does not fit a dataset of {writer.total} rows")
    data = writer.open(td)
    for key in data.keys(True, True):
        _write_rows(data.get(key), td.get(key), offset, key)
    marker = writer.markers_dir / f"{name}.json"
    payload = {"name": name, "offset": int(offset), "rows": n, "sha256": pairs_checksum(td)}
    write_json_atomic(marker, payload, fsync=False)  # the rows are in the page cache too (a kill keeps both)
    return marker


def _write_rows(target: torch.Tensor, value: torch.Tensor, offset: int, key) -> None:
    """Write ``value`` into rows ``offset...`` of the memory-mapped ``target`` with ``pwrite`` on its file.

    The same bytes as ``target[offset : offset + n] = value``, ~10x faster for a fresh dataset: assigning
    through the mapping page-faults on every first-touched page (measured: 1.5 GB in 3.9 s vs 0.37 s).
    Readers of the mapping see the data (one page cache).
    """
    if value.dtype != target.dtype or value.shape[1:] != target.shape[1:]:
        raise ValueError(
            f"{key!r}: the part has {value.dtype} rows of shape {tuple(value.shape[1:])}, the dataset "
            f"{target.dtype} rows of {tuple(target.shape[1:])}; the demos' env options differ"
        )
    filename = getattr(target, "filename", None)
    value = value.detach().contiguous()
    if filename is None:  # not file-backed: plain assignment
        target[offset : offset + value.shape[0]] = value
        return
    row = math.prod(target.shape[1:]) * target.element_size()
    buf = memoryview(value.view(torch.uint8).numpy() if value.dtype != torch.bool else value.numpy()).cast("B")
    fd = os.open(filename, os.O_WRONLY)
    try:
        done = 0
        while done < len(buf):
            done += os.pwrite(fd, buf[done:], offset * row + done)
    except OSError as err:
        if is_disk_full(err):
            raise disk_full(Path(filename).parent, f"TVFS pairs ({key!r})") from None
        raise
    finally:
        os.close(fd)


def part_markers(markers_dir: Path) -> dict[str, dict[str, Any]]:
    """The markers of the parts fully written under ``markers_dir``: ``{name: {offset, rows, sha256}}``."""
    markers_dir = Path(markers_dir)
    if not markers_dir.is_dir():
        return {}
    out = {}
    for p in markers_dir.iterdir():
        if p.suffix == ".json" and PART_RE.match(p.stem):
            out[p.stem] = json.loads(p.read_text())
    return out


def written_parts(markers_dir: Path) -> set[str]:
    """Names of the parts fully written under ``markers_dir``."""
    return set(part_markers(markers_dir))


def remove_temporaries(markers_dir: Path) -> None:
    """Remove what a killed allocation or marker write left behind (dot-prefixed temporaries)."""
    markers_dir = Path(markers_dir)
    if markers_dir.is_dir():
        for p in markers_dir.iterdir():
            if p.name.startswith("."):
                shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)


def combine_digests(parts: Sequence[tuple[str, str]]) -> str:
    """The dataset checksum: SHA-256 over the ``(name, part sha256)`` list in dataset order."""
    h = hashlib.sha256()
    for name, digest in parts:
        h.update(f"{name} {digest}\n".encode())
    return h.hexdigest()


def publish(writer: PairWriter, parts: Sequence[tuple[str, int, int]]) -> tuple[TensorDict, str]:
    """Check that every part ``(name, offset, rows)`` is marked, publish ``pairs/``; return it and the checksum."""
    markers = part_markers(writer.markers_dir)
    digests = []
    for name, offset, rows in parts:
        marker = markers.get(name)
        if marker is None or (marker["offset"], marker["rows"]) != (offset, rows):
            raise RuntimeError(
                f"part {name} (rows {offset}..{offset + rows}) is missing or inconsistent in {writer.markers_dir}: "
                f"{marker}; rerun to resume, or resample with overwrite=True"
            )
        digests.append((name, marker["sha256"]))
    writer.close()
    pairs_dir = writer.out_dir / "pairs"
    if pairs_dir.exists():
        shutil.rmtree(pairs_dir)
    os.rename(writer.path, pairs_dir)
    return TensorDict.load_memmap(pairs_dir, mode="r"), combine_digests(digests)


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
            # The array's buffer is hashed in place (the same bytes as tobytes(), without the copy).
            h.update(block.view(torch.uint8).numpy() if block.dtype != torch.bool else block.numpy())
    return h.hexdigest()


def dataset_checksum(directory: str | os.PathLike) -> str:
    """Recompute a complete dataset's checksum from its files (equals ``meta.json["checksum"]`` if intact)."""
    meta = load_pairs_meta(directory)
    pairs = load_pairs(directory)
    return combine_digests(
        [(name, pairs_checksum(pairs[offset : offset + rows])) for name, offset, rows in meta["units"]]
    )


def load_pairs_meta(directory: str | os.PathLike) -> dict[str, Any]:
    """The ``meta.json`` of a complete TVFS dataset, checked for its format version."""
    directory = Path(directory)
    meta_file = directory / "meta.json"
    if not meta_file.is_file():
        hint = (
            " (sampling unfinished: rerun `tvr-rl sample` with the same options to resume)"
            if (directory / MARKERS_NAME).is_dir()
            else ""
        )
        if not hint:
            hint = f"; create one with `tvr-rl sample --demos DEMOS --out {directory}`"
        raise FileNotFoundError(f"{directory} is not a complete TVFS dataset: {meta_file} is missing{hint}")
    try:
        meta = json.loads(meta_file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{meta_file} is corrupted: not valid JSON ({err}); {_resample(directory)}") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{meta_file} is corrupted: not a JSON object; {_resample(directory)}")
    if meta.get("format_version") != PAIRS_FORMAT_VERSION:
        raise ValueError(
            f"{meta_file} has format_version {meta.get('format_version')}, this tvr_rl reads {PAIRS_FORMAT_VERSION}; "
            "resample the demos with this version"
        )
    missing = [key for key in META_FIELDS if key not in meta]
    if not missing and "pairs" not in meta["counts"]:
        missing = ["counts.pairs"]
    if missing:
        raise ValueError(f"{meta_file} is corrupted: it lacks {missing}; {_resample(directory)}")
    return meta


META_FIELDS = (
    "format_version",
    "counts",
)  # what every reader needs; `tvr-rl sample` also records units (parts), checksum


def _resample(directory: str | os.PathLike) -> str:
    return f"resample it with `tvr-rl sample --demos DEMOS --out {directory} --overwrite`"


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
    pairs_dir = directory / "pairs"
    fix = f"the dataset is corrupted, {_resample(directory)}"
    if not pairs_dir.is_dir():
        raise ValueError(f"{pairs_dir} is missing though {directory / 'meta.json'} exists; {fix}")
    # Sizes first, then a read-only (copy-on-write) mapping: a writable one grows a short file back, zero-filled.
    check_memmap_files(pairs_dir, fix)
    try:
        td = TensorDict.load_memmap(pairs_dir, mode="r")
    except Exception as err:  # noqa: BLE001 - report any decoding failure with the path
        raise ValueError(f"{pairs_dir} could not be loaded as a TensorDict memmap ({err}); {fix}") from err
    if td.ndim != 1 or td.shape[0] != meta["counts"]["pairs"]:
        raise ValueError(f"{pairs_dir} holds {td.shape[0]} pairs but meta.json says {meta['counts']['pairs']}; {fix}")
    return td


def verify_dataset(directory: str | os.PathLike) -> None:
    """Check a complete dataset against the checksum its ``meta.json`` records (reads every byte once);
    a dataset without one (e.g. :func:`tvr_rl.training.synthetic.write_square_pairs`) for sizes and finite values.

    Raises:
        ValueError: a file is truncated, holds NaN/inf, or the data differ from the recorded checksum;
            the message names the file (or ``pairs/``) and how to resample.
    """
    directory = Path(directory)
    meta = load_pairs_meta(directory)
    fix = f"the dataset is corrupted, {_resample(directory)}"
    if "checksum" not in meta or "units" not in meta:  # not written by `tvr-rl sample`: sizes and finiteness only
        check_finite(load_pairs(directory), directory / "pairs", fix)
        return
    actual = dataset_checksum(directory)
    if actual != meta["checksum"]:
        check_finite(load_pairs(directory), directory / "pairs", fix)  # names the file when it can
        raise ValueError(
            f"{directory / 'pairs'} does not match the checksum in {directory / 'meta.json'} "
            f"({meta['checksum'][:12]}..., the files give {actual[:12]}...): modified or corrupted; {fix}"
        )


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
