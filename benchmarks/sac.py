"""The SAC recipe's training loop against a bare TorchRL SAC loop built from the same components.

    python benchmarks/sac.py                      # small: 4000 env steps, 3000 updates per measurement
    python benchmarks/sac.py --frames 20000 --repeats 3

Both sides use the same env (``make_environment``), collector, replay buffer, networks and
``SACLoss`` with the same settings and one torch thread. The bare loop is what TorchRL's docs
write: collect, extend, sample, loss, backward, step, target update. The recipe runs as a script
(``recipes/sac/sac.py``) with its logging and CSV writing; its evaluation and checkpoint time
(which the bare loop does not do) is reported apart and left out of the ratio. Target: the
recipe's frames/s >= 0.95x the bare loop's. Sides alternate and each keeps its best repeat,
because the machine may be shared.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "recipes" / "sac" / "sac.py"


def bare_loop(args: argparse.Namespace) -> dict[str, float]:
    """SAC with the recipe's components and nothing else (no logging, eval or checkpoints)."""
    from tvr_rl.rewards import RewardSpec
    from tvr_rl.rl import (
        environment_factory,
        make_collector,
        make_loss_module,
        make_optimizers,
        make_replay_buffer,
        make_sac_agent,
    )

    torch.manual_seed(0)
    env_fn = environment_factory("lap_joint", RewardSpec(kind=args.reward), horizon=args.horizon)
    probe = env_fn()
    actor, qvalue = make_sac_agent(
        probe.observation_spec["observation"].shape[-1], probe.action_spec, hidden_sizes=args.hidden
    )
    loss, target = make_loss_module(actor, qvalue, probe.action_spec)
    optimizers = make_optimizers(loss)
    probe.close()
    buffer = make_replay_buffer(buffer_size=args.frames, batch_size=args.batch_size)
    start = time.perf_counter()
    collector = make_collector(
        env_fn,
        actor,
        frames_per_batch=args.frames_per_batch,
        total_frames=args.frames,
        init_random_frames=args.init_random_frames,
    )
    collector.set_seed(0)
    frames = updates = 0
    for data in collector:
        data = data.reshape(-1)
        frames += data.numel()
        buffer.extend(data)
        if frames >= args.init_random_frames:
            for _ in range(data.numel()):
                out = loss(buffer.sample())
                total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
                for opt in optimizers.values():
                    opt.zero_grad(set_to_none=True)
                total.backward()
                for opt in optimizers.values():
                    opt.step()
                target.step()
                updates += 1
    collector.shutdown()
    seconds = time.perf_counter() - start
    return {"frames": frames, "updates": updates, "seconds": seconds}


def recipe_loop(args: argparse.Namespace, runs_dir: Path, repeat: int) -> dict[str, float]:
    """The recipe as users run it; returns its own timing (metrics/timing.json)."""
    overrides = [
        "preset=cpu",
        f"reward={args.reward}",
        f"logger.experiment=bench{repeat}",
        f"logger.runs_dir={runs_dir}",
        f"env.horizon={args.horizon}",
        f"collector.frames_per_batch={args.frames_per_batch}",
        f"collector.total_frames={args.frames}",
        f"collector.init_random_frames={args.init_random_frames}",
        f"optim.batch_size={args.batch_size}",
        f"network.hidden_sizes=[{','.join(map(str, args.hidden))}]",
        f"replay_buffer.size={args.frames}",
        f"eval.every={args.frames}",
        "eval.episodes=1",
        "eval.at_start=false",
        f"logger.log_every={args.frames_per_batch}",
        "replay_buffer.save_in_checkpoint=false",
    ]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    result = subprocess.run(
        [sys.executable, str(RECIPE), *overrides], cwd=ROOT, env=env, capture_output=True, text=True
    )
    if result.returncode:
        raise RuntimeError(f"recipe failed:\n{result.stderr[-3000:]}")
    run_dir = runs_dir / f"bench{repeat}" / "lap_joint" / args.reward / "seed_0"
    timing = json.loads((run_dir / "metrics" / "timing.json").read_text())
    return {
        "frames": timing["env_steps"],
        "updates": timing["updates"],
        "seconds": timing["loop_s"] - timing["eval_s"] - timing["checkpoint_s"],
        "eval_s": timing["eval_s"],
        "checkpoint_s": timing["checkpoint_s"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=4000, help="env steps per measurement")
    parser.add_argument("--init-random-frames", type=int, default=1000, help="random steps before updates start")
    parser.add_argument("--frames-per-batch", type=int, default=500)
    parser.add_argument("--batch-size", type=int, default=128)
    parser.add_argument("--hidden", type=int, nargs="+", default=[128, 128])
    parser.add_argument("--horizon", type=int, default=200)
    parser.add_argument("--reward", default="distance", choices=["distance", "sparse"])
    parser.add_argument("--repeats", type=int, default=2, help="measurements per side (the best is kept)")
    args = parser.parse_args()
    torch.set_num_threads(1)

    bare, recipe = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for repeat in range(args.repeats):
            bare.append(bare_loop(args))
            recipe.append(recipe_loop(args, Path(tmp), repeat))
            print(
                f"repeat {repeat}: bare {bare[-1]['frames'] / bare[-1]['seconds']:.1f} frames/s, "
                f"recipe {recipe[-1]['frames'] / recipe[-1]['seconds']:.1f} frames/s",
                flush=True,
            )
    b = min(bare, key=lambda r: r["seconds"])
    r = min(recipe, key=lambda r: r["seconds"])
    print(
        f"settings: lap_joint/{args.reward}, {args.frames} env steps ({args.init_random_frames} random), "
        f"{b['updates']} updates (utd 1), batch {args.batch_size}, hidden {args.hidden}, 1 thread, best of {args.repeats}"
    )
    print(f"{'':8s} {'frames/s':>10s} {'updates/s':>10s} {'seconds':>8s}")
    for name, m in (("bare", b), ("recipe", r)):
        print(f"{name:8s} {m['frames'] / m['seconds']:10.1f} {m['updates'] / m['seconds']:10.1f} {m['seconds']:8.2f}")
    ratio = (r["frames"] / r["seconds"]) / (b["frames"] / b["seconds"])
    print(
        f"recipe / bare frames/s: {ratio:.3f}x (target >= 0.95x); recipe eval {r['eval_s']:.2f} s and "
        f"checkpoint {r['checkpoint_s']:.2f} s excluded"
    )


if __name__ == "__main__":
    main()
