"""Representation training speed: iterations/s and the share of time spent loading data.

Builds a real pair dataset (an expert lap-joint demo at ``--image-size``, TVFS with a short interval),
then runs the trainer's own step — ``pairs[batch_indices(...)]`` from the memmap, the hybrid loss,
backward, Adam — timing the load and the compute separately. On a GPU (``--device cuda`` or ``auto``
when one is present) the batch is moved to the device as in training.

    python benchmarks/train.py [--image-size 128 --batch-size 64 --iterations 20 --device auto]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from tvr_rl.demos.collect import record_demos
from tvr_rl.models import TemporalVariantModel
from tvr_rl.objectives import TemporalVariantLoss, total_loss
from tvr_rl.sampling import sample
from tvr_rl.training.trainer import batch_indices, load_training_pairs, resolve_device


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--iterations", type=int, default=20)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        record_demos(
            "lap_joint",
            "expert",
            tmp / "demos",
            episodes=1,
            seed=0,
            env_options={"image_size": args.image_size},
            progress=False,
        )
        sample(tmp / "demos", tmp / "data", interval=5, branches=5, steps_per_branch=10, progress=False)
        keys = ["pixels", "depth", "force_torque", "velocity"]
        pairs, _ = load_training_pairs(tmp / "data", keys)
        model = TemporalVariantModel("rgbd", image_size=args.image_size).to(device)
        loss_fn = TemporalVariantLoss(model)
        optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
        load_s = compute_s = 0.0
        for step in range(args.iterations + 2):  # two warm-up steps
            t0 = time.perf_counter()
            batch = pairs[batch_indices(0, step, pairs.shape[0], args.batch_size)].to(device)
            if device.type == "cuda":
                torch.cuda.synchronize()
            t1 = time.perf_counter()
            loss = total_loss(loss_fn(batch))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            if device.type == "cuda":
                torch.cuda.synchronize()
            t2 = time.perf_counter()
            if step >= 2:
                load_s += t1 - t0
                compute_s += t2 - t1
        total = load_s + compute_s
        print(
            f"device={device} threads={torch.get_num_threads()} image={args.image_size}px batch={args.batch_size} "
            f"dataset={pairs.shape[0]} pairs (memmap)"
        )
        print(f"iterations/s      : {args.iterations / total:.3f}")
        print(
            f"data loading share: {load_s / total:.1%} ({1000 * load_s / args.iterations:.1f} ms of {1000 * total / args.iterations:.1f} ms per iteration)"
        )


if __name__ == "__main__":
    main()
