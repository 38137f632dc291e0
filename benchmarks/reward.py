"""Env steps/s with and without ProgressRewardTransform, and the encoder's batched images/s.

The reward model is a ``TemporalVariantModel`` at the env's image size (untrained: speed does not
depend on the weights). Each row times the same env with and without the transform in one run
(target >= 0.85x on CPU at 128 px), as a single env and as a ``ParallelEnv(2)`` with the transform
outside it (one forward pass for both envs' images).

    python benchmarks/reward.py [--tasks lap_joint door --sizes 64 128 --steps 100] [--device cuda]

``--device`` puts the reward model there (the env stays on the CPU), as
``ProgressRewardTransform.from_checkpoint(path, device=...)`` does.
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import torch
from torchrl.envs import ParallelEnv, TransformedEnv

from tvr_rl.envs import make_env, task_options
from tvr_rl.models import TemporalVariantModel, make_embedding_module
from tvr_rl.rewards import ProgressRewardTransform


def env_fn(task: str, size: int):
    options = {"image_size": size}
    if "sim_state" in task_options(task):
        options["sim_state"] = False  # RL does not record states
    return make_env(task, **options)


def steps_per_s(env, steps: int) -> float:
    env.set_seed(0)
    td = env.reset()
    action = env.action_spec.zero()
    env.rand_step(td)  # warm-up
    start = time.perf_counter()
    for _ in range(steps):
        td["action"] = action
        td = env.step(td).get("next").clone()
        td.update({"done": torch.zeros_like(td["done"])})
    return steps * env.batch_size.numel() / (time.perf_counter() - start)


def reward_for(size: int, device: str = "cpu") -> ProgressRewardTransform:
    model = TemporalVariantModel("rgbd", image_size=size)
    g = torch.Generator().manual_seed(0)
    h_0, h_g = torch.randn(64, generator=g), torch.randn(64, generator=g)
    return ProgressRewardTransform(make_embedding_module(model), h_0, h_g).to(device)


def _sync(device: str) -> None:
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=["lap_joint", "door"])
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", default="cpu", help="where the reward model runs (cpu, cuda)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"reward model on {args.device}, {torch.get_num_threads()} torch thread(s)")
    print(f"{'task':<10}{'px':>5}{'envs':>6}{'plain steps/s':>15}{'+reward steps/s':>17}{'ratio':>8}")
    for task in args.tasks:
        for size in args.sizes:
            for n in (1, 2):
                make = partial(env_fn, task, size)
                plain = make() if n == 1 else ParallelEnv(n, make)
                base = steps_per_s(plain, args.steps)
                with_reward = TransformedEnv(plain, reward_for(size, args.device))
                rewarded = steps_per_s(with_reward, args.steps)
                print(f"{task:<10}{size:>5}{n:>6}{base:>15.1f}{rewarded:>17.1f}{rewarded / base:>8.2f}", flush=True)
                with_reward.close()
    print("\nencoder alone (batched, no_grad):")
    for size in args.sizes:
        embed = reward_for(size, args.device).embedding
        for batch in (1, 16, 64):
            td = make_env("lap_joint", image_size=size).reset().expand(batch).clone().to(args.device)
            with torch.no_grad():
                embed(td)
                _sync(args.device)
                start = time.perf_counter()
                for _ in range(5):
                    embed(td)
                _sync(args.device)
            print(f"  {size:>4} px batch {batch:>3}: {5 * batch / (time.perf_counter() - start):8.1f} images/s")


if __name__ == "__main__":
    main()
