"""Add the pose demo distance's anchors (``demo_pose``, ``demo_pose_ref``) to a trained model whose checkpoint
predates them, as a serving copy of its checkpoint.

    python tools/add_demo_anchors.py --model docs/results/models/lap_joint_seated --demos demos/seated \
        --data data/seated --out docs/results/models/lap_joint_seated_pose

The weights and every anchor already there are copied unchanged; the pose anchors are computed from ``--demos``
and ``--data`` (the model's own training demos, which must reproduce the checkpoint's demo frames exactly, or
nothing is written, and its TVFS pairs re-sampled with ``tvr-rl sample``: a dataset of today's code also carries
``pose``). The copy leaves out the optimizer state (a model that is only scored, never trained on, does not need
it: half the file).
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import torch

from tvr_rl.demos.storage import load_demos
from tvr_rl.rewards.demo_distance import demo_anchors
from tvr_rl.sampling import load_pairs
from tvr_rl.training import load_checkpoint, load_model
from tvr_rl.training.checkpoint import save_checkpoint


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", required=True, help="a `tvr-rl train` output folder")
    parser.add_argument("--demos", required=True, help="the demos it was trained on")
    parser.add_argument("--data", required=True, help="the TVFS pairs it was trained on")
    parser.add_argument("--out", required=True, help="a new folder for the copy")
    args = parser.parse_args()
    out = Path(args.out)
    if out.exists():
        raise SystemExit(f"--out {out} exists; pass a new folder (nothing was written)")
    src = Path(args.model)
    ckpt = load_checkpoint(src)
    model, _ = load_model(src)
    new = demo_anchors(model, load_demos(args.demos), load_pairs(args.data))
    old = ckpt["anchors"]
    for key in ("demo_pixels", "demo_depth"):
        if key in old and not torch.equal(old[key], new[key]):
            raise SystemExit(
                f"{key} of --demos {args.demos} differs from {src}'s: pass the model's own training demos "
                "(the same `tvr-rl demo` command; nothing was written)"
            )
    if "demo_pose" not in new:
        raise SystemExit(f"--demos {args.demos} / --data {args.data} carry no 'pose'; record and sample them again")
    ckpt["anchors"] = {**old, "demo_pose": new["demo_pose"], "demo_pose_ref": new["demo_pose_ref"]}
    ckpt.pop("optimizer", None)
    out.mkdir(parents=True)
    save_checkpoint(out / "checkpoint.pt", ckpt)
    for name in ("config.json", "train.csv"):
        if (src / name).is_file():
            shutil.copy2(src / name, out / name)
    print(
        f"{out}: demo_pose {tuple(new['demo_pose'].shape)}, demo_pose_ref {float(new['demo_pose_ref']):.3f} "
        f"(the images' demo_ref {float(old['demo_ref']):.4e} kept; from --data {float(new['demo_ref']):.4e})"
    )


if __name__ == "__main__":
    main()
