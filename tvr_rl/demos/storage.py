"""Recording demonstrations and their on-disk format.

A demo is a TensorDict ``[T]`` exactly as ``env.rollout`` returns it: the observation keys at step t
(``sim_state`` among them, the state *before* action t), ``action``, and ``("next", ...)`` with the
observation, reward and done flags after the action. On disk a demo is a directory::

    demo_0003/
        meta.json   # {"format_version": 1, "task", "env_options", "seed", "policy", "success", "length", ...}
        td/         # the TensorDict as a TensorDict memmap

A directory of demos holds ``demo_*/`` subdirectories and, when written by ``tvr-rl demo``, a
``summary.json``. Writes are atomic: a demo is written under a temporary name and renamed into place
only once complete, so a killed run never leaves anything that loads as a valid demo.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

from tvr_rl.io import staging_dir, write_json_atomic

FORMAT_VERSION = 1
META_FIELDS = ("format_version", "task", "env_options", "seed", "policy", "success", "length")


def record_demo(env, policy: Callable[[TensorDictBase], TensorDictBase], *, max_steps: int | None = None) -> TensorDict:
    """Run ``policy`` in ``env`` from a fresh reset until the episode ends; return the rollout ``[T]``.

    Args:
        env: a tvr_rl env (``SimEnv``), seeded by the caller with ``env.set_seed``.
        policy: a TorchRL-style policy writing ``"action"`` into the tensordict it gets; if it has a
            ``reset()`` method (scripted experts do) it is called before the episode.
        max_steps: upper bound on the episode length (default: the env's horizon).
    """
    if hasattr(policy, "reset"):
        policy.reset()
    steps = max_steps if max_steps is not None else env.sim.options["horizon"]
    return env.rollout(steps, policy, break_when_any_done=True).clone()


def demo_success(demo: TensorDictBase) -> bool:
    """Whether the task was achieved at any step of the demo (ground truth)."""
    return bool(demo.get(("next", "success")).any())


def save_demo(demo: TensorDictBase, path: str | os.PathLike, *, metadata: dict[str, Any]) -> Path:
    """Write ``demo`` to directory ``path`` atomically, with ``metadata`` (task, env_options, seed, policy).

    ``success`` and ``length`` are filled in from the demo itself. Raises ``FileExistsError`` if
    ``path`` exists.
    """
    path = Path(path)
    if path.exists():
        raise FileExistsError(f"demo directory {path} already exists; remove it or write elsewhere")
    missing = [k for k in ("task", "env_options", "seed", "policy") if k not in metadata]
    if missing:
        raise ValueError(f"save_demo metadata is missing {missing}; got keys {sorted(metadata)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = staging_dir(path.parent, path.name)
    try:
        demo.memmap(tmp / "td")
        meta = {**metadata, "format_version": FORMAT_VERSION, "success": demo_success(demo), "length": demo.shape[0]}
        write_json_atomic(tmp / "meta.json", meta)
        os.rename(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def load_demo_meta(path: str | os.PathLike) -> dict[str, Any]:
    """The metadata of the demo directory ``path``, checked for every field and the format version."""
    path = Path(path)
    meta_file = path / "meta.json"
    if not meta_file.is_file():
        raise FileNotFoundError(f"{path} is not a demo: {meta_file} is missing (was the recording killed?)")
    try:
        meta = json.loads(meta_file.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{meta_file} is corrupted: not valid JSON ({err})") from err
    missing = [k for k in META_FIELDS if k not in meta]
    if missing and (path / "pairs").is_dir():
        raise ValueError(
            f"{path} is a TVFS dataset (tvr-rl sample --out), not a demo directory; pass the demos it was sampled "
            "from (tvr-rl demo --out)"
        )
    if missing:
        raise ValueError(f"{meta_file} is corrupted: missing fields {missing}")
    if meta["format_version"] != FORMAT_VERSION:
        raise ValueError(f"{meta_file} has format_version {meta['format_version']}, this tvr_rl reads {FORMAT_VERSION}")
    return meta


def check_memmap_files(td_dir: str | os.PathLike, fix: str) -> None:
    """Check every ``*.memmap`` file of the TensorDict memmap ``td_dir`` against the shape and dtype its
    ``meta.json`` records, before anything maps it (mapping a short file writable grows it back, zero-filled).

    Raises:
        ValueError: a file is missing, shorter or longer than recorded, or a ``meta.json`` is unreadable;
            the message names the file and ends with ``fix``.
    """
    td_dir = Path(td_dir)
    for meta_file in sorted(td_dir.rglob("meta.json")):
        try:
            entries = json.loads(meta_file.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"{meta_file} is corrupted: not valid JSON ({err}); {fix}") from None
        for key, entry in entries.items():
            if not isinstance(entry, dict) or "shape" not in entry or "dtype" not in entry or entry.get("is_nested"):
                continue
            file = meta_file.parent / f"{key}.memmap"
            dtype = getattr(torch, str(entry["dtype"]).removeprefix("torch."), None)
            if not isinstance(dtype, torch.dtype):
                raise ValueError(f"{meta_file} is corrupted: unknown dtype {entry['dtype']!r} of {key!r}; {fix}")
            expected = math.prod(entry["shape"]) * dtype.itemsize
            size = file.stat().st_size if file.is_file() else None
            if size is None:
                raise ValueError(f"{file} is missing ({meta_file} lists it); {fix}")
            if size != expected:
                how = "truncated" if size < expected else "longer than recorded"
                raise ValueError(
                    f"{file} is {how}: {size} bytes, {meta_file} says {expected} "
                    f"({entry['dtype']} {list(entry['shape'])}); {fix}"
                )


def check_finite(td: TensorDictBase, where: str | os.PathLike, fix: str, chunk: int = 4096) -> None:
    """Raise ``ValueError`` naming the memmap file (or key) of the first floating leaf of ``td`` holding NaN or inf."""
    for key in sorted(td.keys(True, True), key=lambda k: k if isinstance(k, tuple) else (k,)):
        value = td.get(key)
        if not value.is_floating_point():
            continue
        for start in range(0, value.shape[0], chunk):
            bad = ~torch.isfinite(value[start : start + chunk])
            if bool(bad.any()):
                row = start + int(bad.reshape(bad.shape[0], -1).any(1).nonzero()[0, 0])
                name = getattr(value, "filename", None) or f"{where} {key!r}"
                raise ValueError(f"{name} holds non-finite values (NaN or inf, first at row {row}); {fix}")


def load_demo(path: str | os.PathLike) -> TensorDict:
    """Load one demo directory as a memory-mapped TensorDict ``[T]`` (metadata: :func:`load_demo_meta`).

    The memmap files are mapped read-only (copy-on-write), after their sizes are checked against the
    TensorDict's ``meta.json``; every floating value must be finite.
    """
    path = Path(path)
    meta = load_demo_meta(path)
    td_dir = path / "td"
    if not td_dir.is_dir():
        raise FileNotFoundError(f"{path} is not a complete demo: {td_dir} is missing")
    fix = f"the demo {path} is corrupted, record it again (tvr-rl demo) or remove it"
    check_memmap_files(td_dir, fix)
    try:
        td = TensorDict.load_memmap(td_dir, mode="r")
    except Exception as err:  # noqa: BLE001 - report any decoding failure with the path
        raise ValueError(f"{td_dir} is corrupted: could not load the TensorDict memmap ({err})") from err
    if td.shape[0] != meta["length"] or "action" not in td.keys():
        raise ValueError(
            f"{td_dir} is corrupted: expected a TensorDict [{meta['length']}] with 'action', got shape {tuple(td.shape)}"
        )
    check_finite(td, td_dir, fix)
    return td


def demo_dirs(directory: str | os.PathLike) -> list[Path]:
    """The demo subdirectories of ``directory`` in name order (or ``[directory]`` if it is one demo)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise FileNotFoundError(f"demo directory {directory} does not exist")
    if (directory / "meta.json").exists():
        return [directory]
    dirs = sorted(p for p in directory.iterdir() if p.is_dir() and p.name.startswith("demo_"))
    if not dirs:
        raise FileNotFoundError(
            f"{directory} holds no demos (no demo_*/ subdirectories); record some with `tvr-rl demo`"
        )
    return dirs


def load_demos(directory: str | os.PathLike) -> list[TensorDict]:
    """Every demo under ``directory`` as a list of TensorDicts ``[T]``."""
    return [load_demo(p) for p in demo_dirs(directory)]


def load_demos_with_meta(directory: str | os.PathLike) -> list[tuple[TensorDict, dict[str, Any]]]:
    """Every demo under ``directory`` with its metadata."""
    return [(load_demo(p), load_demo_meta(p)) for p in demo_dirs(directory)]
