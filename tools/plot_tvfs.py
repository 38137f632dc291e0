"""Figures of docs/tvfs.md: theta(tau) of every kernel (cf. the paper's Fig. 1) and TVFS branches
around a demo path (cf. Fig. 2).

Usage::

    python tools/plot_tvfs.py --out docs/figures            # both figures, paper's I, N, K
    python tools/plot_tvfs.py --out docs/figures --steps 20 --interval 40 --seed 1

Writes ``tvfs_kernels.png`` and ``tvfs_branches.png``. The branches figure records one expert
lap-joint demo (camera off) and samples it with :func:`tvr_rl.sampling.sample`.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from tvr_rl.sampling import TemporalVariance, load_pairs, sample  # noqa: E402

PIECEWISE = [(0.0, 0.0), (0.2, 1.0), (0.7, 1.0), (1.0, 0.0)]


def plot_kernels(path: Path, theta_min: float, theta_max: float) -> None:
    tau = torch.linspace(0, 1, 201, dtype=torch.float64)
    kernels = {
        "quadratic (paper, default)": TemporalVariance("quadratic", theta_min, theta_max),
        "gaussian (sigma = 0.2)": TemporalVariance("gaussian", theta_min, theta_max),
        f"piecewise {PIECEWISE}": TemporalVariance("piecewise", theta_min, theta_max, points=PIECEWISE),
        "constant": TemporalVariance("constant", theta_min, theta_max),
        "callable: 1 - tau": TemporalVariance(lambda t: 1 - t, theta_min, theta_max),
    }
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=130)
    for name, v in kernels.items():
        ax.plot(tau, torch.rad2deg(v(tau)), label=name, lw=2 if "paper" in name else 1.3)
    ax.set_xlabel(r"task time $\tau = t / (T - 1)$")
    ax.set_ylabel(r"cone half-angle $\theta(\tau)$ [deg]")
    ax.set_title(r"Temporal variance $V(t)$ as $\theta(\tau)\in[\theta_{min}, \theta_{max}]$")
    ax.axhline(math.degrees(theta_min), color="gray", ls=":", lw=0.8)
    ax.axhline(math.degrees(theta_max), color="gray", ls=":", lw=0.8)
    ax.legend(fontsize=7, loc="lower center")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_branches(path: Path, interval: int, branches: int, steps: int, seed: int, horizon: int) -> dict:
    from tvr_rl.demos import load_demo, record_demo, save_demo
    from tvr_rl.demos.lap_joint_policies import POLICIES
    from tvr_rl.envs import make_env

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        env = make_env("lap_joint", camera=False, horizon=horizon)
        env.set_seed(seed)
        demo = record_demo(env, POLICIES["expert"](env, seed))
        meta = {"task": "lap_joint", "env_options": env.options, "seed": seed, "policy": "expert"}
        save_demo(demo, tmp / "demos" / "demo_0000", metadata=meta)
        env.close()
        demo = load_demo(tmp / "demos" / "demo_0000")
        summary = sample(
            tmp / "demos",
            tmp / "data",
            interval=interval,
            branches=branches,
            steps_per_branch=steps,
            seed=seed,
            progress=False,
        )
        pairs = load_pairs(tmp / "data").to_tensordict()
    goal = demo["goal_position"][0]
    path_mm = (torch.cat([demo["position"], demo["next", "position"][-1:]]) - goal) * 1000
    fig, axes = plt.subplots(1, 2, figsize=(9.6, 4.0), dpi=130)
    branch = pairs[~pairs["is_demo"].squeeze(-1)]
    seeds = branch["seed_index"].squeeze(-1)
    cmap = plt.get_cmap("viridis")
    n_seeds = int(seeds.max()) + 1
    for ax, (i, j), name in zip(axes, [(0, 2), (0, 1)], ["x-z", "x-y"], strict=True):
        ax.plot(path_mm[:, i], path_mm[:, j], color="black", lw=1.6, label="demo", zorder=3)
        for s in range(n_seeds):
            for b in range(branches):
                mine = branch[(seeds == s) & (branch["branch_index"].squeeze(-1) == b)]
                pts = (torch.cat([mine["position"][:1], mine["next", "position"]]) - goal) * 1000
                ax.plot(
                    pts[:, i],
                    pts[:, j],
                    color=cmap(s / max(n_seeds - 1, 1)),
                    lw=0.9,
                    alpha=0.85,
                    label=f"branches of seed {s}" if b == 0 and ax is axes[0] else None,
                )
            start = (branch[(seeds == s)]["position"][0] - goal) * 1000
            ax.scatter([start[i]], [start[j]], color=cmap(s / max(n_seeds - 1, 1)), s=18, zorder=4)
        ax.set_xlabel(f"{'xyz'[i]} - seat [mm]")
        ax.set_ylabel(f"{'xyz'[j]} - seat [mm]")
        ax.set_title(f"held beam position, {name}")
        ax.set_aspect("equal", adjustable="datalim")
    axes[0].legend(fontsize=7)
    fig.suptitle(
        f"TVFS on one expert lap-joint demo: T={demo.shape[0]}, I={interval}, N={branches}, K={steps}, "
        f"{summary['pairs']} pairs",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("docs/figures"))
    parser.add_argument("--interval", type=int, default=50)
    parser.add_argument("--branches", type=int, default=5)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--horizon", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--theta-min", type=float, default=math.pi / 12)
    parser.add_argument("--theta-max", type=float, default=math.pi / 4)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    plot_kernels(args.out / "tvfs_kernels.png", args.theta_min, args.theta_max)
    summary = plot_branches(
        args.out / "tvfs_branches.png", args.interval, args.branches, args.steps, args.seed, args.horizon
    )
    print(f"wrote {args.out / 'tvfs_kernels.png'} and {args.out / 'tvfs_branches.png'} ({summary['pairs']} pairs)")


if __name__ == "__main__":
    main()
