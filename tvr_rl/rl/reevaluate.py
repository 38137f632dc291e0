"""Evaluate a SAC run's checkpoint again, as the recipe's evaluation does: the ``eval.csv`` row of that step.

The run's own ``config.yaml`` (either layout: :func:`tvr_rl.rl.config.translate_legacy`) builds the evaluation env,
the agent and, for a learned reward computed per batch, its relabel; the checkpoint's networks act on the fixed
evaluation seeds. The same checkpoint gives the same row the run wrote at that step (the evaluation depends on
nothing else).

Examples:
    >>> row = reevaluate("runs/smoke/lap_joint/distance/seed_0", 400)  # doctest: +SKIP
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from omegaconf import OmegaConf

from tvr_rl.diagnostics import apply_diagnostic
from tvr_rl.rl.config import translate_legacy


def _get(config: dict, new: str, old: str, default=None):
    section, key = new.split(".")
    return (config.get(section) or {}).get(key, config.get(old, default))


def load_run(run: str | os.PathLike, frames: int):
    """``(config, env, actor, relabel, state)``: the run's evaluation env (learned reward on: its return is scored),
    its deterministic actor at checkpoint ``frames``, the batched reward's relabel (else None), the recorded config
    (a plain dict) and the checkpoint's state."""
    from functools import partial

    from tvr_rl.rl import make_batched_reward, make_environment, make_loss_module, make_sac_agent
    from tvr_rl.rl.checkpoint import checkpoint_name

    run = Path(run)
    config = OmegaConf.to_container(OmegaConf.load(run / "config.yaml"))
    reward, diagnostic = translate_legacy(config)
    hook = None if diagnostic is None else partial(apply_diagnostic, spec=diagnostic, task=config["task"])
    mode = _get(config, "collector.reward_mode", "reward_mode", "batched")
    env_cfg = config["env"]
    env = make_environment(
        config["task"],
        reward,
        reward_mode=mode,
        image_size=env_cfg["image_size"],
        horizon=env_cfg["horizon"],
        terminate_on_success=env_cfg["terminate_on_success"],
        hook=None if mode == "batched" else hook,
    )
    batched = reward.kind == "dense" and mode == "batched"
    relabel = make_batched_reward(config["task"], reward, hook=hook).transform if batched else None
    actor, qvalue = make_sac_agent(
        env.observation_spec["observation"].shape[-1],
        env.action_spec,
        hidden_sizes=config["network"]["hidden_sizes"],
        activation=config["network"]["activation"],
    )
    loss, _ = make_loss_module(actor, qvalue, env.action_spec)
    # checkpoints of runs begun before the weights-only format hold numpy scalars: files of our own runs
    state = torch.load(run / "checkpoints" / checkpoint_name(frames) / "state.pt", weights_only=False)
    loss.load_state_dict(state["modules"]["loss"])
    actor.eval()
    return config, env, actor, relabel, state


def reevaluate(run: str | os.PathLike, frames: int, stochastic: int | None = None) -> dict:
    """The ``eval.csv`` row of checkpoint ``frames`` (``stochastic``: the sampled policy, torch seeded with it)."""
    from torchrl.envs import ExplorationType

    from tvr_rl.rl import EVAL_METRICS, evaluate, evaluation_seeds

    config, env, actor, relabel, state = load_run(run, frames)
    if stochastic is not None:
        torch.manual_seed(stochastic)
    metrics = evaluate(
        env,
        actor,
        seeds=evaluation_seeds(config["eval"]["episodes"], config["eval"]["seed_offset"]),
        max_steps=config["env"]["horizon"],
        relabel=relabel,
        exploration=ExplorationType.DETERMINISTIC if stochastic is None else ExplorationType.RANDOM,
    )
    env.close()
    c = state["counters"]
    epoch_frames = _get(config, "logger.epoch_frames", "epoch_frames", 1000)
    row = {"env_steps": c["env_steps"], "epoch": c["env_steps"] / epoch_frames, "updates": c["updates"]}
    row.update({key: metrics[key] for key in EVAL_METRICS})
    row.update({"episodes": c["episodes"], "time_s": c["elapsed_s"]})
    return row


__all__ = ["load_run", "reevaluate"]
