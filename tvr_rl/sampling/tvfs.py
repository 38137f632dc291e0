"""The TVFS collector: branch short perturbed rollouts off recorded demos (Sec. III-A, Fig. 2).

For a demo of length ``T`` (Sec. IV defaults: interval ``I = 50``, branches ``N = 5``, steps per
branch ``K = 10``, ``theta in [pi/12, pi/4]``):

1. seeds ``Q_i`` are the demo states at ``t = 0, I, 2I, ...`` with ``t + K <= T``, so a demo has
   ``floor((T - K) / I) + 1`` seeds;
2. from each seed, ``N`` branches run ``K`` steps; the action at branch step ``k`` is the demo action
   ``a_demo[t + k]`` perturbed within the cone of half-angle ``theta(tau)``, ``tau = (t + k) / (T - 1)``
   (the task time of the demo step it replaces), see :class:`~tvr_rl.sampling.ConePolicy`;
3. every transition ``(s, ("next", s'))`` is kept as a pair, together with the demo's own ``T``
   transitions: a demo yields exactly ``T + seeds * N * K`` pairs.

A branch starts with ``env.reset(td, set_state=True)`` from the seed's recorded ``sim_state`` and
runs ``env.rollout(K, policy, auto_reset=False, tensordict=reset_td)`` (:mod:`tvr_rl.sampling.branches`);
with ``workers > 1`` whole seeds run in worker processes, or ``workers`` branches side by side in a
TorchRL ``ParallelEnv`` (:mod:`tvr_rl.sampling.collect`). Each branch draws from its own generator
seeded from ``(seed, demo_id, seed_index, branch_index)``, so the dataset does not depend on the
number of workers. Every seed owns a fixed row range of the dataset and is marked when written (see
:mod:`tvr_rl.sampling.dataset`), so a killed run resumes where it stopped.

This module plans a run (seeds, row ranges, checks of the options and demos) and writes its metadata.

Examples:
    >>> from tvr_rl.sampling import sample  # doctest: +SKIP
    >>> summary = sample("demos/lap_joint", "data/lap_joint", workers=2)  # doctest: +SKIP
    >>> summary["pairs"]  # doctest: +SKIP
    700
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from tvr_rl.envs import TASKS, recorded_render_options
from tvr_rl.sampling import dataset as ds
from tvr_rl.sampling.branches import NEXT_EXTRA_KEYS, demo_pairs
from tvr_rl.sampling.collect import (
    DemoInfo,
    _collect_in_pool,
    _collect_in_process,
    _collect_parallel_env,
    _Unit,
    _UnitContext,
    resolve_start_method,
)
from tvr_rl.sampling.cone import cone_options, normalize_groups
from tvr_rl.sampling.variance import TemporalVariance, check_theta_range


# ----------------------------------------------------------------------------- schedule arithmetic
def seed_starts(length: int, interval: int, steps_per_branch: int) -> list[int]:
    """The demo steps ``t = 0, I, 2I, ...`` with ``t + K <= T`` where branches start (Sec. III-A, step 1)."""
    return list(range(0, length - steps_per_branch + 1, interval))


def num_pairs(length: int, interval: int, branches: int, steps_per_branch: int) -> int:
    """Pairs one demo of ``length`` steps yields: ``T + seeds * N * K``."""
    return length + len(seed_starts(length, interval, steps_per_branch)) * branches * steps_per_branch


def default_action_groups(task: str, action_dim: int) -> list[list[int]]:
    """The action groups registered for ``task`` (:attr:`tvr_rl.envs.TaskInfo.action_groups`), or one group of
    every dimension for a task without any (or an unregistered one)."""
    groups = TASKS[task].action_groups if task in TASKS else None
    return normalize_groups(groups, action_dim)


# ----------------------------------------------------------------------------- validation
def _check_count(name: str, value: Any, flag: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(
            f"{name} must be an integer >= 1, got {value!r}; pass e.g. {flag} (Sec. IV uses {_PAPER[name]})"
        )
    return int(value)

MIN_IMAGE_SIZE, MAX_IMAGE_SIZE = 16, 512  # the lap joint's own bounds; the models read 64, 128 or 256
_PAPER = {"interval": 50, "branches": 5, "steps_per_branch": 10, "workers": 1}


def _demo_fingerprint(td: TensorDictBase) -> str:
    h = hashlib.sha256(td.get("action").contiguous().numpy().tobytes())
    h.update(td.get("sim_state")[0].contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def _load_demos(
    demos_dir, task: str | None, steps_per_branch: int, image_size: int | None
) -> tuple[str, list[DemoInfo]]:
    from tvr_rl.demos.storage import demo_dirs, load_demo, load_demo_meta

    demos_dir = Path(demos_dir)
    if not demos_dir.is_dir():
        raise FileNotFoundError(
            f"demo directory {demos_dir} does not exist; record demos with `tvr-rl demo --out {demos_dir}`"
        )
    try:
        paths = demo_dirs(demos_dir)
    except FileNotFoundError as err:
        raise ValueError(f"{err}") from None
    metas = [load_demo_meta(p) for p in paths]
    tasks = sorted({m["task"] for m in metas})
    if len(tasks) > 1:
        by_task = {t: [p.name for p, m in zip(paths, metas, strict=True) if m["task"] == t] for t in tasks}
        raise ValueError(f"{demos_dir} mixes demos of several tasks {by_task}; sample one task per directory")
    if task is not None and tasks[0] != task:
        raise ValueError(
            f"{demos_dir} holds {tasks[0]!r} demos but task={task!r} was requested; pass task={tasks[0]!r} or other demos"
        )
    short = [(p.name, m["length"]) for p, m in zip(paths, metas, strict=True) if m["length"] < steps_per_branch]
    if short:
        raise ValueError(
            f"demos {short} are shorter than steps_per_branch={steps_per_branch}; "
            f"lower steps_per_branch to <= {min(n for _, n in short)} or drop those demos"
        )
    demos = []
    for i, (path, meta) in enumerate(zip(paths, metas, strict=True)):
        options = dict(meta["env_options"])
        options.update(recorded_render_options(meta["task"], options))  # branch with the demo's own camera
        replay = False
        if image_size is not None and (options.get("image_size") != image_size or not options.get("camera", True)):
            options["image_size"] = int(image_size)
            if "camera" in options:
                options["camera"] = True
            replay = True
        demos.append(DemoInfo(i, path.name, load_demo(path), options, replay, str(path)))
    return tasks[0], demos


def _demo_obs_keys(demo: TensorDictBase) -> list[str]:
    """The observation keys of a recorded demo: what the env emitted under ``"next"``, minus ``sim_state``."""
    nxt = demo.get("next")
    return [k for k in nxt.keys() if k != "sim_state" and k not in NEXT_EXTRA_KEYS]


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {}
    for name in ("tvr_rl", "torch", "torchrl", "tensordict", "numpy", "pybullet", "robosuite", "mujoco"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            continue
    return out


OUTPUTS = ("config.json", "chunks", ds.STORE_NAME, "pairs", "meta.json", "summary.json")
"""What a sampling run writes into its ``out_dir`` (anything else there is left alone)."""


def _prepare_out_dir(out_dir: Path, config: dict[str, Any], overwrite: bool) -> tuple[bool, Path | None]:
    """Make ``out_dir`` ready; return whether an unfinished run of the same config is resumed, and where
    an overwritten dataset was moved aside (``out_dir/.old-<pid>``; restored if this run fails)."""
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"{out_dir} is a file; pass a folder (or a new path) for the dataset")
    backup = None
    present = [name for name in OUTPUTS if (out_dir / name).exists()] if out_dir.is_dir() else []
    if overwrite and present:
        # The old dataset is kept aside until the new one is complete: a failed or interrupted run gives it back.
        backup = out_dir / f".old-{os.getpid()}"
        if backup.exists():
            shutil.rmtree(backup)
        backup.mkdir()
        for name in present:
            os.rename(out_dir / name, backup / name)
    if (out_dir / "meta.json").exists():
        raise FileExistsError(
            f"{out_dir} already holds a complete TVFS dataset; pass overwrite=True (--overwrite) to replace it "
            "or choose another output directory"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    config_file = out_dir / "config.json"
    if config_file.exists():
        try:
            previous = json.loads(config_file.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            previous = {"config.json": "unreadable"}
        if previous != config:
            diff = sorted(k for k in set(previous) | set(config) if previous.get(k) != config.get(k))
            raise ValueError(
                f"{out_dir} holds an unfinished TVFS run with different {diff} "
                f"(was {[previous.get(k) for k in diff]}, now {[config.get(k) for k in diff]}); rerun with the "
                "same options to resume, or pass overwrite=True to start over"
            )
        return True, backup
    ds.write_json_atomic(config_file, config)
    return False, backup


def _remove_outputs(out_dir: Path) -> None:
    for name in OUTPUTS:
        path = out_dir / name
        shutil.rmtree(path, ignore_errors=True) if path.is_dir() else path.unlink(missing_ok=True)


def _undo(out_dir: Path, backup: Path | None, resumed: bool) -> None:
    """After a failed run: give an overwritten dataset back, or drop a fresh run that wrote no unit yet
    (so that a corrected rerun is not taken for a resume of it); a resumable run is kept."""
    if backup is not None:
        _remove_outputs(out_dir)
        for path in backup.iterdir():
            os.rename(path, out_dir / path.name)
        backup.rmdir()
    elif not resumed and not ds.completed_chunks(out_dir / "chunks"):
        _remove_outputs(out_dir)


def sample(
    demos_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    interval: int = 50,
    branches: int = 5,
    steps_per_branch: int = 10,
    theta_min: float = math.pi / 12,
    theta_max: float = math.pi / 4,
    kernel: str | Callable[[torch.Tensor], torch.Tensor] = "quadratic",
    workers: int = 1,
    seed: int = 0,
    image_size: int | None = None,
    overwrite: bool = False,
    progress: bool = True,
    task: str | None = None,
    points: Sequence[Sequence[float]] | None = None,
    action_groups: Sequence[Sequence[int]] | None = None,
    norm: str | tuple[float, float] = "preserve",
    backend: str = "processes",
    start_method: str = "auto",
) -> dict[str, Any]:
    """Run TVFS on every demo of ``demos_dir`` and write the pair dataset to ``out_dir`` (Sec. III-A).

    Args:
        demos_dir: a directory of demos (``demo_*/``, see :mod:`tvr_rl.demos.storage`), all of one task.
        out_dir: the dataset directory (layout in :mod:`tvr_rl.sampling.dataset`). An unfinished run
            there with the same options is resumed; a complete one needs ``overwrite=True``.
        interval: ``I``, demo steps between seeds.
        branches: ``N``, branches per seed.
        steps_per_branch: ``K``, steps per branch.
        theta_min, theta_max: range of the cone half-angle in radians, ``0 < theta_min <= theta_max <= pi``.
        kernel: the temporal variance kernel (:class:`TemporalVariance`); ``points`` for ``"piecewise"``.
        workers: envs stepped side by side, each in its own process; the data do not depend on it.
        seed: root of every branch's generator.
        image_size: re-render pixels and depth at this size (camera turned on); the demo's own
            transitions are then replayed, one restored step at a time. ``None``: as recorded.
        overwrite: replace a complete dataset in ``out_dir``.
        progress: show a tqdm bar (pairs, pairs/s, ETA).
        task: if given, the task the demos must be of.
        action_groups: dimension groups with their own cone (default: the task's, :func:`default_action_groups`).
        norm: ``"preserve"`` or a ``(lo, hi)`` range of norm scale factors (see :func:`cone_perturb`).
        backend: how ``workers > 1`` run: ``"processes"`` (default; this process and ``workers - 1``
            worker processes each own an env and take whole seeds from one queue, writing their rows)
            or ``"parallel_env"`` (a TorchRL ``ParallelEnv``, ``workers`` branches in lock-step). A
            callable ``kernel`` must then be picklable (a module-level function).
        start_method: how worker processes start: ``"auto"`` (fork on Linux for tasks in
            ``fork_safe`` in the registry, :class:`tvr_rl.envs.TaskInfo`, else spawn), ``"fork"``, ``"forkserver"`` or ``"spawn"``.
            The data do not depend on it.

    Returns:
        The summary also written to ``out_dir/summary.json``: ``pairs``, ``seeds``, ``demos``,
        ``seconds`` (this run), ``pairs_per_second``, ``resumed_chunks``, ``computed_chunks``, ``out``.

    Raises:
        ValueError: for bad options or demos (before any sampling starts).
        FileExistsError: ``out_dir`` holds a complete dataset and ``overwrite`` is false.
    """
    t0 = time.perf_counter()
    threads = torch.get_num_threads()
    try:
        # One intra-op thread: the tensors are small, the env steps dominate, and OpenMP threads
        # competing with the env workers for the same cores slow every copy down many times over.
        torch.set_num_threads(1)
        return _sample(**{k: v for k, v in locals().items() if k != "threads"})
    finally:
        torch.set_num_threads(threads)


def _sample(
    *,
    demos_dir,
    out_dir,
    interval,
    branches,
    steps_per_branch,
    theta_min,
    theta_max,
    kernel,
    workers,
    seed,
    image_size,
    overwrite,
    progress,
    task,
    points,
    action_groups,
    norm,
    backend,
    start_method,
    t0,
) -> dict[str, Any]:
    interval = _check_count("interval", interval, "--interval 50")
    branches = _check_count("branches", branches, "--branches 5")
    steps_per_branch = _check_count("steps_per_branch", steps_per_branch, "--steps 10")
    workers = _check_count("workers", workers, "--workers 2")
    check_theta_range(theta_min, theta_max)
    if backend not in ("processes", "parallel_env"):
        raise ValueError(f"backend must be 'processes' or 'parallel_env', got {backend!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if image_size is not None and (
        isinstance(image_size, bool) or not isinstance(image_size, int | np.integer)
        or not MIN_IMAGE_SIZE <= image_size <= MAX_IMAGE_SIZE
    ):
        raise ValueError(
            f"image_size must be in [{MIN_IMAGE_SIZE}, {MAX_IMAGE_SIZE}] pixels or None (as recorded), got "
            f"{image_size!r}; pass e.g. --image-size 128"
        )
    variance = TemporalVariance(kernel, theta_min, theta_max, points=points)
    task, demos = _load_demos(demos_dir, task, steps_per_branch, image_size)
    start_method = resolve_start_method(task, start_method)
    action_dim = int(demos[0].td.get("action").shape[-1])
    groups = (
        normalize_groups(action_groups, action_dim)
        if action_groups is not None
        else default_action_groups(task, action_dim)
    )
    cone_options(groups, norm, -1.0, 1.0, action_dim)  # checks norm before anything is written
    config = {
        "format_version": ds.PAIRS_FORMAT_VERSION,
        "task": task,
        "interval": interval,
        "branches": branches,
        "steps_per_branch": steps_per_branch,
        "variance": variance.config(),
        "seed": int(seed),
        "image_size": image_size,
        "action_groups": groups,
        "norm": norm if isinstance(norm, str) else [float(x) for x in norm],
        "demos": [
            {
                "demo_id": d.demo_id,
                "name": d.name,
                "length": d.length,
                "env_options": d.env_options,
                "fingerprint": _demo_fingerprint(d.td),
            }
            for d in demos
        ],
    }
    out_dir = Path(out_dir)
    resumed, backup = _prepare_out_dir(out_dir, config, overwrite)
    try:
        summary = _run(out_dir, config, resumed, demos, task, interval, branches, steps_per_branch, kernel,
                       theta_min, theta_max, points, groups, norm, seed, start_method, workers, backend, action_dim,
                       progress, t0)
    except BaseException:
        _undo(out_dir, backup, resumed)
        raise
    for stale in [backup, *out_dir.glob(".old-*")]:  # this run's, and any a killed --overwrite run left
        if stale is not None:
            shutil.rmtree(stale, ignore_errors=True)
    return summary


def _run(out_dir, config, resumed, demos, task, interval, branches, steps_per_branch, kernel, theta_min, theta_max,
         points, groups, norm, seed, start_method, workers, backend, action_dim, progress, t0) -> dict[str, Any]:
    """Plan the units, run those not yet marked, publish the dataset (the checks are done)."""
    chunks_dir = out_dir / "chunks"
    chunks_dir.mkdir(exist_ok=True)
    ds.clean_partial_chunks(chunks_dir)
    if resumed and (out_dir / "pairs").is_dir() and not (out_dir / ds.STORE_NAME).exists():
        os.rename(out_dir / "pairs", out_dir / ds.STORE_NAME)  # killed between publishing and meta.json
    done = ds.completed_chunks(chunks_dir) if resumed else set()

    # Canonical unit order: per demo, its own transitions, then its seeds; each owns a fixed row range.
    plan: list[_Unit] = []
    for d in demos:
        plan.append(_Unit(ds.chunk_name(d.demo_id, None), d, None, 0, d.length))
        plan.extend(
            _Unit(ds.chunk_name(d.demo_id, i), d, i, t, branches * steps_per_branch)
            for i, t in enumerate(seed_starts(d.length, interval, steps_per_branch))
        )
    offsets = itertools.accumulate((u.size for u in plan), initial=0)
    plan = [dataclasses.replace(u, offset=o) for u, o in zip(plan, offsets, strict=False)]
    total = sum(u.size for u in plan)
    store = ds.PairStore(out_dir, total)
    todo = [u for u in plan if u.name not in done]

    from tqdm.auto import tqdm

    bar = tqdm(
        total=total,
        initial=total - sum(u.size for u in todo),
        unit="pair",
        desc=f"TVFS {task}",
        disable=not progress,
        smoothing=0.1,
    )
    ctx = _UnitContext(
        task, (kernel, theta_min, theta_max, points), groups, norm, branches, steps_per_branch, int(seed), start_method
    )
    try:
        for unit in todo:  # the demos' own transitions need no env unless re-rendered
            if unit.seed_index is None and not unit.demo.replay:
                chunk = demo_pairs(unit.demo.td, unit.demo.demo_id, _demo_obs_keys(unit.demo.td))
                ds.write_chunk(store, unit.name, chunk, unit.offset)
                bar.update(chunk.shape[0])
        env_units = [u for u in todo if u.seed_index is not None or u.demo.replay]
        if workers == 1:
            _collect_in_process(env_units, ctx, store, bar, action_dim)
        elif backend == "processes":
            _collect_in_pool(env_units, ctx, store, bar, workers, action_dim)
        else:
            _collect_parallel_env(env_units, ctx, store, bar, workers, action_dim)
    finally:
        bar.close()

    units = [(u.name, u.offset, u.size) for u in plan]
    pairs, checksum = ds.finish_store(store, units)
    seeds = sum(1 for u in plan if u.seed_index is not None)
    counts = {
        "pairs": int(pairs.shape[0]),
        "demo_pairs": sum(d.length for d in demos),
        "branch_pairs": seeds * branches * steps_per_branch,
        "seeds": seeds,
        "branches": seeds * branches,
        "demos": len(demos),
    }
    if counts["pairs"] != total:
        raise RuntimeError(
            f"the dataset holds {counts['pairs']} pairs, expected {total}; {chunks_dir} is inconsistent"
        )
    meta = {
        "format_version": ds.PAIRS_FORMAT_VERSION,
        "config": config,
        "counts": counts,
        "keys": {
            "/".join(k) if isinstance(k, tuple) else k: [list(v.shape[1:]), str(v.dtype)]
            for k, v in pairs.items(True, True)
        },
        "units": [list(u) for u in units],
        "checksum": checksum,
        "versions": _versions(),
    }
    ds.write_json_atomic(out_dir / "meta.json", meta)
    shutil.rmtree(chunks_dir, ignore_errors=True)
    seconds = time.perf_counter() - t0
    summary = {
        "pairs": counts["pairs"],
        "seeds": seeds,
        "demos": len(demos),
        "seconds": round(seconds, 3),
        "pairs_per_second": round(counts["pairs"] / seconds, 2) if seconds > 0 else None,
        "resumed_chunks": len(plan) - len(todo),
        "computed_chunks": len(todo),
        "checksum": meta["checksum"],
        "out": str(out_dir),
    }
    ds.write_json_atomic(out_dir / "summary.json", summary)
    return summary
