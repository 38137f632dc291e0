"""Starting or resuming a SAC run directory: the config check, the counters, the checkpoint to continue from.

A run directory (:func:`tvr_rl.logging.run_directory`) holds the resolved ``config.yaml`` of its last launch.
Rerunning the same command continues the run from its latest checkpoint; a rerun whose config differs from it in
a key that changes what the run computes is refused, naming the keys. The recipe calls, in order::

    start = open_run(run_dir, config, resume=True, resumable=RESUMABLE_CHANGES, total_frames=100_000)
    ...  # build env, agent, optimizers, replay buffer, logger
    counters = restore_run(start.checkpoint, logger, modules=..., optimizers=..., replay_buffer=...)
    seed = training_env_seed(seed, counters.env_steps, eval_seed_offset) if start.checkpoint else seed
    ...  # the loop; each checkpoint saves dataclasses.asdict(counters)

Examples:
    >>> config_changes({"optim": {"lr": 1e-3, "tau": 0.005}}, {"optim": {"lr": 3e-4, "tau": 0.005}})
    ['optim.lr']
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf
from torchrl.data import ReplayBuffer

from tvr_rl.io import lock_folder
from tvr_rl.logging import MetricLogger, write_meta
from tvr_rl.rl.checkpoint import latest_checkpoint, load_training_state


@dataclass
class LoopCounters:
    """The SAC loop's counters, as a fresh run starts them; a checkpoint saves them whole (``asdict``) and a resumed
    run continues from them."""

    env_steps: int = 0  # env steps collected
    updates: int = 0  # gradient updates done
    episodes: int = 0  # training episodes finished
    last_eval: int = -1  # env_steps of the last evaluation (-1: none yet)
    last_log: int = 0  # env_steps of the last row of train.csv
    last_checkpoint: int = 0  # env_steps of the last checkpoint
    utd_debt: float = 0.0  # the fraction of an update owed to the update-to-data ratio, carried to the next batch
    elapsed_s: float = 0.0  # wall time of the loop over all launches, at the last checkpoint

    def updates_due(self, frames: int, utd_ratio: float) -> int:
        """The updates ``frames`` new env steps pay for at ``utd_ratio`` (whole ones; the fraction carries over)."""
        self.utd_debt += frames * utd_ratio
        n_updates = int(self.utd_debt)
        self.utd_debt -= n_updates
        return n_updates

    def due(self, last: int, every: int) -> bool:
        """Whether ``env_steps`` crossed a multiple of ``every`` since ``last`` (e.g. ``last_eval``)."""
        return self.env_steps // every > last // every

    def row(self, epoch_frames: int) -> dict[str, int | float]:
        """The columns that place a row of ``train.csv`` / ``eval.csv`` in the run (``epoch``: env steps in
        ``epoch_frames``)."""
        return {
            "env_steps": self.env_steps,
            "epoch": self.env_steps / epoch_frames,
            "updates": self.updates,
            "episodes": self.episodes,
        }


@dataclass
class RunStart:
    """What :func:`open_run` found in a run directory."""

    checkpoint: Path | None  # the checkpoint to continue from; None: the run starts at env step 0
    complete: bool = False  # the run already reached total_frames and its checkpoints are gone: nothing to do
    reached: int = 0  # with ``complete``: the env steps its metrics/timing.json records


def config_changes(old: dict, new: dict, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two resolved configs.

    A key absent from ``old`` whose new value is ``None`` is not a change: a key added to the config since the run
    started, at its neutral default.
    """
    out = []
    for key in sorted(set(old) | set(new)):
        name = f"{prefix}{key}"
        a, b = old.get(key), new.get(key)
        if key not in old and b is None:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_changes(a, b, f"{name}.")
        elif a != b:
            out.append(name)
    return out


def lock_run(run_dir: Path) -> None:
    """Hold an exclusive lock on ``run_dir`` for the rest of this process, or refuse naming who holds it
    (:func:`tvr_rl.io.lock_folder`): two sweeps over the same seeds would interleave one run's rows."""
    lock_folder(run_dir, "or give this launch another seed= or logger.experiment=")


def open_run(
    run_dir: str | os.PathLike,
    config: dict[str, Any],
    *,
    resume: bool,
    resumable: Iterable[str],
    total_frames: int,
    upgrade: Callable[[dict], dict] | None = None,
) -> RunStart:
    """Check that ``run_dir`` may (re)start with ``config``, then write ``run_dir/config.yaml`` and add this launch to
    ``run_dir/meta.json`` (:func:`tvr_rl.logging.write_meta`, with ``resumed_from``: the checkpoint relative to
    ``run_dir``, or None).

    Args:
        run_dir: the run directory (created).
        config: the resolved config of this launch (plain dicts, as ``OmegaConf.to_container(cfg, resolve=True)``).
        resume: whether an existing run may be continued.
        resumable: dotted keys (or top-level sections) whose change between launches is harmless, e.g.
            ``collector.total_frames`` (extending a run) or ``logger``.
        total_frames: the env steps this launch runs to.
        upgrade: reads a recorded config of an older layout in today's (e.g.
            :func:`tvr_rl.rl.config.upgrade_config`) before comparing.

    Returns:
        :class:`RunStart`: the latest readable checkpoint (or None); ``complete`` when the run already reached
        ``total_frames`` and has no checkpoint left (a fresh clone of committed run metrics): nothing is written then,
        and a line says so.

    Raises:
        RuntimeError: another process has ``run_dir`` open (:func:`lock_run`; this one then holds it until it ends).
        FileExistsError: ``run_dir`` holds a run and ``resume`` is false.
        ValueError: ``run_dir`` was started with other values of keys outside ``resumable``.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    lock_run(run_dir)
    resumable = set(resumable)
    checkpoint = latest_checkpoint(run_dir / "checkpoints")
    if (run_dir / "config.yaml").is_file():
        if not resume:
            raise FileExistsError(
                f"{run_dir} already holds a run; pass checkpoint.resume=true to continue it, or another logger.experiment="
            )
        old = OmegaConf.to_container(OmegaConf.load(run_dir / "config.yaml"))
        old = upgrade(old) if upgrade is not None else old
        changed = [k for k in config_changes(old, config) if k not in resumable and k.split(".")[0] not in resumable]
        if changed:
            raise ValueError(
                f"{run_dir} was started with other values of {changed}; rerun with the same values or another logger.experiment="
            )
        finished = run_dir / "metrics" / "timing.json"
        if checkpoint is None and finished.is_file():
            reached = int(json.loads(finished.read_text()).get("env_steps", 0))
            if reached >= total_frames:
                print(f"complete: {run_dir} already reached {reached} env steps (metrics/timing.json); nothing to do")
                return RunStart(None, complete=True, reached=reached)
    OmegaConf.save(config, run_dir / "config.yaml")
    # relative to the run: the same record wherever the run directory lies (a worktree, a symlinked runs_dir, a clone)
    resumed_from = os.path.relpath(checkpoint, run_dir) if checkpoint else None
    write_meta(run_dir, extra={"resumed_from": resumed_from})
    return RunStart(checkpoint)


def restore_run(
    checkpoint: Path | None,
    logger: MetricLogger,
    *,
    modules: dict[str, torch.nn.Module],
    optimizers: dict[str, torch.optim.Optimizer],
    replay_buffer: ReplayBuffer | None,
) -> LoopCounters:
    """The counters to start the loop from.

    With a ``checkpoint``, everything it holds is loaded (:func:`~tvr_rl.rl.checkpoint.load_training_state`:
    networks, optimizers, the replay buffer unless None, RNG states), the logger's rows newer than it (written by a
    run killed after it) are dropped, and a line says so. Without, the counters start at zero and every row is
    dropped (a run killed before its first checkpoint starts over).
    """
    if checkpoint is None:
        logger.truncate(-1)
        return LoopCounters()
    payload = load_training_state(checkpoint, modules=modules, optimizers=optimizers, replay_buffer=replay_buffer)
    counters = LoopCounters(**payload["counters"])
    dropped = logger.truncate(counters.env_steps)
    print(
        f"resuming {logger.run_dir} at env step {counters.env_steps} ({Path(payload['path']).name}); "
        f"dropped rows newer than it: {dropped}"
    )
    return counters


def training_env_seed(seed: int, env_steps: int, eval_seed_offset: int) -> int:
    """The training env's reset seed after a resume at ``env_steps``: fresh episodes, from a seed of
    ``(seed, env_steps)`` above every eval seed (``eval_seed_offset + 2**20`` and up), so no eval episode repeats."""
    return eval_seed_offset + 2**20 + int(np.random.SeedSequence([seed, env_steps]).generate_state(1)[0] % 2**30)
