"""The lap joint's jam at the engagement: where SAC runs get stuck, and what the learned reward says there.

    python tools/jam_probe.py buffers <run dir> [<run dir> ...]
    python tools/jam_probe.py grid --model docs/results/models/lap_joint_seated [--demo-weight 2]
    python tools/jam_probe.py ends <run dir> --frames 50000 [--model docs/results/models/lap_joint_seated]
    python tools/jam_probe.py lateral [--model docs/results/models/lap_joint_seated] [--demo-weight 2]
    python tools/jam_probe.py descent [--model docs/results/models/lap_joint_seated]
    python tools/jam_probe.py tilt --model docs/results/models/lap_joint_seated [--demo-weight 2] \
        [--demo-modality pose --demo-tolerance 1]   # pose: a model with anchors['demo_pose'] (ours)

``buffers`` reads a SAC run's replay buffer (its latest checkpoint) and counts, over the episodes of env steps
15k-35k, those whose lowest point is 20-30 mm above the seat (B resting on A's shoulders), with B's x/y offset
there. ``grid`` places B at heights x lateral offsets x pitches, renders and scores each placement with the
model's Eq. (1), reconstruction novelty and demo distance, scores the off-demo ``tune`` block the same way, and
prints, for each demo tolerance kappa, how much the best-paid 3 mm offset gets over the aligned state at each
height and the tune block's Spearman with ground-truth progress (docs/results/reward_quality.md, "The jam at the
engagement and the demo tolerance"). ``ends`` loads a run's actor from its checkpoint at ``--frames``, runs it
deterministically on the fixed evaluation seeds 10000-10009 and prints where B ends (offset, rotation, the learned
reward of the last 20 steps, the mean vertical force on B and the mean action over them: B resting on A pushes
down, F_z < 0). ``lateral`` places B level at heights x lateral offsets (x and y apart) and prints, per offset, the
SAC reward and its parts (Eq. (1) alone, with the reconstruction novelty, with the demo discount), how many pixels
of the 64 px image change and how far the embedding moves (in units of |h_g - h_0|): whether the reward can tell
a 1 mm alignment from a 6 mm one where B rests on A (docs/results/lap_joint_sac.md, "the deterministic stall").
``descent`` prints Eq. (1) alone on B placed above the seat at the descent's heights (aligned, turned 0.3 rad, and
15 mm off and turned), beside a soft nearest-demo-frame time index in the same latent space.
``tilt`` scores B placed above the seat with x offsets, a twist about its long
axis (pitch) and a roll, through ``ProgressRewardTransform`` (the SAC reward), for any model (``rgbd+pose`` too).
"""

from __future__ import annotations

import argparse
import glob
from pathlib import Path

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


def _render_placements(placements) -> tuple[np.ndarray, np.ndarray]:
    """B placed at ``SEAT + offset`` with quaternion ``q`` for each ``(offset, q)`` of ``placements``, rendered by
    the lap joint's 64 px camera: ``(pixels [N, 64, 64, 3], depth [N, 64, 64, 1])``."""
    import pybullet as p

    from tvr_rl.envs import make_env
    from tvr_rl.envs.lap_joint import SEAT

    env = make_env("lap_joint", image_size=64, camera=True, sim_state=False)
    sim = env.sim
    sim.reset(np.random.default_rng(0))
    pixels, depth = [], []
    for offset, q in placements:
        p.resetBasePositionAndOrientation(sim.beam_b, (SEAT + offset).tolist(), q, physicsClientId=sim.client)
        rgb, d = sim.render()
        pixels.append(rgb), depth.append(d)
    env.close()
    return np.stack(pixels), np.stack(depth)


def grid(model_path: str, demo_weight: float, kappas: list[float]) -> None:
    import pybullet as p
    from scipy.stats import spearmanr

    from tvr_rl.rewards import offdemo
    from tvr_rl.rewards.demo_distance import DemoDistance, frames_from_anchors
    from tvr_rl.training import load_model

    torch.set_num_threads(1)
    model, anchors = load_model(model_path)
    model.eval()
    demo = DemoDistance(model.static_encoder, frames_from_anchors(anchors))
    places = [
        (h, dx, dy, pitch)
        for h in (0.06, 0.04, 0.03, 0.026, 0.02, 0.015, 0.01, 0.005, 0.0)
        for dx in (-0.006, -0.003, -0.001, 0.0, 0.001, 0.003, 0.006)
        for dy in (-0.003, 0.0, 0.003)
        for pitch in (0.0, 0.1)
    ]
    pixels, depth = _render_placements(
        [(np.array([dx, dy, h]), p.getQuaternionFromEuler([0, pitch, 0])) for h, dx, dy, pitch in places]
    )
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


def ends(run: str, frames: int, model_path: str) -> None:
    from omegaconf import OmegaConf
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from tvr_rl.envs.lap_joint import OBS_FT_SCALE
    from tvr_rl.rl import make_environment, make_loss_module, make_sac_agent
    from tvr_rl.rl.checkpoint import checkpoint_name

    torch.set_num_threads(1)
    cfg = OmegaConf.load(f"{run}/config.yaml")
    env = make_environment(
        "lap_joint",
        "dense",
        reward_model=model_path,
        demo_weight=cfg.get("demo_weight") or 2.0,
        reward_mode="step",
        image_size=64,
        horizon=200,
    )
    actor, qvalue = make_sac_agent(
        env.observation_spec["observation"].shape[-1], env.action_spec, hidden_sizes=cfg.network.hidden_sizes
    )
    loss, _ = make_loss_module(actor, qvalue, env.action_spec)
    # checkpoints written before the weights-only format hold numpy scalars: trusted files of our own runs
    state = torch.load(Path(run) / "checkpoints" / checkpoint_name(frames) / "state.pt", weights_only=False)
    loss.load_state_dict(state["modules"]["loss"])
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        for seed in range(10000, 10010):
            env.set_seed(seed)
            td = env.rollout(200, actor, break_when_any_done=True, auto_reset=True)
            obs = td["next", "observation"][-1].numpy()
            dp, rv = obs[:3] * 1000, np.degrees(obs[3:6])
            # observation[12:18]: the F/T mean of the step in units of 10 N (OBS_FT_SCALE), [14] its z force
            f_z = td["next", "observation"][-20:, 14].mean().item() / OBS_FT_SCALE
            a = td["action"][-20:].mean(0).numpy()
            print(
                f"seed {seed}: seated at any step {bool(td['next', 'success'].any())!s:5}, at the end "
                f"{bool(td['next', 'success'][-1])!s:5}; B ends at x {dp[0]:+6.1f} y {dp[1]:+6.1f} z {dp[2]:+6.1f} mm, "
                f"roll {rv[0]:+5.1f} pitch {rv[1]:+5.1f} yaw {rv[2]:+5.1f} deg; learned reward (last 20 steps) "
                f"{td['next', 'reward'][-20:].mean().item():+.3f}; progress_gt {td['next', 'progress_gt'][-1].item():.3f}; "
                f"F_z {f_z:+6.1f} N, mean action xyz {a[0]:+.2f} {a[1]:+.2f} {a[2]:+.2f} rot {a[3]:+.2f} {a[4]:+.2f} {a[5]:+.2f}"
            )


LATERAL_OFFSETS_MM = (0, 1, 2, 4, 6, 8, 12, 16)
LATERAL_HEIGHTS = (0.08, 0.065, 0.05, 0.025)  # start, above A, B resting on A's top (50 mm), on A's shoulders (25 mm)


def lateral(model_path: str, demo_weight: float) -> None:
    from tensordict import TensorDict

    from tvr_rl.models import make_embedding_module
    from tvr_rl.rewards import ProgressRewardTransform
    from tvr_rl.training import load_model

    torch.set_num_threads(1)
    variants = {
        "the SAC reward": dict(demo_weight=demo_weight),
        "Eq. (1) alone": dict(novelty_weight=0.0),
        "Eq. (1) - recon novelty": dict(),
        "Eq. (1) - demo discount": dict(novelty_weight=0.0, demo_weight=demo_weight),
    }
    rewards = {name: ProgressRewardTransform.from_checkpoint(model_path, **o) for name, o in variants.items()}
    model, anchors = load_model(model_path)
    embedding = make_embedding_module(model)
    rows = [(h, axis, mm) for h in LATERAL_HEIGHTS for axis in (0, 1) for mm in LATERAL_OFFSETS_MM]
    offsets = np.zeros((len(rows), 3))
    for i, (h, axis, mm) in enumerate(rows):
        offsets[i, axis], offsets[i, 2] = mm / 1000, h
    pixels, depth = _render_placements([(offset, (0, 0, 0, 1)) for offset in offsets])
    td = TensorDict({"pixels": torch.as_tensor(pixels), "depth": torch.as_tensor(depth)}, [len(rows)])
    values = {name: r.progress_of(td).squeeze(-1).numpy() for name, r in rewards.items()}
    with torch.no_grad():
        h_all = embedding(td.clone())["embedding"]
    scale = (anchors["h_g"] - anchors["h_0"]).norm().item()
    rgb_all = td["pixels"].float()
    n = len(LATERAL_OFFSETS_MM)
    print(f"offsets (mm): {' '.join(f'{mm:>6d}' for mm in LATERAL_OFFSETS_MM)}")
    for start in range(0, len(rows), n):
        h, axis, _ = rows[start]
        block = slice(start, start + n)
        print(f"B {h * 1000:.0f} mm up, offset in {'xy'[axis]}:")
        for name, v in values.items():
            print(f"  {name:26s}" + " ".join(f"{x:+6.3f}" for x in v[block]))
        changed = ((rgb_all[block] - rgb_all[start]).abs().sum(-1) > 10).flatten(1).sum(-1)
        moved = (h_all[block] - h_all[start]).norm(dim=-1) / scale
        print(f"  {'pixels changed (of 4096)':26s}" + " ".join(f"{int(x):6d}" for x in changed))
        print(f"  {'embedding moved / |h_g-h_0|':26s}" + " ".join(f"{x:6.3f}" for x in moved))


def tilt(model_path: str, demo_weight: float, demo_modality: str = "images", demo_tolerance: float = 1.0) -> None:
    import pybullet as p
    from tensordict import TensorDict

    from tvr_rl.envs.lap_joint import SEAT, _quat_to_rotvec
    from tvr_rl.rewards import ProgressRewardTransform

    torch.set_num_threads(1)
    reward = ProgressRewardTransform.from_checkpoint(
        model_path, demo_weight=demo_weight, demo_modality=demo_modality, demo_tolerance=demo_tolerance
    )
    turns = [(0, 0, 0), (0.003, 0, 0), (-0.003, 0, 0), (0.006, 0, 0), (-0.006, 0, 0)] + [
        (-0.001, 0, 3),
        (-0.001, 0, 4),
        (-0.001, 0, 6),
        (-0.001, 0, 8),
        (-0.001, 0, -6),
        (0, 3, 0),
        (0, -3, 0),
    ]
    places = [(dz, dx, roll, pitch) for dz in (0.05, 0.025, 0.01, 0.0025, 0.0) for dx, roll, pitch in turns]
    placements = [
        (np.array([dx, 0.0, dz]), p.getQuaternionFromEuler([np.radians(roll), np.radians(pitch), 0]))
        for dz, dx, roll, pitch in places
    ]
    pixels, depth = _render_placements(placements)
    pose = np.stack(
        [np.concatenate([SEAT + offset, _quat_to_rotvec(np.asarray(q))]) for offset, q in placements]
    ).astype(np.float32)
    td = TensorDict(
        {"pixels": torch.as_tensor(pixels), "depth": torch.as_tensor(depth), "pose": torch.as_tensor(pose)},
        [len(places)],
    )
    values = reward.progress_of(td).squeeze(-1).numpy()
    for (dz, dx, roll, pitch), v in zip(places, values, strict=True):
        print(
            f"B {dz * 1000:4.1f} mm up, x {dx * 1000:+4.1f} mm, roll {roll:+d}, pitch {pitch:+d} deg: reward {v:+.3f}"
        )


DESCENT_HEIGHTS_MM = (80, 60, 50, 40, 30, 20, 10, 0)
DESCENT_POSES = ((0.0, 0.0), (0.0, 0.3), (0.015, 0.3))  # (x offset m, yaw rad)


def descent(model_path: str) -> None:
    """Eq. (1) alone on B placed above the seat at the heights of the descent, aligned or turned, and a soft
    nearest-demo-frame time index in the same latent space (softmax over the demo frames' distances / |h_g - h_0|,
    temperature 0.05): whether the latent space has a slope on the approach where Eq. (1) is flat."""
    from tvr_rl.rewards.progress import latent_distance
    from tvr_rl.training import load_model

    torch.set_num_threads(1)
    model, anchors = load_model(model_path)
    with torch.no_grad():
        frames, _ = model.embed_with_recon_error(pixels=anchors["demo_pixels"], depth=anchors["demo_depth"])
    starts = sorted(torch.cdist(anchors["h_0_per_demo"], frames).argmin(1).tolist())  # each demo's first frame
    bounds = [*starts, frames.shape[0]]
    time = torch.cat([torch.linspace(0, 1, end - start) for start, end in zip(bounds[:-1], bounds[1:], strict=True)])
    scale = latent_distance(anchors["h_0"], anchors["h_g"]).item()
    print(f"B above the seat (mm): {' '.join(f'{h:6d}' for h in DESCENT_HEIGHTS_MM)}")
    for x, yaw in DESCENT_POSES:
        q = (0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2)))
        pixels, depth = _render_placements([(np.array([x, 0.0, h / 1000]), q) for h in DESCENT_HEIGHTS_MM])
        with torch.no_grad():
            h, _ = model.embed_with_recon_error(pixels=torch.as_tensor(pixels), depth=torch.as_tensor(depth))
        eq1 = 1 - latent_distance(h, anchors["h_g"]) / scale
        weights = torch.softmax(-torch.cdist(h, frames) / scale / 0.05, dim=1)
        print(f"x {x * 1000:.0f} mm, yaw {yaw:.1f} rad:")
        print("  Eq. (1)            " + " ".join(f"{v:+6.2f}" for v in eq1.tolist()))
        print("  demo time index    " + " ".join(f"{v:+6.2f}" for v in (weights @ time).tolist()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("buffers", help="jammed episodes of SAC runs (their replay buffers)")
    b.add_argument("runs", nargs="+", help="run directories (<runs_dir>/<experiment>/<task>/<reward>/seed_<k>)")
    g = sub.add_parser("grid", help="the reward on B placed around the engagement, for each demo tolerance")
    g.add_argument("--model", required=True, help="a `tvr-rl train` checkpoint with demo anchors")
    g.add_argument("--demo-weight", type=float, default=2.0, help="v of the near-goal demo discount")
    g.add_argument("--kappas", type=float, nargs="+", default=[1.0, 0.5, 0.3, 0.2, 0.1], help="demo tolerances")
    e = sub.add_parser("ends", help="where a SAC run's policy leaves B on the evaluation seeds")
    e.add_argument("run", help="a run directory with checkpoints")
    e.add_argument("--frames", type=int, required=True, help="the checkpoint's env step (e.g. 50000)")
    e.add_argument("--model", default="docs/results/models/lap_joint_seated", help="the reward model to score with")
    lat = sub.add_parser("lateral", help="the reward and its parts on B placed level at lateral offsets")
    lat.add_argument("--model", default="docs/results/models/lap_joint_seated", help="a `tvr-rl train` checkpoint")
    lat.add_argument("--demo-weight", type=float, default=2.0, help="v of the near-goal demo discount")
    t = sub.add_parser("tilt", help="the SAC reward on B placed above the seat: offsets, twist, roll")
    t.add_argument("--model", required=True, help="a `tvr-rl train` checkpoint")
    t.add_argument("--demo-weight", type=float, default=2.0, help="v of the near-goal demo discount")
    t.add_argument("--demo-modality", default="images", help="what that discount compares: images | pose (ours)")
    t.add_argument("--demo-tolerance", type=float, default=1.0, help="kappa of that discount")
    d = sub.add_parser("descent", help="Eq. (1) and a demo time index on B placed above the seat, aligned or turned")
    d.add_argument("--model", default="docs/results/models/lap_joint_seated", help="a `tvr-rl train` checkpoint")
    args = parser.parse_args()
    if args.command == "buffers":
        buffers(args.runs)
    elif args.command == "grid":
        grid(args.model, args.demo_weight, args.kappas)
    elif args.command == "ends":
        ends(args.run, args.frames, args.model)
    elif args.command == "lateral":
        lateral(args.model, args.demo_weight)
    elif args.command == "descent":
        descent(args.model)
    else:
        tilt(args.model, args.demo_weight, args.demo_modality, args.demo_tolerance)


if __name__ == "__main__":
    main()
