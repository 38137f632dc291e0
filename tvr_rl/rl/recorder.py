"""What a SAC run records as its loop goes: evaluations, the rows of ``metrics/train.csv`` and ``metrics/eval.csv``,
checkpoints, and ``metrics/timing.json`` with a closing line at the end.

The recipe keeps the loop; :class:`RunRecorder` keeps the counters (:class:`~tvr_rl.rl.resume.LoopCounters`), the
phase timers and the progress bar in step with what it writes::

    recorder = RunRecorder(run_dir, logger, counters, timers, progress, epoch_frames=1000)
    recorder.evaluate(eval_env, actor, seeds=seeds, max_steps=200, relabel=None)  # a row of eval.csv
    recorder.log_train(window)                                                    # a row of train.csv
    recorder.checkpoint(modules=..., optimizers=..., replay_buffer=..., keep=2)   # checkpoints/frames_<N>/
    recorder.finish()                                                             # metrics/timing.json, "done: ..."
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.data import ReplayBuffer
from torchrl.envs import EnvBase, ExplorationType

from tvr_rl.logging import MetricLogger
from tvr_rl.rl.checkpoint import save_training_state
from tvr_rl.rl.evaluation import evaluate
from tvr_rl.rl.resume import LoopCounters
from tvr_rl.rl.statistics import LoopProgress, PhaseTimers, TrainingWindow


class RunRecorder:
    """The files of a run directory as the loop writes them, with the counters, timers and bar that go with them.

    Args:
        run_dir: the run directory (:func:`tvr_rl.logging.run_directory`).
        logger: writes ``metrics/train.csv`` and ``metrics/eval.csv`` (and their wandb / TensorBoard mirror).
        counters: the loop's counters; :meth:`log_train`, :meth:`evaluate` and :meth:`checkpoint` set their
            ``last_*`` fields, :meth:`checkpoint` saves them whole.
        timers: the loop's phase timers; :meth:`evaluate` and :meth:`checkpoint` time themselves as ``eval`` and
            ``checkpoint``.
        progress: the loop's progress bar; shows each evaluation's success rate.
        epoch_frames: env steps in an epoch (the ``epoch`` column).
    """

    def __init__(
        self,
        run_dir: str | Path,
        logger: MetricLogger,
        counters: LoopCounters,
        timers: PhaseTimers,
        progress: LoopProgress,
        *,
        epoch_frames: int,
    ) -> None:
        self.run_dir = Path(run_dir)
        self.logger, self.counters, self.timers, self.progress = logger, counters, timers, progress
        self.epoch_frames = epoch_frames

    def log_train(self, window: TrainingWindow) -> None:
        """A row of ``train.csv``: the counters, the window's statistics, the loop's time and its phases; then a new
        window."""
        counters, timers = self.counters, self.timers
        row = {**counters.row(self.epoch_frames), **window.row(), "time_s": timers.elapsed(), **timers.columns()}
        self.logger.log("train", row)
        counters.last_log = counters.env_steps
        window.reset()

    def evaluate(
        self,
        env: EnvBase,
        actor: TensorDictModuleBase,
        *,
        seeds: Sequence[int],
        max_steps: int,
        relabel: Callable | None = None,
        stochastic_seed: int | None = None,
        score_return: bool = True,
    ) -> dict[str, float]:
        """:func:`tvr_rl.rl.evaluate` of ``actor`` (in eval mode meanwhile) in ``env``, timed as ``eval``; a row of
        ``eval.csv`` and a line above the bar. Returns the metrics.

        With ``stochastic_seed`` (the run's seed), the same episodes again with the stochastic policy, its samples
        drawn from a torch RNG seeded by ``(stochastic_seed, env_steps)`` inside :func:`torch.random.fork_rng`, so the
        training's own random stream is untouched: the ``<metric>_stochastic`` columns. ``score_return=False``:
        ``return`` is NaN (:func:`tvr_rl.rl.evaluate`)."""
        with self.timers.time("eval"):
            actor.eval()
            metrics = evaluate(env, actor, seeds=seeds, max_steps=max_steps, relabel=relabel, score_return=score_return)
            if stochastic_seed is not None:
                draw = np.random.SeedSequence([int(stochastic_seed), self.counters.env_steps]).generate_state(1)[0]
                with torch.random.fork_rng(devices=[]):
                    torch.manual_seed(int(draw))
                    sampled = evaluate(
                        env,
                        actor,
                        seeds=seeds,
                        max_steps=max_steps,
                        relabel=relabel,
                        exploration=ExplorationType.RANDOM,
                        score_return=score_return,
                    )
                metrics.update({f"{key}_stochastic": value for key, value in sampled.items()})
            actor.train()
        self.logger.log("eval", {**self.counters.row(self.epoch_frames), **metrics, "time_s": self.timers.elapsed()})
        self.counters.last_eval = self.counters.env_steps
        self.progress.evaluated(self.counters.env_steps, metrics)
        return metrics

    def checkpoint(
        self,
        *,
        modules: dict[str, torch.nn.Module],
        optimizers: dict[str, torch.optim.Optimizer],
        replay_buffer: ReplayBuffer | None,
        keep: int,
    ) -> Path:
        """:func:`tvr_rl.rl.save_training_state` into ``run_dir/checkpoints`` with the counters (the loop's time so
        far included), timed as ``checkpoint``. Returns the checkpoint's folder."""
        with self.timers.time("checkpoint"):
            self.counters.elapsed_s = self.timers.elapsed()
            self.counters.last_checkpoint = self.counters.env_steps
            return save_training_state(
                self.run_dir / "checkpoints",
                counters=asdict(self.counters),
                modules=modules,
                optimizers=optimizers,
                replay_buffer=replay_buffer,
                keep=keep,
            )

    def nothing_to_do(self, total_frames: int) -> None:
        """Close the bar and the logger of a run that already reached ``total_frames``, saying so."""
        self.progress.close()
        print(f"{self.run_dir} already reached collector.total_frames={total_frames}; nothing to do")
        self.logger.close()

    def finish(self, extra: dict[str, float] | None = None) -> None:
        """Close the bar and the logger, write ``metrics/timing.json`` (env steps, updates, the loop's time over all
        launches, each phase's in this launch, and ``extra``, e.g. ``reward_compile_s``) and print the closing
        ``done:`` line."""
        self.progress.close()
        self.logger.close()
        counters, elapsed = self.counters, self.timers.elapsed()
        timing = {"env_steps": counters.env_steps, "updates": counters.updates, "loop_s": elapsed}
        (self.run_dir / "metrics" / "timing.json").write_text(
            json.dumps({**timing, **self.timers.columns("{}_s"), **(extra or {})}, indent=2)
        )
        print(f"done: {self.run_dir} ({counters.env_steps} env steps, {counters.updates} updates, {elapsed:.1f} s)")
