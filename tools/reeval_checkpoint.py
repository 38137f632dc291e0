"""Evaluate a SAC run's checkpoint again, as the recipe's evaluation does, and print the ``eval.csv`` row.

    python tools/reeval_checkpoint.py <run dir> --frames 100000 [--frames 95000 ...] [--stochastic SEED]

The run's own ``config.yaml`` builds the evaluation env and the agent (``recipes/sac/sac.py``'s code path:
``make_environment``, ``make_sac_agent``, ``make_loss_module``, the batched learned reward as the relabel of
``reward_mode=batched`` runs); the checkpoint's networks act deterministically on the fixed evaluation seeds
(``eval.seed_offset`` + 0 … ``eval.episodes`` - 1). The columns are ``eval.csv``'s; ``env_steps``, ``updates`` and
``episodes`` come from the checkpoint's counters, ``time_s`` is its loop time. The same checkpoint gives the same
row the run wrote at that step (the evaluation depends on nothing else), which is what this checks when both
exist, and what restores a row the run wrote but lost (docs/results/lap_joint_sac.md, ninth session).

``--stochastic SEED`` evaluates the stochastic policy instead (actions sampled as in training, torch seeded with
SEED before each checkpoint's episodes): the same episodes, the policy the run collects with, not the recipe's row.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import torch
from omegaconf import OmegaConf

EVAL_COLUMNS_TAIL = ("episodes", "time_s")


def load_run(run: Path, frames: int):
    """The run's evaluation env, its deterministic actor at checkpoint ``frames``, the learned reward's relabel
    (``reward_mode=batched`` runs; else None), its config and the checkpoint's state, as the recipe builds them."""
    from tvr_rl.rl import make_batched_reward, make_environment, make_loss_module, make_sac_agent
    from tvr_rl.rl.checkpoint import checkpoint_name

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "recipes" / "sac"))
    from sac import learned_reward_options

    cfg = OmegaConf.load(run / "config.yaml")
    torch.set_num_threads(1)
    dense = learned_reward_options(cfg)  # the recipe's own (device included)
    dense["success_bonus"] = cfg.get("success_bonus")
    reward_model = cfg.reward_model
    env = make_environment(
        cfg.task,
        cfg.reward,
        num_envs=1,
        reward_model=reward_model,
        reward_mode=cfg.reward_mode,
        image_size=cfg.env.image_size,
        horizon=cfg.env.horizon,
        terminate_on_success=cfg.env.terminate_on_success,
        **dense,
    )
    batched = cfg.reward == "dense" and cfg.reward_mode == "batched"
    relabel = make_batched_reward(cfg.task, reward_model, **dense).transform if batched else None
    actor, qvalue = make_sac_agent(
        env.observation_spec["observation"].shape[-1],
        env.action_spec,
        hidden_sizes=cfg.network.hidden_sizes,
        activation=cfg.network.activation,
    )
    loss, _ = make_loss_module(actor, qvalue, env.action_spec)
    # checkpoints of runs begun before the weights-only format hold numpy scalars: files of our own runs
    state = torch.load(run / "checkpoints" / checkpoint_name(frames) / "state.pt", weights_only=False)
    loss.load_state_dict(state["modules"]["loss"])
    actor.eval()
    return cfg, env, actor, relabel, state


def reevaluate(run: Path, frames: int, stochastic: int | None = None) -> dict:
    from torchrl.envs import ExplorationType

    from tvr_rl.rl import EVAL_METRICS, evaluate, evaluation_seeds

    cfg, env, actor, relabel, state = load_run(run, frames)
    if stochastic is not None:
        torch.manual_seed(stochastic)
    metrics = evaluate(
        env,
        actor,
        seeds=evaluation_seeds(cfg.eval.episodes, cfg.eval.seed_offset),
        max_steps=cfg.env.horizon,
        relabel=relabel,
        exploration=ExplorationType.DETERMINISTIC if stochastic is None else ExplorationType.RANDOM,
    )
    env.close()
    c = state["counters"]
    row = {"env_steps": c["env_steps"], "epoch": c["env_steps"] / cfg.epoch_frames, "updates": c["updates"]}
    row.update({key: metrics[key] for key in EVAL_METRICS})
    row.update({"episodes": c["episodes"], "time_s": c["elapsed_s"]})
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a SAC run directory (config.yaml, checkpoints/)")
    parser.add_argument("--frames", type=int, action="append", required=True, help="the checkpoint's env steps")
    parser.add_argument(
        "--stochastic", type=int, metavar="SEED", help="sample the actions (torch seeded with SEED), as in training"
    )
    args = parser.parse_args()
    writer = None
    for frames in args.frames:
        row = reevaluate(args.run, frames, args.stochastic)
        if writer is None:
            writer = csv.DictWriter(sys.stdout, fieldnames=list(row))
            writer.writeheader()
        writer.writerow(row)
        sys.stdout.flush()


if __name__ == "__main__":
    main()
