"""Render the lap-joint expert demo at its start, middle and end (the image in docs/tasks/lap_joint.md).

python tools/render_lap_joint.py --out docs/tasks/lap_joint.png [--seed 2 --image-size 128]
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from tvr_rl.demos import record_demo
from tvr_rl.demos.policies import make_policy
from tvr_rl.envs import make_env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True)
    parser.add_argument("--seed", type=int, default=2)
    parser.add_argument("--image-size", type=int, default=128)
    args = parser.parse_args()
    env = make_env("lap_joint", image_size=args.image_size, terminate_on_success=True)
    env.set_seed(args.seed)
    demo = record_demo(env, make_policy("lap_joint", "expert", env, args.seed))
    T = demo.shape[0]
    frames = [
        ("t = 0", demo["pixels"][0], demo["depth"][0]),
        (f"t = {T // 2}", demo["pixels"][T // 2], demo["depth"][T // 2]),
        (f"t = {T} (seated)", demo["next", "pixels"][-1], demo["next", "depth"][-1]),
    ]
    fig, axes = plt.subplots(2, 3, figsize=(9, 6))
    for col, (title, rgb, depth) in enumerate(frames):
        axes[0, col].imshow(rgb.numpy())
        axes[0, col].set_title(title)
        im = axes[1, col].imshow(depth[..., 0].numpy(), cmap="viridis", vmin=0.3, vmax=0.8)
        for row in range(2):
            axes[row, col].axis("off")
    fig.colorbar(im, ax=axes[1, :].tolist(), shrink=0.8, label="depth (m)")
    fig.suptitle(f"lap_joint expert, seed {args.seed}: pixels (top) and metric depth (bottom), {args.image_size} px")
    fig.savefig(args.out, dpi=90, bbox_inches="tight")


if __name__ == "__main__":
    main()
