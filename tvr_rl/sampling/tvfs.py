"""TVFS: branch short perturbed rollouts off recorded demos into a pair dataset (Sec. III-A, Fig. 2).

For a demo of length ``T`` (Sec. IV defaults: interval ``I = 50``, branches ``N = 5``, steps per
branch ``K = 10``, ``theta in [pi/12, pi/4]``):

1. the seed states ``Q_i`` are the demo states at ``t = 0, I, 2I, ...`` with ``t + K <= T``, so a demo has
   ``floor((T - K) / I) + 1`` of them (:func:`seed_state_steps`);
2. from each, ``N`` branches run ``K`` steps; the action at branch step ``k`` is the demo action
   ``a_demo[t + k]`` turned within the cone of half-angle ``theta(tau)``, ``tau = (t + k) / (T - 1)``
   (the task time of the demo step it stands in for), by :class:`~tvr_rl.sampling.TemporalVariantActions`
   on the task's env (:mod:`tvr_rl.sampling.branches`);
3. every transition ``(s, ("next", s'))`` is kept as a pair, together with the demo's own ``T``
   transitions: a demo yields exactly ``T + seeds * N * K`` pairs (:func:`num_pairs`).

Each branch draws from its own generator, seeded from the RNG ``seed`` and ``(demo_id, seed_index,
branch_index)``, so the dataset does not depend on the number of ``workers`` (processes side by side, or
Ray actors: :mod:`tvr_rl.sampling.collect`). Every seed state's branches own a fixed row range of the dataset and are
marked when written (:mod:`tvr_rl.sampling.dataset`), so a killed run resumes where it stopped.

This module checks the options and demos, plans the parts of the dataset and writes its metadata.

Examples:
    >>> from tvr_rl.sampling import sample  # doctest: +SKIP
    >>> summary = sample("demos/lap_joint", "data/lap_joint", workers=2)  # doctest: +SKIP
    >>> summary["pairs"]  # doctest: +SKIP
    700
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from tensordict import TensorDictBase

import tvr_rl.sampling.dataset as ds
from tvr_rl.envs import IMAGE_SIZE_RANGE, TASKS, recorded_render_options
from tvr_rl.io import holding_folder
from tvr_rl.sampling.branches import NEXT_EXTRA_KEYS, demo_pairs
from tvr_rl.sampling.collect import (
    DemoInfo,
    Part,
    SamplingOptions,
    check_backend,
    check_ray,
    resolve_start_method,
    sample_parts,
)
from tvr_rl.sampling.cone import cone_options, normalize_groups
from tvr_rl.sampling.variance import TemporalVariance, check_theta_range


# ----------------------------------------------------------------------------- schedule arithmetic
def seed_state_steps(length: int, interval: int, steps_per_branch: int) -> list[int]:
    """The demo steps ``t = 0, I, 2I, ...`` with ``t + K <= T`` of the seed states ``Q_i`` (Sec. III-A, step 1)."""
    return list(range(0, length - steps_per_branch + 1, interval))


def num_pairs(length: int, interval: int, branches: int, steps_per_branch: int) -> int:
    """Pairs one demo of ``length`` steps yields: ``T + seeds * N * K``."""
    return length + len(seed_state_steps(length, interval, steps_per_branch)) * branches * steps_per_branch


def default_action_groups(task: str, action_dim: int) -> list[list[int]]:
    """The action groups registered for ``task`` (:attr:`tvr_rl.envs.TaskInfo.action_groups`), or one group of
    every dimension for a task without any (or an unregistered one)."""
    groups = TASKS[task].action_groups if task in TASKS else None
    return normalize_groups(groups, action_dim)


# ----------------------------------------------------------------------------- checks
MIN_IMAGE_SIZE, MAX_IMAGE_SIZE = IMAGE_SIZE_RANGE
_PAPER = {"interval": 50, "branches": 5, "steps_per_branch": 10, "workers": 1}


def _check_count(name: str, value: Any, flag: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(
            f"{name} must be an integer >= 1, got {value!r}; pass e.g. {flag} (Sec. IV uses {_PAPER[name]})"
        )
    return int(value)


def _check_seed_and_image_size(seed: Any, image_size: Any) -> None:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if image_size is not None and (
        isinstance(image_size, bool)
        or not isinstance(image_size, int | np.integer)
        or not MIN_IMAGE_SIZE <= image_size <= MAX_IMAGE_SIZE
    ):
        raise ValueError(
            f"image_size must be in [{MIN_IMAGE_SIZE}, {MAX_IMAGE_SIZE}] pixels or None (as recorded), got "
            f"{image_size!r}; pass e.g. --image-size 128"
        )


# ----------------------------------------------------------------------------- demos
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


OUTPUTS = ("config.json", ds.MARKERS_NAME, ds.PARTIAL_NAME, "pairs", "meta.json", "summary.json")
"""What a sampling run writes into its ``out_dir`` (anything else there is left alone)."""


# ----------------------------------------------------------------------------- the output directory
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
    """After a failed run: give an overwritten dataset back, or drop a fresh run that wrote no part yet
    (so that a corrected rerun is not taken for a resume of it); a resumable run is kept."""
    if backup is not None:
        _remove_outputs(out_dir)
        for path in backup.iterdir():
            os.rename(path, out_dir / path.name)
        backup.rmdir()
    elif not resumed and not ds.written_parts(out_dir / ds.MARKERS_NAME):
        _remove_outputs(out_dir)


# ----------------------------------------------------------------------------- the entry point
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
    start_method: str = "auto",
    backend: str = "process",
    address: str | None = None,
) -> dict[str, Any]:
    """Run TVFS on every demo of ``demos_dir`` and write the pair dataset to ``out_dir`` (Sec. III-A).

    Args:
        demos_dir: a directory of demos (``demo_*/``, see :mod:`tvr_rl.demos.storage`), all of one task.
        out_dir: the dataset directory (layout in :mod:`tvr_rl.sampling.dataset`). An unfinished run
            there with the same options is resumed; a complete one needs ``overwrite=True``.
        interval: ``I``, demo steps between seed states.
        branches: ``N``, branches per seed state.
        steps_per_branch: ``K``, steps per branch.
        theta_min, theta_max: range of the cone half-angle in radians, ``0 < theta_min <= theta_max <= pi``.
        kernel: the temporal variance kernel (:class:`TemporalVariance`); ``points`` for ``"piecewise"``.
            With ``workers > 1`` and ``start_method="spawn"`` a callable must be picklable (a module-level function).
        workers: envs stepped side by side, each taking the next seed state from one queue: this process and
            ``workers - 1`` worker processes (``backend="process"``), or ``workers`` Ray actors
            (``backend="ray"``). The data do not depend on it.
        seed: the RNG seed, root of every branch's generator (not a seed state).
        image_size: re-render pixels and depth at this size (camera turned on); the demo's own
            transitions are then replayed, one restored step at a time. ``None``: as recorded.
        overwrite: replace a complete dataset in ``out_dir``.
        progress: show a tqdm bar (pairs, pairs/s, ETA).
        task: if given, the task the demos must be of.
        action_groups: dimension groups with their own cone (default: the task's, :func:`default_action_groups`).
        norm: ``"preserve"`` or a ``(lo, hi)`` range of norm scale factors (see :func:`cone_perturb`).
        start_method: how worker processes start: ``"auto"`` (fork on Linux for tasks in
            ``fork_safe`` in the registry, :class:`tvr_rl.envs.TaskInfo`, else spawn), ``"fork"``, ``"forkserver"`` or ``"spawn"``.
            The data do not depend on it.
        backend: where the envs run: ``"process"`` (this machine's processes) or ``"ray"`` (Ray actors of one
            CPU each, anywhere on a Ray cluster; ``out_dir`` and the demos must then be at the same path on
            every machine; needs the ``[ray]`` extra). The data do not depend on it, and a run killed on one
            backend resumes on the other.
        address: ``backend="ray"`` only: the Ray cluster to join (``host:port``), unless this process is
            connected to one already (then that one is used). ``None``: ``RAY_ADDRESS``, else the cluster
            ``ray start`` began on this machine, else a new local instance (stopped at the end).

    Returns:
        The summary also written to ``out_dir/summary.json``: ``pairs``, ``seeds``, ``demos``,
        ``seconds`` (this run), ``pairs_per_second``, ``resumed_chunks`` and ``computed_chunks`` (parts
        found written and parts computed), ``checksum``, ``out``.

    Raises:
        ValueError: for bad options or demos (before any sampling starts); FileNotFoundError: no ``demos_dir``.
        MissingExtraError: ``backend="ray"`` without Ray installed (before anything is written).
        ConnectionError: ``backend="ray"`` and nothing listening at ``address`` (before anything is written),
            or a Ray cluster that refuses this process (an ``--overwrite``'s dataset is given back; parts this
            process sampled while Ray started stay, and a rerun resumes them).
        FileExistsError: ``out_dir`` holds a complete dataset and ``overwrite`` is false.
    """
    t0 = time.perf_counter()
    with _one_intra_op_thread():
        counts = _check_counts(interval, branches, steps_per_branch, workers)
        variance_args = {"kernel": kernel, "theta_min": theta_min, "theta_max": theta_max, "points": points}
        variance = _check_options(variance_args, seed, image_size, backend, address, start_method)
        task, demos = _load_demos(demos_dir, task, counts.steps_per_branch, image_size)
        groups = _action_groups(task, demos, action_groups, norm)
        options = _sampling_options(task, groups, norm, variance_args, counts, seed, start_method, backend, address)
        config = _run_config(options, variance, image_size, demos)
        return _write_dataset(out_dir, options, config, demos, overwrite, progress, t0)


@contextmanager
def _one_intra_op_thread() -> Iterator[None]:
    """Run the block with one torch intra-op thread, then give torch back its thread count."""
    threads = torch.get_num_threads()
    # One intra-op thread: the tensors are small, the env steps dominate, and OpenMP threads
    # competing with the env workers for the same cores slow every copy down many times over.
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


class _Counts(NamedTuple):
    """The checked counts of a run (:func:`_check_counts`)."""

    interval: int
    branches: int
    steps_per_branch: int
    workers: int


def _check_counts(interval: Any, branches: Any, steps_per_branch: Any, workers: Any) -> _Counts:
    """``interval``, ``branches``, ``steps_per_branch`` and ``workers`` checked (integers >= 1), in this order."""
    return _Counts(
        _check_count("interval", interval, "--interval 50"),
        _check_count("branches", branches, "--branches 5"),
        _check_count("steps_per_branch", steps_per_branch, "--steps 10"),
        _check_count("workers", workers, "--workers 2"),
    )


def _check_options(
    variance_args: dict[str, Any],
    seed: Any,
    image_size: Any,
    backend: str,
    address: str | None,
    start_method: str,
) -> TemporalVariance:
    """Check the options that need no demos (the counts are checked first), in the order their errors are
    reported: backend, cone angles, seed and image size; then build the :class:`TemporalVariance` of
    ``variance_args`` (``kernel``, ``theta_min``, ``theta_max``, ``points``), which checks the kernel."""
    check_backend(backend, address, start_method)
    check_theta_range(variance_args["theta_min"], variance_args["theta_max"])
    _check_seed_and_image_size(seed, image_size)
    return TemporalVariance(**variance_args)


def _action_groups(
    task: str, demos: list[DemoInfo], action_groups: Sequence[Sequence[int]] | None, norm: str | tuple[float, float]
) -> list[list[int]]:
    """The action dimension groups with their own cone: ``action_groups``, else the task's
    (:func:`default_action_groups`), over the demos' action size; ``norm`` is checked against them."""
    action_dim = int(demos[0].td.get("action").shape[-1])
    if action_groups is None:
        groups = default_action_groups(task, action_dim)
    else:
        groups = normalize_groups(action_groups, action_dim)
    cone_options(groups, norm, -1.0, 1.0, action_dim)  # checks norm before anything is written
    return groups


def _sampling_options(
    task: str,
    groups: list[list[int]],
    norm: str | tuple[float, float],
    variance_args: dict[str, Any],
    counts: _Counts,
    seed: int,
    start_method: str,
    backend: str,
    address: str | None,
) -> SamplingOptions:
    """What every part of the run shares, with the start method resolved for ``task``."""
    return SamplingOptions(
        task=task,
        variance=variance_args,
        groups=groups,
        norm=norm,
        interval=counts.interval,
        branches=counts.branches,
        steps_per_branch=counts.steps_per_branch,
        rng_seed=int(seed),
        workers=counts.workers,
        start_method=resolve_start_method(task, start_method),
        backend=backend,
        address=address,
    )


def _write_dataset(
    out_dir: str | os.PathLike,
    options: SamplingOptions,
    config: dict[str, Any],
    demos: list[DemoInfo],
    overwrite: bool,
    progress: bool,
    t0: float,
) -> dict[str, Any]:
    """Sample the run into ``out_dir`` (made ready by :func:`_prepare_out_dir`) and return its summary; a failed run
    is undone (:func:`_undo`), a finished one removes the datasets that overwrites moved aside."""
    if options.backend == "ray":
        check_ray(options.address)  # the last checks: nothing is written if they fail
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"{out_dir} is a file; pass a folder (or a new path) for the dataset")
    out_dir.mkdir(parents=True, exist_ok=True)
    with holding_folder(out_dir, "or pass another --out"):  # one launch per folder: two would write the same parts
        resumed, backup = _prepare_out_dir(out_dir, config, overwrite)
        try:
            summary = _run(out_dir, options, config, demos, resumed, progress, t0)
        except BaseException:
            _undo(out_dir, backup, resumed)
            raise
        for stale in [backup, *out_dir.glob(".old-*")]:  # this run's, and any a killed --overwrite run left
            if stale is not None:
                shutil.rmtree(stale, ignore_errors=True)
    return summary


def _run_config(
    options: SamplingOptions, variance: TemporalVariance, image_size: int | None, demos: list[DemoInfo]
) -> dict[str, Any]:
    """The run's resolved options and demos, as ``config.json`` records them (a resume must match them)."""
    norm = options.norm
    return {
        "format_version": ds.PAIRS_FORMAT_VERSION,
        "task": options.task,
        "interval": options.interval,
        "branches": options.branches,
        "steps_per_branch": options.steps_per_branch,
        "variance": variance.config(),
        "seed": options.rng_seed,
        "image_size": image_size,
        "action_groups": options.groups,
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


def _run(
    out_dir: Path,
    options: SamplingOptions,
    config: dict[str, Any],
    demos: list[DemoInfo],
    resumed: bool,
    progress: bool,
    t0: float,
) -> dict[str, Any]:
    """Plan the parts, compute those not yet written, publish the dataset (the checks are done)."""
    plan = _plan_parts(demos, options)
    writer = ds.PairWriter(out_dir, sum(p.rows for p in plan))
    written = _written_before(writer, resumed)
    todo = [p for p in plan if p.name not in written]

    from tqdm.auto import tqdm

    bar = tqdm(
        total=writer.total,
        initial=writer.total - sum(p.rows for p in todo),
        unit="pair",
        desc=f"TVFS {options.task}",
        disable=not progress,
        smoothing=0.1,
    )
    try:
        as_recorded = [p for p in todo if p.seed_index is None and not p.demo.replay]
        for part in as_recorded:  # the demos' own transitions need no env unless re-rendered
            pairs = demo_pairs(part.demo.td, part.demo.demo_id, _demo_obs_keys(part.demo.td))
            ds.write_part(writer, part.name, pairs, part.offset)
            bar.update(pairs.shape[0])
        on_env = [p for p in todo if p.seed_index is not None or p.demo.replay]
        sample_parts(on_env, options, writer, bar, int(demos[0].td.get("action").shape[-1]))
    finally:
        bar.close()
    return _publish(out_dir, writer, plan, len(todo), options, config, demos, t0)


def _plan_parts(demos: list[DemoInfo], options: SamplingOptions) -> list[Part]:
    """The parts in dataset order, each with its row range: per demo, its own transitions, then its seed states."""
    plan: list[Part] = []
    for d in demos:
        plan.append(Part(ds.part_name(d.demo_id, None), d, None, 0, d.length))
        rows = options.branches * options.steps_per_branch
        steps = seed_state_steps(d.length, options.interval, options.steps_per_branch)
        plan.extend(Part(ds.part_name(d.demo_id, i), d, i, t, rows) for i, t in enumerate(steps))
    offsets = itertools.accumulate((p.rows for p in plan), initial=0)
    return [Part(p.name, p.demo, p.seed_index, p.step, p.rows, o) for p, o in zip(plan, offsets, strict=False)]


def _written_before(writer: ds.PairWriter, resumed: bool) -> set[str]:
    """The parts an earlier, killed run of the same options wrote (none for a fresh run)."""
    writer.markers_dir.mkdir(exist_ok=True)
    ds.remove_temporaries(writer.markers_dir)
    out_dir = writer.out_dir
    if resumed and (out_dir / "pairs").is_dir() and not writer.path.exists():
        os.rename(out_dir / "pairs", writer.path)  # killed between publishing and meta.json
    return ds.written_parts(writer.markers_dir) if resumed else set()


def _publish(
    out_dir: Path,
    writer: ds.PairWriter,
    plan: list[Part],
    computed: int,
    options: SamplingOptions,
    config: dict[str, Any],
    demos: list[DemoInfo],
    t0: float,
) -> dict[str, Any]:
    """Publish ``pairs/`` once every part is written; write ``meta.json`` and ``summary.json``."""
    parts = [(p.name, p.offset, p.rows) for p in plan]
    pairs, checksum = ds.publish(writer, parts)
    seeds = sum(1 for p in plan if p.seed_index is not None)
    branch_rows = options.branches * options.steps_per_branch
    counts = {
        "pairs": int(pairs.shape[0]),
        "demo_pairs": sum(d.length for d in demos),
        "branch_pairs": seeds * branch_rows,
        "seeds": seeds,
        "branches": seeds * options.branches,
        "demos": len(demos),
    }
    if counts["pairs"] != writer.total:
        raise RuntimeError(
            f"the dataset holds {counts['pairs']} pairs, expected {writer.total}; {writer.markers_dir} is inconsistent"
        )
    meta = {
        "format_version": ds.PAIRS_FORMAT_VERSION,
        "config": config,
        "counts": counts,
        "keys": {
            "/".join(k) if isinstance(k, tuple) else k: [list(v.shape[1:]), str(v.dtype)]
            for k, v in pairs.items(True, True)
        },
        "units": [list(p) for p in parts],  # the parts, under their on-disk name
        "checksum": checksum,
        "versions": _versions(),
    }
    ds.write_json_atomic(out_dir / "meta.json", meta)
    shutil.rmtree(writer.markers_dir, ignore_errors=True)
    seconds = time.perf_counter() - t0
    summary = {
        "pairs": counts["pairs"],
        "seeds": seeds,
        "demos": len(demos),
        "seconds": round(seconds, 3),
        "pairs_per_second": round(counts["pairs"] / seconds, 2) if seconds > 0 else None,
        "resumed_chunks": len(plan) - computed,  # parts, under their on-disk name (chunks/)
        "computed_chunks": computed,
        "checksum": meta["checksum"],
        "out": str(out_dir),
    }
    ds.write_json_atomic(out_dir / "summary.json", summary)
    return summary
