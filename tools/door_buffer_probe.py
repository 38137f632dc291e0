"""What a door SAC run's policy visited: its checkpoint's replay buffer, read back, as the share of stored transitions
with the lever turned, the door moved and the gripper near the handle, and the learned reward on them.

    python tools/door_buffer_probe.py docs/results/door_sac/runs/door_mean_masked_w0.9/door/dense/seed_0 --frames 50000

The buffer holds the run's last ``replay_buffer.size`` transitions (its training episodes, exploration included),
so this is the reward on the states the policy actually reaches, not on the demos. Reads ``observation``
(:data:`tvr_rl.envs.door.OBSERVATION_LAYOUT`: ``handle_qpos`` the lever's angle, ``hinge_qpos`` the door's,
``handle_to_eef``) and ``reward`` of the stored ``next`` observations. Prints one Markdown table row.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _slice(name: str) -> slice:
    from tvr_rl.envs.door import OBSERVATION_LAYOUT

    start = 0
    for key, size in OBSERVATION_LAYOUT:
        if key == name:
            return slice(start, start + size)
        start += size
    raise KeyError(name)


def probe(run: Path, frames: int) -> dict:
    """The shares and rewards of the stored transitions of ``run``'s checkpoint at ``frames`` env steps."""
    import torch
    from tensordict import TensorDict

    from tvr_rl.rl.checkpoint import checkpoint_name

    storage = run / "checkpoints" / checkpoint_name(frames) / "replay_buffer" / "storage"
    if not storage.is_dir():
        have = sorted(p.name for p in (run / "checkpoints").glob("frames_*"))
        raise SystemExit(f"{storage} does not exist; this run's checkpoints: {have or 'none'}")
    td = TensorDict.load_memmap(storage)
    n = min(int(json.loads((storage / "storage_metadata.json").read_text())["len"]), td.shape[0])
    obs = td["next", "observation"][:n]
    reward = td["next", "reward"][:n].reshape(-1)
    lever = obs[:, _slice("handle_qpos")].reshape(-1)
    hinge = obs[:, _slice("hinge_qpos")].reshape(-1)
    gap = obs[:, _slice("handle_to_eef")].norm(dim=-1)

    def mean_where(mask) -> float | None:
        return float(reward[mask].mean()) if bool(mask.any()) else None

    return {
        "transitions": n,
        "lever_gt_0.05": float((lever > 0.05).float().mean()),
        "lever_gt_0.3": float((lever > 0.3).float().mean()),
        "lever_max": float(lever.max()),
        "hinge_gt_0.05": float((hinge > 0.05).float().mean()),
        "gripper_within_10cm": float((gap < 0.10).float().mean()),
        "reward_mean": float(reward.mean()),
        "reward_lever_gt_0.3": mean_where(lever > 0.3),
        "reward_lever_at_rest": mean_where(lever <= 0.05),
        "reward_hinge_gt_0.05": mean_where(hinge > 0.05),
        "torch": torch.__version__,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a door SAC run directory (checkpoints/frames_*/replay_buffer)")
    parser.add_argument("--frames", type=int, required=True, help="the checkpoint's env steps")
    args = parser.parse_args()
    out = probe(args.run, args.frames)

    def f(x) -> str:
        return "—" if x is None else f"{x:.3f}"

    print(
        "| run | env steps | transitions | lever > 0.05 rad | lever > 0.3 rad (max) | hinge > 0.05 | "
        "gripper within 10 cm of the handle | reward: mean / lever at rest / lever > 0.3 / hinge > 0.05 |"
    )
    print("|---|---|---|---|---|---|---|---|")
    print(
        f"| {args.run} | {args.frames} | {out['transitions']} | {out['lever_gt_0.05']:.4f} | "
        f"{out['lever_gt_0.3']:.4f} ({out['lever_max']:.2f}) | {out['hinge_gt_0.05']:.4f} | "
        f"{out['gripper_within_10cm']:.3f} | {f(out['reward_mean'])} / {f(out['reward_lever_at_rest'])} / "
        f"{f(out['reward_lever_gt_0.3'])} / {f(out['reward_hinge_gt_0.05'])} |"
    )


if __name__ == "__main__":
    main()
