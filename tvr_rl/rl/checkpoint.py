"""Atomic, resumable SAC checkpoints: networks, optimizers, alpha, replay buffer, RNG states, counters.

Layout under ``<run_dir>/checkpoints/``::

    frames_<N>/state.pt        # torch.save dict, FORMAT_VERSION below; torch.load(..., weights_only=True) reads it
    frames_<N>/replay_buffer/  # TensorDictReplayBuffer.dumps (storage, writer cursor, sampler)
    frames_<N>/replay_buffer.json  # {"files": {path: [bytes, sha256]}}: what the dump held when it was written
    latest.json                # {"name": "frames_<N>", "counters": {...}}: the one to resume from

A checkpoint is written into a hidden temporary folder, renamed into place, and only then named
in ``latest.json`` (itself replaced atomically), so a kill at any moment leaves the previous
checkpoint whole. Older checkpoints beyond ``keep`` are deleted after the new one is named.

A checkpoint whose ``state.pt`` does not load, or whose ``replay_buffer/`` differs from its
``replay_buffer.json`` or does not load, is passed over for the newest older one, with a printed line.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any

import torch
from torchrl.data import ReplayBuffer

from tvr_rl.io import check_free_space, disk_full, is_disk_full, write_json_atomic
from tvr_rl.training.checkpoint import load_weights_only, rng_state, set_rng_state, weights_only_refusal

FORMAT_VERSION = 1
LATEST = "latest.json"
BUFFER = "replay_buffer"
BUFFER_FILES = "replay_buffer.json"


def checkpoint_name(env_steps: int) -> str:
    """The folder name of the checkpoint written at ``env_steps`` (``frames_<N>``, zero-padded so names sort by N)."""
    return f"frames_{int(env_steps):012d}"


def save_training_state(
    checkpoint_dir: str | os.PathLike,
    *,
    counters: dict[str, int | float],
    modules: dict[str, torch.nn.Module],
    optimizers: dict[str, torch.optim.Optimizer],
    replay_buffer: ReplayBuffer | None,
    extra: dict[str, Any] | None = None,
    keep: int = 2,
) -> Path:
    """Write one checkpoint named after ``counters["env_steps"]`` and make it the latest.

    Args:
        modules: state-dict holders, e.g. ``{"loss": sac_loss}`` (actor, critics, targets, log-alpha).
        optimizers: e.g. ``make_optimizers(...)``.
        replay_buffer: dumped whole (None: not saved, resume starts with an empty buffer).
        extra: saved as ``payload["extra"]``: tensors, numbers, strings, lists and dicts only (``state.pt`` is read
            with ``torch.load(weights_only=True)``).
        keep: how many checkpoints stay on disk (>= 1).
    """
    if keep < 1:
        raise ValueError(f"keep must be >= 1 checkpoint, got {keep}")
    root = Path(checkpoint_dir)
    root.mkdir(parents=True, exist_ok=True)
    name = checkpoint_name(counters["env_steps"])
    tmp = root / f".tmp-{name}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    payload = {
        "format_version": FORMAT_VERSION,
        "counters": dict(counters),
        "modules": {key: module.state_dict() for key, module in modules.items()},
        "optimizers": {key: opt.state_dict() for key, opt in optimizers.items()},
        "rng": rng_state(),
        "extra": extra or {},
    }
    # the buffer is dumped through a memory map: on a full disk that ends the process with SIGBUS, so check first
    check_free_space(root, _tensor_bytes(payload) + _buffer_bytes(replay_buffer), "a checkpoint")
    tmp.mkdir()
    try:
        with open(tmp / "state.pt", "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        if replay_buffer is not None:
            replay_buffer.dumps(tmp / BUFFER)
            write_json_atomic(tmp / BUFFER_FILES, {"files": _buffer_files(tmp / BUFFER, sync=True)})
    except BaseException as err:
        shutil.rmtree(tmp, ignore_errors=True)
        if is_disk_full(err):
            raise disk_full(root, "a checkpoint") from None
        raise
    final = root / name
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    write_json_atomic(root / LATEST, {"name": name, "counters": dict(counters)})
    kept = sorted(p for p in root.glob("frames_*") if p.is_dir())
    for old in kept[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    for stale in root.glob(".tmp-*"):  # left by a run killed mid-write
        shutil.rmtree(stale, ignore_errors=True)
    return final


def _tensor_bytes(obj: Any) -> int:
    """Bytes of the tensors in a nested payload (state dicts, optimizer states)."""
    if isinstance(obj, torch.Tensor):
        return obj.numel() * obj.element_size()
    if isinstance(obj, dict):
        return sum(_tensor_bytes(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return sum(_tensor_bytes(v) for v in obj)
    return 0


def _buffer_bytes(replay_buffer: ReplayBuffer | None) -> int:
    """Bytes the replay buffer's storage dumps (its whole allocated storage; 0 before the first write)."""
    storage = getattr(getattr(replay_buffer, "_storage", None), "_storage", None)
    if storage is None:
        return 0
    if hasattr(storage, "items"):
        return sum(t.numel() * t.element_size() for t in storage.values(True, True))
    return _tensor_bytes(storage)


def _buffer_files(folder: Path, *, sync: bool = False) -> dict[str, list]:
    """``{path: [bytes, sha256]}`` of every file under ``folder`` (paths relative to it, ``/``-separated); ``sync``:
    each file is also flushed to disk, as ``state.pt`` is."""
    files = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        digest = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
            if sync:
                os.fsync(f.fileno())
        files[path.relative_to(folder).as_posix()] = [path.stat().st_size, digest.hexdigest()]
    return files


def _load_buffer(path: Path, replay_buffer: ReplayBuffer) -> str:
    """Load the checkpoint folder ``path``'s replay buffer into ``replay_buffer`` (emptied when it saved none);
    ``""``, or why not (a file differs from ``replay_buffer.json``, or TorchRL's ``loads`` fails)."""
    folder = path / BUFFER
    if not folder.exists():
        if len(replay_buffer):  # left by a damaged newer checkpoint
            replay_buffer.empty()
        return ""
    if (path / BUFFER_FILES).is_file():  # checkpoints written before the file list have none: loads checks alone
        try:
            written = json.loads((path / BUFFER_FILES).read_text())["files"]
        except (OSError, ValueError, KeyError, TypeError) as err:
            return f"{BUFFER_FILES} is unreadable ({type(err).__name__})"
        found = _buffer_files(folder)
        for name, (size, digest) in sorted(written.items()):
            if name not in found:
                return f"{name} is missing"
            if found[name][0] != size:
                return f"{name} has {found[name][0]} bytes, {size} were written"
            if found[name][1] != digest:
                return f"{name} differs from what was written (sha256)"
    try:
        replay_buffer.loads(folder)
    except Exception as err:  # noqa: BLE001 - json, pickle, key or OS errors of a damaged dump
        text = str(err).strip().splitlines()
        return f"{type(err).__name__}: {text[0][:160] if text else 'no message'}"
    return ""


def _read(path: Path, replay_buffer: ReplayBuffer | None = None) -> tuple[dict[str, Any] | None, str]:
    """``(payload, "")`` of the checkpoint folder ``path``, its buffer loaded into ``replay_buffer`` (if given), or
    ``(None, what is damaged)``."""
    payload, why = _read_state(path)
    if payload is None:
        return None, f"{path / 'state.pt'} is unreadable ({why})"
    if replay_buffer is not None:
        why = _load_buffer(path, replay_buffer)
        if why:
            return None, f"{path / BUFFER} is damaged ({why})"
    return payload, ""


def _read_state(path: Path) -> tuple[dict[str, Any] | None, str]:
    """``(payload, "")`` of ``path/state.pt``, or ``(None, why)`` when it cannot be read (truncated, garbled)."""
    try:
        payload = load_weights_only(path / "state.pt")
    except Exception as err:  # noqa: BLE001 - zip, pickle, EOF or OS errors of a damaged file
        refused = weights_only_refusal(err)
        if refused is not None:
            return None, f"it holds an object that torch.load(weights_only=True) refuses ({refused})"
        text = str(err).strip().splitlines()
        return None, f"{type(err).__name__}: {text[0][:160] if text else 'no message'}"
    if not isinstance(payload, dict):
        return None, f"it holds a {type(payload).__name__}, not a checkpoint dict"
    return payload, ""


def _older_checkpoints(root: Path, than: str | None) -> list[Path]:
    """The complete checkpoint folders under ``root`` older than the one named ``than`` (all if None), newest first."""
    kept = sorted((p for p in root.glob("frames_*") if p.is_dir() and (p / "state.pt").is_file()), reverse=True)
    return [p for p in kept if than is None or p.name < than]


def _fall_back(
    root: Path, than: str | None, problem: str, replay_buffer: ReplayBuffer | None = None
) -> tuple[Path, dict[str, Any]]:
    """The newest readable checkpoint older than ``than`` (its buffer loaded into ``replay_buffer``, if given),
    announced with a printed line; else a one-line error."""
    for older in _older_checkpoints(root, than):
        payload, _ = _read(older, replay_buffer)
        if payload is not None:
            print(f"checkpoint: {problem}; resuming from the older kept checkpoint {older}", flush=True)
            return older, payload
    raise ValueError(f"{problem}, and {root} holds no older readable checkpoint; delete {root} to start over")


def latest_checkpoint(checkpoint_dir: str | os.PathLike) -> Path | None:
    """The folder ``latest.json`` names, or None when there is no complete checkpoint.

    When ``latest.json`` is unreadable, or names a checkpoint that is missing or whose ``state.pt`` does
    not load, the newest older kept checkpoint is returned instead, with a printed line saying so.

    Raises:
        ValueError: ``latest.json`` or its checkpoint is damaged and no older checkpoint is readable.
    """
    root = Path(checkpoint_dir)
    pointer = root / LATEST
    if not pointer.is_file():
        return None
    try:
        name = json.loads(pointer.read_text())["name"]
        if not isinstance(name, str) or not name.startswith("frames_"):
            raise TypeError(f"'name' is {name!r}")
    except (OSError, ValueError, KeyError, TypeError) as err:  # ValueError: JSONDecodeError, UnicodeDecodeError
        return _fall_back(root, None, f"{pointer} is unreadable ({type(err).__name__}: {err})")[0]
    path = root / name
    if not (path / "state.pt").is_file():
        return _fall_back(root, name, f"{pointer} names {name}, which is missing")[0]
    payload, why = _read(path)
    if payload is None:
        return _fall_back(root, name, why)[0]
    return path


def load_training_state(
    path: str | os.PathLike,
    *,
    modules: dict[str, torch.nn.Module],
    optimizers: dict[str, torch.optim.Optimizer],
    replay_buffer: ReplayBuffer | None,
    restore_rng: bool = True,
) -> dict[str, Any]:
    """Load a checkpoint folder into ``modules``, ``optimizers`` and ``replay_buffer``; return its payload.

    If ``path/state.pt`` cannot be read (truncated, garbled), or its ``replay_buffer/`` is damaged (a file missing,
    cut or changed since it was written, or a dump TorchRL cannot load), the newest older checkpoint beside it is
    loaded instead, with a printed line saying so; ``payload["path"]`` is the folder actually loaded.
    """
    path = Path(path)
    payload, why = _read(path, replay_buffer)
    if payload is None:
        path, payload = _fall_back(path.parent, path.name, why, replay_buffer)
    if payload.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"checkpoint {path} has format {payload.get('format_version')}, this code reads {FORMAT_VERSION}"
        )
    for key, module in modules.items():
        module.load_state_dict(payload["modules"][key])
    for key, opt in optimizers.items():
        opt.load_state_dict(payload["optimizers"][key])
    if restore_rng:
        set_rng_state(payload["rng"])
    payload["path"] = str(path)
    return payload
