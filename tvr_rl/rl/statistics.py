"""The SAC loop's bookkeeping: training statistics between two rows of ``train.csv``, wall-time per phase.

Examples:
    >>> window = TrainingWindow()
    >>> window.row()["reward_mean"] is None  # nothing collected yet
    True
    >>> timers = PhaseTimers("collect", "train")
    >>> with timers.time("train"):
    ...     pass
    >>> sorted(timers.columns())
    ['time_collect_s', 'time_train_s']
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
from tensordict import TensorDictBase

from tvr_rl.logging import progress_bar
from tvr_rl.rewards.transforms import ENV_REWARD_KEY

UPDATE_KEYS = ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")
"""The terms of :func:`tvr_rl.rl.sac_update`'s output that ``train.csv`` averages over a window's updates."""

WINDOW_COLUMNS = (*UPDATE_KEYS, "reward_mean", "env_reward_mean", "success_frac", "episode_return", "fps",
                  "updates_per_s")  # fmt: skip
"""The columns :meth:`TrainingWindow.row` fills."""


class TrainingWindow:
    """Accumulators of the training statistics between two rows of ``train.csv``.

    Call :meth:`add_update` after each gradient update and :meth:`add_batch` after each collected batch, then
    :meth:`row` for the row's statistics and :meth:`reset` to start the next window. The training reward's scale
    differs between rewards: these are diagnostics of one run; runs compare on ``eval.csv``.
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Start a new window now (its ``fps`` and ``updates_per_s`` count from here)."""
        self.t = time.perf_counter()
        self.frames = 0
        self.updates = 0
        self.losses: dict[str, float] = {}
        self.reward = 0.0
        self.env_reward = 0.0
        self.success = 0.0
        self.returns: list[float] = []

    def add_update(self, out: TensorDictBase | dict) -> None:
        """Add one update's detached loss terms (:data:`UPDATE_KEYS` of :func:`tvr_rl.rl.sac_update`)."""
        for key in UPDATE_KEYS:
            self.losses[key] = self.losses.get(key, 0.0) + out[key].item()
        self.updates += 1

    def add_batch(self, data: TensorDictBase) -> int:
        """Add a collected batch ``[N]`` (flat); returns how many episodes ended in it.

        Reads ``("next", key)`` for ``done``, ``episode_reward`` (the return of each episode that ended),
        ``reward`` (the training reward), ``env_reward`` (the env's own) and ``success``.
        """
        nxt = data["next"]
        done = nxt["done"].squeeze(-1)
        self.returns += nxt["episode_reward"][done].squeeze(-1).tolist()
        self.frames += data.numel()
        self.reward += nxt["reward"].sum().item()
        self.env_reward += nxt[ENV_REWARD_KEY].sum().item()
        self.success += nxt["success"].float().sum().item()
        return int(done.sum())

    def row(self) -> dict[str, float | None]:
        """Means over the window: each loss term per update (absent before the first update), rewards and success per
        env step, the return of the episodes that ended (None if none did), env steps and updates per second."""
        dt = time.perf_counter() - self.t
        per_step = (lambda total: total / self.frames) if self.frames else (lambda total: None)
        n = max(self.updates, 1)
        return {
            **{key: value / n for key, value in self.losses.items()},
            "reward_mean": per_step(self.reward),
            "env_reward_mean": per_step(self.env_reward),
            "success_frac": per_step(self.success),
            "episode_return": float(np.mean(self.returns)) if self.returns else None,
            "fps": self.frames / dt,
            "updates_per_s": self.updates / dt,
        }

    def fps(self) -> float:
        """Env steps per second since the window started (collection and updates together)."""
        return self.frames / max(time.perf_counter() - self.t, 1e-9)


class PhaseTimers:
    """Wall time summed per phase of the loop (``collect``, ``train``, ``eval``, ``checkpoint``), and in all.

    ``elapsed_s``: the loop's time before this launch (a resumed run's), which :meth:`elapsed` adds to.
    """

    def __init__(self, *phases: str, elapsed_s: float = 0.0) -> None:
        self.totals = dict.fromkeys(phases, 0.0)
        self._started: dict[str, float] = {}
        self._loop_start = time.perf_counter() - elapsed_s

    def elapsed(self) -> float:
        """Seconds of the loop, over all launches."""
        return time.perf_counter() - self._loop_start

    def start(self, phase: str) -> None:
        """Start timing ``phase`` (for a phase that spans a loop's iterator, where ``with`` cannot reach)."""
        self._started[phase] = time.perf_counter()

    def stop(self, phase: str) -> None:
        """Add the time since :meth:`start` of ``phase`` to its total."""
        self.totals[phase] += time.perf_counter() - self._started.pop(phase)

    @contextmanager
    def time(self, phase: str) -> Iterator[None]:
        """Time the ``with`` block as ``phase``."""
        self.start(phase)
        try:
            yield
        finally:
            self.stop(phase)

    def columns(self, template: str = "time_{}_s") -> dict[str, float]:
        """The totals named by ``template``: ``time_collect_s`` ... for ``train.csv``, ``collect_s`` ... for
        ``timing.json``."""
        return {template.format(phase): total for phase, total in self.totals.items()}


class LoopProgress:
    """The SAC loop's progress bar on stderr: env steps of ``total``, fps, the last evaluation's success rate, ETA.

    ``enabled``: True, False or ``"auto"`` (on a terminal only; :func:`tvr_rl.logging.progress_bar`). The
    evaluation lines go to stdout above the bar, whether it is shown or not.
    """

    def __init__(self, total: int, *, initial: int = 0, enabled: bool | str = "auto") -> None:
        self.bar = progress_bar(total, initial=initial, enabled=enabled, desc="sac", unit="frame")
        self.shown: dict[str, str] = {}

    def collected(self, frames: int, fps: float) -> None:
        """A batch of ``frames`` env steps was collected (and trained on) at ``fps`` env steps per second."""
        self.shown["fps"] = f"{fps:.0f}"
        self.bar.set_postfix(self.shown, refresh=False)
        self.bar.update(frames)

    def evaluated(self, env_steps: int, metrics: dict[str, float]) -> None:
        """Show an evaluation's success rate on the bar and print its line (``[eval] env_steps=... ...``)."""
        self.shown["success"] = f"{metrics['success_rate']:.2f}"
        self.bar.set_postfix(self.shown, refresh=False)
        self.bar.write(
            f"[eval] env_steps={env_steps} success_rate={metrics['success_rate']:.2f} "
            f"progress_gt_final={metrics['progress_gt_final']:.3f}",
            file=sys.stdout,
        )

    def close(self) -> None:
        self.bar.close()
