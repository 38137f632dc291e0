"""Env steps/s of the collector backends (``make_collector``), collection alone: what Ray actors buy before SAC.

    python benchmarks/collectors.py                                   # lap joint, distance reward, no camera
    python benchmarks/collectors.py --reward dense --reward-model docs/results/models/lap_joint  # 64 px camera on
    RAY_ADDRESS=<head>:6379 python benchmarks/collectors.py --backends ray --workers 8   # a running cluster

Each backend collects ``--frames`` env steps with a fresh SAC actor (acting, not learning) and pushes the policy's
weights after every batch, as the SAC recipe does after each round of updates. Reported apart: the time to build
the collector (processes or Ray actors starting, each importing torch and building its env), the steps/s while
collecting, and the time of one weight push. ``ray`` joins ``RAY_ADDRESS`` if set, else starts a local Ray instance
with ``--workers`` CPUs. The machine may be shared: each backend keeps its best of ``--repeats``.
"""

from __future__ import annotations

import argparse
import os
import time

import torch

from tvr_rl.rewards import RewardSpec
from tvr_rl.rl import environment_factory, make_collector, make_sac_agent


def measure(backend: str, args: argparse.Namespace) -> dict[str, float]:
    spec = (
        RewardSpec(kind=args.reward, model=args.reward_model)
        if args.reward == "dense"
        else RewardSpec(kind=args.reward)
    )
    env_fn = environment_factory("lap_joint", spec, horizon=args.horizon, reward_mode="batched")
    probe = env_fn()
    actor, _ = make_sac_agent(probe.observation_spec["observation"].shape[-1], probe.action_spec)
    probe.close()
    workers = 1 if backend == "single" else args.workers
    t0 = time.perf_counter()
    collector = make_collector(env_fn, actor, frames_per_batch=args.frames_per_batch, total_frames=args.frames,
                               backend=backend, num_workers=workers, seed=0)  # fmt: skip
    build = time.perf_counter() - t0
    frames, push, first, megabytes = 0, 0.0, None, 0.0
    t0 = time.perf_counter()
    for data in collector:
        frames += data.numel()
        megabytes = data.bytes() / 2**20  # what one batch carries from the workers (images too for reward=dense)
        if first is None:  # the first batch waits for lazily started pieces; steps/s counts the rest
            first, t0 = time.perf_counter() - t0, time.perf_counter()
            frames = 0
            continue
        t1 = time.perf_counter()
        collector.update_policy_weights_()
        push += time.perf_counter() - t1
    seconds = time.perf_counter() - t0
    collector.shutdown()
    batches = max(frames // args.frames_per_batch, 1)
    return {
        "build_s": build,
        "first_batch_s": first,
        "steps_per_s": frames / seconds,
        "push_ms": 1e3 * push / batches,
        "batch_mb": megabytes,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backends", nargs="+", default=["single", "multisync", "ray"])
    parser.add_argument("--workers", type=int, default=2, help="processes / Ray actors of the multi-* and ray backends")
    parser.add_argument("--frames", type=int, default=2400)
    parser.add_argument("--frames-per-batch", type=int, default=200)
    parser.add_argument("--horizon", type=int, default=200)
    parser.add_argument("--reward", default="distance", choices=["distance", "sparse", "dense"])
    parser.add_argument("--reward-model", default=None, help="reward=dense: a `tvr-rl train` checkpoint")
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(1)
    if "ray" in args.backends:
        import ray

        if not os.environ.get("RAY_ADDRESS"):
            ray.init(num_cpus=args.workers, include_dashboard=False, log_to_driver=False)
    print(f"lap_joint reward={args.reward}, {args.frames} env steps, batches of {args.frames_per_batch}, "
          f"{os.cpu_count()} CPUs here, load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    print(
        f"{'backend':<10} {'workers':>7} {'build s':>8} {'1st batch s':>11} {'steps/s':>8} {'push ms':>8} {'MB/batch':>8}"
    )
    for backend in args.backends:
        best = max((measure(backend, args) for _ in range(args.repeats)), key=lambda r: r["steps_per_s"])
        workers = 1 if backend == "single" else args.workers
        print(f"{backend:<10} {workers:>7} {best['build_s']:>8.1f} {best['first_batch_s']:>11.2f} "
              f"{best['steps_per_s']:>8.0f} {best['push_ms']:>8.1f} {best['batch_mb']:>8.1f}")  # fmt: skip
    if "ray" in args.backends:
        ray.shutdown()


if __name__ == "__main__":
    main()
