"""SAC on TorchRL for the reward comparison: factories with explicit arguments (only recipes read configs).

The vocabulary follows TorchRL's sota SAC: :func:`make_environment`, :func:`make_collector`,
:func:`make_replay_buffer`, :func:`make_sac_agent`, :func:`make_loss_module`, :func:`make_optimizers`,
plus :func:`evaluate` (fixed seeds, deterministic policy, whole episodes), resumable checkpoints, starting or
resuming a run directory (:func:`open_run`, :func:`restore_run`), the loop's statistics (:class:`TrainingWindow`,
:class:`PhaseTimers`) and what it records (:class:`RunRecorder`: evaluations, metric rows, checkpoints,
``timing.json``). ``recipes/sac/sac.py`` assembles them into the training loop.
"""

from __future__ import annotations

from tvr_rl.rl.agent import make_loss_module, make_optimizers, make_sac_agent, sac_update
from tvr_rl.rl.checkpoint import latest_checkpoint, load_training_state, save_training_state
from tvr_rl.rl.collector import BACKENDS, make_collector
from tvr_rl.rl.env import (
    KEEP_KEYS,
    REWARD_MODES,
    BatchedReward,
    base_env_options,
    check_reward_mode,
    environment_factory,
    make_batched_reward,
    make_environment,
)
from tvr_rl.rl.evaluation import EVAL_METRICS, EVAL_SEED_OFFSET, evaluate, evaluation_seeds
from tvr_rl.rl.recorder import RunRecorder
from tvr_rl.rl.replay import make_replay_buffer
from tvr_rl.rl.resume import LoopCounters, RunStart, config_changes, open_run, restore_run, training_env_seed
from tvr_rl.rl.statistics import UPDATE_KEYS, WINDOW_COLUMNS, LoopProgress, PhaseTimers, TrainingWindow

__all__ = [
    "BACKENDS",
    "BatchedReward",
    "EVAL_METRICS",
    "EVAL_SEED_OFFSET",
    "KEEP_KEYS",
    "LoopCounters",
    "LoopProgress",
    "PhaseTimers",
    "REWARD_MODES",
    "RunRecorder",
    "RunStart",
    "TrainingWindow",
    "UPDATE_KEYS",
    "WINDOW_COLUMNS",
    "base_env_options",
    "check_reward_mode",
    "config_changes",
    "environment_factory",
    "evaluate",
    "evaluation_seeds",
    "latest_checkpoint",
    "load_training_state",
    "make_batched_reward",
    "make_collector",
    "make_environment",
    "make_loss_module",
    "make_optimizers",
    "make_replay_buffer",
    "make_sac_agent",
    "open_run",
    "restore_run",
    "sac_update",
    "save_training_state",
    "training_env_seed",
]
