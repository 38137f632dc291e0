"""The lap joint's jam at the engagement: where SAC runs get stuck, and what the learned reward says there.

    python tools/jam_probe.py buffers <run dir> [<run dir> ...]
    python tools/jam_probe.py grid --model docs/results/models/lap_joint_seated [--demo-weight 2]

``buffers`` reads a SAC run's replay buffer (its latest checkpoint) and counts, over the episodes of env steps
15k-35k, those whose lowest point is 20-30 mm above the seat (B resting on A's shoulders), with B's x/y offset
there. ``grid`` places B at heights x lateral offsets x pitches, renders and scores each placement with the
model's Eq. (1), reconstruction novelty and demo distance, scores the off-demo ``tune`` block the same way, and
prints, for each demo tolerance kappa, how much the best-paid 3 mm offset gets over the aligned state at each
height and the tune block's Spearman with ground-truth progress (docs/results/reward_quality.md, "The jam at the
engagement and the demo tolerance").
"""

from __future__ import annotations

import argparse
import glob

import numpy as np
import torch

HEIGHTS = (0.04, 0.026, 0.015, 0.005, 0.0)


def buffers(runs: list[str]) -> None:
    from tensordict import TensorDict

    for run in runs:
        checkpoints = sorted(glob.glob(f"{run}/checkpoints/frames_*"))
        if not checkpoints:
            print(f"{run}: no checkpoint with a replay buffer")
            continue
        obs = TensorDict.load_memmap(f"{checkpoints[-1]}/replay_buffer/storage")["next", "observation"].numpy()
        jammed, offsets = 0, []
        episodes = range(75, min(175, obs.shape[0] // 200))
        for e in episodes:
            dp = obs[e * 200 : (e + 1) * 200, :3]
            low = dp[:, 2].argmin()
            if 0.02 <= dp[low, 2] < 0.03:
                jammed += 1
                offsets.append(dp[low, :2] * 1000)
        med = np.median(offsets, axis=0) if offsets else np.zeros(2)
        print(
            f"{run}: jammed {jammed}/{len(episodes)}, median offset at the lowest point x {med[0]:+.1f} mm, y {med[1]:+.1f} mm"
        )


def _scores(model, anchors, demo, pixels, depth):
    from tvr_rl.rewards.progress import latent_distance

    with torch.no_grad():
        pixels, depth = torch.as_tensor(np.asarray(pixels)), torch.as_tensor(np.asarray(depth))
        h, recon = model.embed_with_recon_error(pixels=pixels, depth=depth)
        e_demo = demo(pixels=pixels, depth=depth)
    eq1 = 1 - latent_distance(h, anchors["h_g"]) / latent_distance(anchors["h_0"], anchors["h_g"])
    novelty = torch.log(recon.clamp_min(1e-12) / anchors["recon_ref"]).clamp_min(0)
    return eq1.numpy(), novelty.numpy(), (e_demo / anchors["demo_ref"]).numpy()


def _reward(eq1, novelty, e_over_ref, kappa, demo_weight, novelty_weight=2.0):
    demo_novelty = np.maximum(0.0, np.log(np.maximum(e_over_ref, 1e-12) / kappa))
    return eq1 - novelty_weight * novelty - demo_weight * np.clip(eq1, 0, 1) * demo_novelty


def grid(model_path: str, demo_weight: float, kappas: list[float]) -> None:
    import pybullet as p
    from scipy.stats import spearmanr

    from tvr_rl.envs import make_env
    from tvr_rl.envs.lap_joint import SEAT
    from tvr_rl.rewards import offdemo
    from tvr_rl.rewards.demo_distance import DemoDistance, frames_from_anchors
    from tvr_rl.training import load_model

    torch.set_num_threads(1)
    model, anchors = load_model(model_path)
    model.eval()
    demo = DemoDistance(model.static_encoder, frames_from_anchors(anchors))
    env = make_env("lap_joint", image_size=64, camera=True, sim_state=False)
    sim = env.sim
    sim.reset(np.random.default_rng(0))
    places, pixels, depth = [], [], []
    for h in (0.06, 0.04, 0.03, 0.026, 0.02, 0.015, 0.01, 0.005, 0.0):
        for dx in (-0.006, -0.003, -0.001, 0.0, 0.001, 0.003, 0.006):
            for dy in (-0.003, 0.0, 0.003):
                for pitch in (0.0, 0.1):
                    q = p.getQuaternionFromEuler([0, pitch, 0])
                    p.resetBasePositionAndOrientation(
                        sim.beam_b, (SEAT + [dx, dy, h]).tolist(), q, physicsClientId=sim.client
                    )
                    rgb, d = sim.render()
                    pixels.append(rgb), depth.append(d), places.append((h, dx, dy, pitch))
    env.close()
    places = np.array(places)
    g = _scores(model, anchors, demo, pixels, depth)
    rollouts = offdemo.offdemo_rollouts("lap_joint", 5, image_size=64, split="tune")
    tune = [_scores(model, anchors, demo, r.obs["pixels"], r.obs["depth"]) for r in rollouts]
    gt = np.concatenate([r.obs["progress_gt"].reshape(-1) for r in rollouts])
    H, DX, DY, PITCH = places.T
    lateral = np.abs(DX) + np.abs(DY)
    for kappa in kappas:
        r = _reward(*g, kappa, demo_weight)
        cols = []
        for h in HEIGHTS:
            aligned = r[(H == h) & (lateral == 0) & (PITCH == 0)][0]
            off3 = r[(H == h) & (np.abs(lateral - 0.003) < 1e-6) & (PITCH == 0)].max()
            cols.append(f"{h * 1000:.0f} mm {off3 - aligned:+.2f}")
        tilted = (
            r[(H == 0.026) & (lateral == 0) & (PITCH == 0.1)][0] - r[(H == 0.026) & (lateral == 0) & (PITCH == 0)][0]
        )
        t = np.concatenate([_reward(*s, kappa, demo_weight) for s in tune])
        rho = spearmanr(t, gt).correlation
        print(
            f"kappa {kappa:g}: best 3-mm offset minus aligned: {', '.join(cols)}; pitch 0.1 at 26 mm {tilted:+.2f}; "
            f"tune block Spearman {rho:+.3f}, far > 0.5 {(t[gt < 0.3] > 0.5).mean():.3f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("buffers", help="jammed episodes of SAC runs (their replay buffers)")
    b.add_argument("runs", nargs="+", help="run directories (<runs_dir>/<experiment>/<task>/<reward>/seed_<k>)")
    g = sub.add_parser("grid", help="the reward on B placed around the engagement, for each demo tolerance")
    g.add_argument("--model", required=True, help="a `tvr-rl train` checkpoint with demo anchors")
    g.add_argument("--demo-weight", type=float, default=2.0, help="v of the near-goal demo discount")
    g.add_argument("--kappas", type=float, nargs="+", default=[1.0, 0.5, 0.3, 0.2, 0.1], help="demo tolerances")
    args = parser.parse_args()
    if args.command == "buffers":
        buffers(args.runs)
    else:
        grid(args.model, args.demo_weight, args.kappas)


if __name__ == "__main__":
    main()
