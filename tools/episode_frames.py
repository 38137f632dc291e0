"""What a SAC run's policy does: one evaluation episode of a checkpoint, as frames with the rewards beside them.

    python tools/episode_frames.py <run dir> --frames 100000 [--episode 0] --out figure.png

The run's evaluation env and deterministic actor (``tvr_rl.rl.reevaluate.load_run``: the recipe's code
path) play evaluation episode ``--episode`` (seed ``eval.seed_offset + episode``, as the run's evaluation does). The
figure shows the camera image the learned reward sees at six steps (titled with the step, the learned progress p
when the run's reward is ``dense``, and the ground-truth ``progress_gt``) above p and ``progress_gt`` against the
step. A run without a camera (``distance``, ``sparse``) gets the curves only.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from tvr_rl.rl.reevaluate import load_run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a SAC run directory (config.yaml, checkpoints/)")
    parser.add_argument("--frames", type=int, required=True, help="the checkpoint's env steps")
    parser.add_argument("--episode", type=int, default=0, help="which evaluation episode (0 .. eval.episodes - 1)")
    parser.add_argument("--out", type=Path, required=True, help="the figure to write (.png)")
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    cfg, env, actor, relabel, _ = load_run(args.run, args.frames)
    run_reward = cfg["reward"]["name"] if isinstance(cfg["reward"], dict) else cfg["reward"]
    if not 0 <= args.episode < cfg["eval"]["episodes"]:
        raise SystemExit(
            f"--episode {args.episode} is not an evaluation episode: pick 0 .. {cfg['eval']['episodes'] - 1}"
        )
    env.set_seed(int(cfg["eval"]["seed_offset"] + args.episode))
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        td = env.rollout(cfg["env"]["horizon"], actor, break_when_any_done=True, auto_reset=True)
    nxt = td["next"]
    pixels = nxt["pixels"] if "pixels" in nxt.keys() else None
    labelled = relabel(td.clone()) if relabel is not None else td
    p = labelled["next", "progress"][:, 0] if "progress" in labelled["next"].keys() else None
    # a reward of several views: each camera's own p (progress_<camera>) beside the combined one
    views = {
        key.removeprefix("progress_"): labelled["next", key][:, 0]
        for key in labelled["next"].keys()
        if isinstance(key, str) and key.startswith("progress_") and not key.startswith("progress_eq1")
    }
    gt = nxt["progress_gt"][:, 0]
    env.close()

    steps = td.shape[0]
    shown = [round(i * (steps - 1) / 5) for i in range(6)] if pixels is not None else []
    fig = plt.figure(figsize=(12, 5.2 if shown else 3))
    grid = fig.add_gridspec(2 if shown else 1, 6, height_ratios=[1.1, 1] if shown else [1])
    for i, t in enumerate(shown):
        ax = fig.add_subplot(grid[0, i])
        ax.imshow(pixels[t].numpy(), interpolation="nearest")
        title = f"t={t + 1}" + (f"  p={p[t]:.2f}" if p is not None else "") + f"\ngt={gt[t]:.2f}"
        ax.set_title(title, fontsize=9)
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
    ax.set_title(
        f"{cfg['task']}, reward={run_reward}, seed {cfg['seed']}, checkpoint {args.frames:,} env steps, "
        f"evaluation episode {args.episode}: success={bool(nxt['success'].any())}",
        fontsize=9,
    )
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(
        f"wrote {args.out}: {steps} steps, success={bool(nxt['success'].any())}, final progress_gt={gt[-1]:.3f}"
        + (f", final p={p[-1]:.3f}" if p is not None else "")
    )


if __name__ == "__main__":
    main()
