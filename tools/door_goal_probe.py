"""Why the learned door reward pays a closed door: what its goal looks like, and where a dense policy's frames sit.

    python tools/door_goal_probe.py --out docs/results/door_sac/policies/goal_probe.png --cameras docs/results/door_sac/policies/cameras.png \\
        [--run docs/results/door_sac/runs/door_30k/door/dense/seed_0 --frames 100000]

1. The scripted expert's last frame with the open angles the demos can reach: the committed demos end at their
   first success (hinge 0.3 rad); the expert asked to pull further (``DoorSchedule.open_angle``) stops at the hinge's
   limit (robosuite's ``Door``: 0.4 rad) and keeps pulling until its grip lets go. Printed: each one's length and final / largest hinge angle; drawn: its last camera image.
2. ``--cameras OUT``: the first committed demo's grasp (the last step with the door still closed) and its end (the
   door 18 degrees open) from four of robosuite's cameras at 64 px, restored from the demo's simulator states, with
   the mean squared image change of each (the door opening against the reach before it).
4. With ``--run`` and ``--other-model M``: the same episode of the same actor (it acts on the state vector, not the
   images) in an env that renders what model M's demos saw (e.g. a ``birdview`` door model), and M's learned
   reward along it: would a reward from that camera have paid the state the policy found?
3. With ``--run``: one evaluation episode of that checkpoint (``tools/reeval_checkpoint.py``'s ``load_run``), and for
   six of its steps the learned progress of Eq. (1) (the run's own reward model, ``novelty_weight=0``; the
   ``sideview`` door model for a run without one), the nearest demo frame in
   image space (the distance of the demo novelty, ``tvr_rl.rewards.demo_distance``) and that frame's own progress.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import torch
from tensordict import TensorDict

MODEL = "docs/results/models/door"


def expert_goals(angles):
    from tvr_rl.demos import record_demo
    from tvr_rl.demos.door_policies import DoorSchedule, ScriptedDoorPolicy
    from tvr_rl.envs import make_env

    out = []
    for angle in angles:  # None: the committed demos' setting (ends at the first success)
        env = make_env(
            "door", image_size=64, camera=True, camera_quality="fast", horizon=300, terminate_on_success=angle is None
        )
        env.set_seed(0)
        schedule = DoorSchedule() if angle is None else DoorSchedule(open_angle=angle)
        demo = record_demo(env, ScriptedDoorPolicy(env, schedule, 0))
        env.close()
        hinge = demo["next", "observation"][:, -2]  # the door env's observation ends with [hinge, handle]
        print(
            f"expert, open_angle={'default, stop at success' if angle is None else angle}: {demo.shape[0]} steps, "
            f"final hinge {hinge[-1]:.2f} rad ({math.degrees(hinge[-1]):.0f} deg), largest {hinge.max():.2f} rad"
        )
        out.append((angle, demo["next", "pixels"][-1], float(hinge[-1])))
    return out


def camera_views(out: Path, cameras=("sideview", "frontview", "birdview", "agentview"), size: int = 64) -> None:
    import matplotlib.pyplot as plt
    import numpy as np

    from tvr_rl.demos import load_demos
    from tvr_rl.envs import make_env

    demo = load_demos("demos/door")[0]
    env = make_env("door", image_size=size, camera=True, camera_quality="fast", horizon=300)
    hinge = demo["next", "observation"][:, -2]
    grasp = int((hinge < 0.02).nonzero().max())  # the last step before the door moves
    fig, axes = plt.subplots(2, len(cameras), figsize=(2.6 * len(cameras), 5.4))
    for j, camera in enumerate(cameras):
        images = []
        for t in (0, grasp, demo.shape[0] - 1):
            env.reset(TensorDict({"sim_state": demo["next", "sim_state"][t]}, []), set_state=True)
            rgb = env.sim.env.sim.render(width=size, height=size, camera_name=camera)[
                ::-1
            ]  # MuJoCo renders upside down
            images.append(rgb.astype(np.float32) / 255)
        start, closed, opened = images
        door, reach = float(((opened - closed) ** 2).mean()), float(((closed - start) ** 2).mean())
        print(
            f"camera {camera:10s}: mean squared change, grasp -> end (the door opens {math.degrees(hinge[-1]):.0f} deg) "
            f"{door:.4f}, start -> grasp (the reach) {reach:.4f}; ratio {door / reach:.2f}"
        )
        axes[0, j].imshow(closed)
        axes[0, j].set_title(f"{camera}: step {grasp + 1}, door closed", fontsize=8)
        axes[1, j].imshow(opened)
        axes[1, j].set_title(
            f"last step, {math.degrees(hinge[-1]):.0f} deg open (change {door / reach:.2f}x reach)", fontsize=8
        )
        for ax in axes[:, j]:
            ax.axis("off")
    env.close()
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def policy_frames(run: Path, frames: int):
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from reeval_checkpoint import load_run
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from tvr_rl.rewards import ProgressRewardTransform
    from tvr_rl.rewards.demo_distance import DemoDistance, frames_from_anchors
    from tvr_rl.training import load_model

    cfg, env, actor, _, _ = load_run(run, frames)
    reward_model = cfg.get("reward_model") or MODEL  # the camera the run's images come from is its model's
    env.set_seed(int(cfg.eval.seed_offset))
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        td = env.rollout(cfg.env.horizon, actor, break_when_any_done=True, auto_reset=True)
    env.close()
    model, anchors = load_model(reward_model)
    demo = frames_from_anchors(anchors)
    eq1 = ProgressRewardTransform.from_checkpoint(reward_model, novelty_weight=0)
    keys = list(demo)
    p_demo = eq1.progress_of(TensorDict(demo, batch_size=[demo[keys[0]].shape[0]]))[:, 0]
    nxt = td["next"]
    p = eq1.progress_of(nxt.select(*keys))[:, 0]
    distance = DemoDistance(model.static_encoder, demo)
    x = distance._flat(**{k: nxt[k] for k in keys})
    d = torch.cdist(x, distance.frames).pow(2) / distance.frames.shape[1]
    nearest = d.min(1)
    rows = []
    for t in [round(i * (td.shape[0] - 1) / 5) for i in range(6)]:
        i = int(nearest.indices[t])
        rows.append((t + 1, float(p[t]), i, float(p_demo[i]), float(nxt["progress_gt"][t, 0])))
        print(
            f"step {t + 1:3d}: Eq. (1) p = {p[t]:.3f}, hinge progress_gt = {nxt['progress_gt'][t, 0]:.2f}; nearest demo "
            f"frame {i} of {p_demo.shape[0]} (its p = {p_demo[i]:.3f}), image distance {nearest.values[t]:.4f}"
        )
    return nxt["pixels"][-1], rows


def other_model_along(run: Path, frames: int, model: str) -> None:
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from reeval_checkpoint import load_run
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from tvr_rl.rl import make_batched_reward, make_environment

    cfg, env, actor, relabel, _ = load_run(run, frames)
    other = make_environment(
        cfg.task,
        "dense",
        reward_model=model,
        reward_mode="batched",
        image_size=cfg.env.image_size,
        horizon=cfg.env.horizon,
    )
    label = make_batched_reward(cfg.task, model, novelty_weight=0).transform  # Eq. (1) of the other model
    label_default = make_batched_reward(cfg.task, model).transform  # with its default novelty discount
    episodes = []
    for e in (env, other):
        e.set_seed(int(cfg.eval.seed_offset))
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            episodes.append(e.rollout(cfg.env.horizon, actor, break_when_any_done=True, auto_reset=True))
        e.close()
    same = torch.equal(episodes[0]["next", "observation"], episodes[1]["next", "observation"])
    p = label(episodes[1].clone())["next", "progress"][:, 0]
    q = label_default(episodes[1].clone())["next", "progress"][:, 0]
    print(f"the same episode in {model}'s camera (identical states: {same}):")
    for t in [round(i * (p.shape[0] - 1) / 5) for i in range(6)]:
        print(f"step {t + 1:3d}: its Eq. (1) p = {p[t]:.3f}, with its default novelty discount {q[t]:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--run", type=Path, default=None, help="a dense door SAC run with checkpoints")
    parser.add_argument("--frames", type=int, default=100000)
    parser.add_argument("--cameras", type=Path, default=None, help="also write the four cameras' figure here")
    parser.add_argument("--other-model", default=None, help="with --run: another door model's reward along the episode")
    args = parser.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    goals = expert_goals([None, 0.45, 0.8])
    shown = list(goals)
    if args.run is not None:
        last, _ = policy_frames(args.run, args.frames)
        shown.append(("policy", last, None))
    fig, axes = plt.subplots(1, len(shown), figsize=(2.7 * len(shown), 3.4))
    for ax, (angle, image, hinge) in zip(axes, shown, strict=True):
        ax.imshow(image.numpy())
        ax.axis("off")
        if angle == "policy":
            title = f"dense SAC policy,\n{args.frames:,} steps: closed"
        elif angle is None:
            title = f"demo goal (first success)\nhinge {math.degrees(hinge):.0f} deg"
        else:
            title = f"expert pulling to {angle} rad\nends at {math.degrees(hinge):.0f} deg"
        ax.set_title(title, fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    if args.cameras is not None:
        camera_views(args.cameras)
    if args.other_model is not None and args.run is not None:
        other_model_along(args.run, args.frames, args.other_model)


if __name__ == "__main__":
    main()
