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


def play_episode(run: str | os.PathLike, frames: int, episode: int = 0):
    """``(config, rollout, labelled, relabel)``: evaluation episode ``episode`` of checkpoint ``frames`` (seed
    ``eval.seed_offset + episode``, deterministic, as the run's evaluation plays it), and the rollout labelled with
    the run's learned reward (``progress``, each view's ``progress_<camera>``; the rollout itself otherwise), and that
    reward (None for a reward computed in the env)."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    config, env, actor, relabel, _ = load_run(run, frames)
    episodes = config["eval"]["episodes"]
    if not 0 <= episode < episodes:
        raise ValueError(f"episode={episode} is not an evaluation episode of {run}: pick 0 .. {episodes - 1}")
    env.set_seed(int(config["eval"]["seed_offset"] + episode))
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        td = env.rollout(config["env"]["horizon"], actor, break_when_any_done=True, auto_reset=True)
    env.close()
    return config, td, relabel(td.clone()) if relabel is not None else td, relabel


def episode_figure(run: str | os.PathLike, frames: int, out: str | os.PathLike, episode: int = 0) -> dict:
    """What a run's policy does: :func:`play_episode`'s episode as six camera frames (when the reward renders
    them) above the learned progress and ``progress_gt`` against the step, written to ``out`` (PNG). Returns the
    episode's ``steps``, ``success``, final ``progress_gt`` and final ``p`` (None without a learned reward)."""
    from matplotlib.figure import Figure  # lazy: matplotlib only here

    from tvr_rl.analysis.figures import save_png
    from tvr_rl.rewards import MultiViewProgress

    config, td, labelled, relabel = play_episode(run, frames, episode)
    nxt = td["next"]
    pixels = nxt["pixels"] if "pixels" in nxt.keys() else None
    p = labelled["next", "progress"][:, 0] if "progress" in labelled["next"].keys() else None
    combined = relabel.part(MultiViewProgress) if relabel is not None else None  # several views: each one's p
    views = {
        key.removeprefix("progress_"): labelled["next", key][:, 0] for key in (combined.in_keys if combined else [])
    }
    gt, steps = nxt["progress_gt"][:, 0], td.shape[0]
    shown = [round(i * (steps - 1) / 5) for i in range(6)] if pixels is not None else []
    fig = Figure(figsize=(12, 5.2 if shown else 3), dpi=110, layout="constrained")
    grid = fig.add_gridspec(2 if shown else 1, 6, height_ratios=[1.1, 1] if shown else [1])
    for i, t in enumerate(shown):
        ax = fig.add_subplot(grid[0, i])
        ax.imshow(pixels[t].numpy(), interpolation="nearest")
        ax.set_title(f"t={t + 1}" + (f"  p={p[t]:.2f}" if p is not None else "") + f"\ngt={gt[t]:.2f}", fontsize=9)
        ax.axis("off")
    ax = fig.add_subplot(grid[-1, :])
    x = torch.arange(1, steps + 1)
    if p is not None:
        ax.plot(x, p, label="learned progress p (the dense reward's)")
    for name, q in views.items():
        ax.plot(x, q, linestyle=":", label=f"p of the {name} model")
    ax.plot(x, gt, label="ground-truth progress_gt")
    ax.set_xlabel("step of the episode")
    low = min([float(p.min())] + [float(q.min()) for q in views.values()]) if p is not None else 0.0
    ax.set_ylim(min(-0.1, low - 0.05), 1.1)
    ax.legend(loc="lower right", fontsize=8)
    name = config["reward"]["name"] if isinstance(config["reward"], dict) else config["reward"]
    success = bool(nxt["success"].any())
    ax.set_title(
        f"{config['task']}, reward={name}, seed {config['seed']}, checkpoint {frames:,} env steps, "
        f"evaluation episode {episode}: success={success}",
        fontsize=9,
    )
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    save_png(fig, out)
    return {"steps": steps, "success": success, "progress_gt": float(gt[-1]), "p": None if p is None else float(p[-1])}
