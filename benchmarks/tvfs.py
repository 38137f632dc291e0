"""TVFS collection speed, as ratios against baselines measured in the same run.

1. TVFS (``tvr_rl.sampling.sample``, one worker, everything included: building its env, the cone
   draws, writing every unit's rows and its SHA-256) against the plain ``env.reset(set_state=True)`` + ``env.step`` loop that produces the
   same branch observations with the same actions, keeping them (stacked per branch) as any
   dataset writer must; the loop that throws them away is printed too. Target: >= 0.9x.
2. Two workers against one, end to end (this process and one worker process, forked for the lap joint
   and spawned for the door; see ``start_method``). The start-up of the worker process is also taken out
   by a differential measurement (big run minus small run). Target: >= 1.7x on 2 cores.
3. Two Ray actors (``backend="ray"``, only if ray is installed) against one process: end to end as
   ``tvr-rl sample --backend ray`` runs (it starts a local Ray instance and stops it; with ``RAY_ADDRESS``
   set it joins that cluster instead), on a Ray instance already running (the actors' start-up
   included), and without any start-up (differential, as in 2). Target: >= 1.5x end to end on 2 cores.
   Ray's and the actors' start-up (seconds each) weigh on the default ~10 s run: ``--demos 12`` is a
   ~60 s one.

Only branch pairs are counted (the demo's own transitions cost TVFS nothing but a copy).

Usage::

    python benchmarks/tvfs.py                       # 64 px camera, 2 demos of T = 200, I = 5, N = 5, K = 10
    python benchmarks/tvfs.py --no-camera --interval 10
    python benchmarks/tvfs.py --task door --demos 2 --horizon 300 --interval 25
                                                    # render-bound (~70 ms a step)
    python benchmarks/tvfs.py --demos 12            # ~60 s a run: what Ray's start-up leaves of 2 actors
    python benchmarks/tvfs.py --demos 24 --ray-only # the 1-worker baseline and the Ray line only (~5 min)
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.envs.utils import step_mdp

from tvr_rl.demos import load_demos, record_demo, save_demo
from tvr_rl.demos.policies import make_policy
from tvr_rl.envs import TASKS, make_env
from tvr_rl.sampling import load_pairs, sample, seed_state_steps


def plain_loop(env, demos, pairs, interval: int, branches: int, steps: int, keep: bool) -> float:
    """Seconds for the bare env.step loop over the same branches (same start states, same actions)."""
    t0 = time.perf_counter()
    for demo_id, demo in enumerate(demos):
        mine = pairs[(pairs["demo_id"].squeeze(-1) == demo_id) & ~pairs["is_demo"].squeeze(-1)]
        actions = mine["action"].reshape(-1, branches, steps, mine["action"].shape[-1])
        for i, start in enumerate(seed_state_steps(demo.shape[0], interval, steps)):
            for b in range(branches):
                td = env.reset(TensorDict({"sim_state": demo["sim_state"][start]}, []), set_state=True)
                kept = []
                for k in range(steps):
                    td["action"] = actions[i, b, k]
                    out = env.step(td)
                    if keep:
                        kept.append(out.exclude("sim_state", ("next", "sim_state")))
                    td = step_mdp(out)
                if keep:
                    torch.stack(kept)
    return time.perf_counter() - t0


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="lap_joint", choices=sorted(TASKS))
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--no-camera", action="store_true")
    parser.add_argument("--horizon", type=int, default=200, help="demo length T")
    parser.add_argument("--demos", type=int, default=2)
    parser.add_argument("--interval", type=int, default=5)
    parser.add_argument("--branches", type=int, default=5)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument(
        "--ray-only",
        action="store_true",
        help="only the 1-worker TVFS baseline and the Ray line (two alternated rounds, best of each): no plain loops, "
        "no process pool",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)  # what sample() uses; the same for every measurement here
    options = {"image_size": args.image_size, "camera": not args.no_camera, "horizon": args.horizon}
    opts = {"interval": args.interval, "branches": args.branches, "steps_per_branch": args.steps, "progress": False}

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        env = make_env(args.task, **options)
        for i in range(args.demos):
            env.set_seed(i)
            demo = record_demo(env, make_policy(args.task, "expert", env, i))
            meta = {"task": args.task, "env_options": env.options, "seed": i, "policy": "expert"}
            save_demo(demo, tmp / "demos" / f"demo_{i:04d}", metadata=meta)
        save_demo(demo, tmp / "small" / "demo_0000", metadata=meta)
        demos = load_demos(tmp / "demos")
        n_branch = (
            sum(len(seed_state_steps(d.shape[0], args.interval, args.steps)) for d in demos)
            * args.branches
            * args.steps
        )
        print(
            f"{args.task} {options}, {args.demos} demos of T={args.horizon}, I={args.interval}, N={args.branches}, "
            f"K={args.steps}: {n_branch} branch pairs; cpus={os.cpu_count()}, load average {os.getloadavg()[0]:.2f}"
        )

        # 1. one worker, end to end, against the plain loop (alternated, best of 2 each).
        tvfs_s, plain_s, bare_s = [], [], []
        for r in range(1 if args.ray_only else 2):
            tvfs_s.append(timed(lambda r=r: sample(tmp / "demos", tmp / f"w1_{r}", **opts, workers=1)))
            if args.ray_only:
                break
            pairs = load_pairs(tmp / "w1_0")
            plain_s.append(plain_loop(env, demos, pairs, args.interval, args.branches, args.steps, keep=True))
            bare_s.append(plain_loop(env, demos, pairs, args.interval, args.branches, args.steps, keep=False))
        tvfs = min(tvfs_s)
        env.close()
        if args.ray_only:
            print(f"TVFS, 1 worker (end to end)      : {n_branch / tvfs:7.1f} pairs/s")
        else:
            plain, bare = min(plain_s), min(bare_s)
            print(f"plain env.step loop, discarding  : {n_branch / bare:7.1f} pairs/s")
            print(f"plain env.step loop, keeping     : {n_branch / plain:7.1f} pairs/s")
            print(
                f"TVFS, 1 worker (end to end)      : {n_branch / tvfs:7.1f} pairs/s -> {plain / tvfs:.2f}x the keeping "
                f"loop (target >= 0.90x), {bare / tvfs:.2f}x the discarding one"
            )

        # 2. two workers against one.
        small = {**opts, "interval": max(args.horizon, 1)}  # one seed state: mostly start-up
        little1 = timed(lambda: sample(tmp / "small", tmp / "s1", **small, workers=1))
        if not args.ray_only:
            big = timed(lambda: sample(tmp / "demos", tmp / "w2", **opts, workers=2))
            little = timed(lambda: sample(tmp / "small", tmp / "s2", **small, workers=2))
            steady = (tvfs - little1) / max(big - little, 1e-9)
            print(
                f"TVFS, 2 workers (end to end)     : {n_branch / big:7.1f} pairs/s -> {tvfs / big:.2f}x end to end, "
                f"{steady:.2f}x without the worker start-up (target >= 1.70x)"
            )
            same = (
                json.loads((tmp / "w2" / "meta.json").read_text())["checksum"]
                == json.loads((tmp / "w1_0" / "meta.json").read_text())["checksum"]
            )
            print(f"   identical to the 1-worker dataset (checksum): {same}")

        # 3. two Ray actors against one process.
        try:
            import ray
        except ModuleNotFoundError:
            print('TVFS, 2 Ray actors                : skipped, ray is not installed (pip install -e ".[ray]")')
        else:
            ray_s = timed(lambda: sample(tmp / "demos", tmp / "r2", **opts, workers=2, backend="ray"))
            if args.ray_only:  # a second round of both, alternated (this VM's speed drifts): the best of each
                shutil.rmtree(tmp / "w1_0")
                tvfs = min(tvfs, timed(lambda: sample(tmp / "demos", tmp / "w1_0", **opts, workers=1)))
                shutil.rmtree(tmp / "r2")
                ray_s = min(ray_s, timed(lambda: sample(tmp / "demos", tmp / "r2", **opts, workers=2, backend="ray")))
                print(f"TVFS, 1 worker, best of 2 rounds : {n_branch / tvfs:7.1f} pairs/s")
            ray.init(address="local", num_cpus=2, include_dashboard=False)  # a running instance: sample() joins it
            try:
                ray_big = timed(lambda: sample(tmp / "demos", tmp / "r2b", **opts, workers=2, backend="ray"))
                ray_little = timed(lambda: sample(tmp / "small", tmp / "rs2", **small, workers=2, backend="ray"))
            finally:
                ray.shutdown()
            # The actors' start-up varies by seconds: on a run not much longer, the difference means nothing.
            work = ray_big - ray_little
            steady = f"{(tvfs - little1) / work:.2f}x" if work > 0.25 * ray_big else "n/a (a run too short: --demos 12)"
            print(
                f"TVFS, 2 Ray actors (end to end)  : {n_branch / ray_s:7.1f} pairs/s -> {tvfs / ray_s:.2f}x end to end "
                f"(target >= 1.50x), {tvfs / ray_big:.2f}x on a running Ray instance, {steady} without the start-up"
            )
            same = all(
                json.loads((tmp / name / "meta.json").read_text())["checksum"]
                == json.loads((tmp / "w1_0" / "meta.json").read_text())["checksum"]
                for name in ("r2", "r2b")
            )
            print(f"   identical to the 1-worker dataset (checksum): {same}")
        print(f"load average now {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
