"""Wall time of the SAC recipe with the dense reward against the distance reward, in one run (lap joint, `cpu` preset).

Runs ``recipes/sac/sac.py`` as a user does, one run after the other on the same machine, with the preset's
networks, batch and evaluation but ``--frames`` env steps (default 10,000: 5,000 random, then updates), and reads
each run's ``metrics/timing.json`` (the loop alone). Rows: ``distance``; ``dense`` with ``reward_mode=batched``
(the recipe's default), the same with ``reward_precision=bfloat16`` (ours), and with ``reward_mode=step``. Target (issue "The learned reward at the env's speed"):
dense within 1.25x the wall time of distance.

    python benchmarks/sac_rewards.py --reward-model docs/results/models/lap_joint [--frames 10000]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

RECIPE = Path(__file__).resolve().parents[1] / "recipes" / "sac" / "sac.py"


def run(runs: Path, name: str, reward: str, frames: int, extra: list[str]) -> dict:
    cmd = [
        sys.executable,
        str(RECIPE),
        "preset=cpu",
        "task=lap_joint",
        f"reward={reward}",
        "logger.experiment=bench",
        f"logger.runs_dir={runs}",
        f"collector.total_frames={frames}",
        f"eval.every={frames}",
        "eval.at_start=false",
        "replay_buffer.save_in_checkpoint=false",
        *extra,
    ]
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    folder = runs / name.replace(" ", "_")
    (runs / "bench" / "lap_joint" / reward / "seed_0").rename(folder)
    return json.loads((folder / "metrics" / "timing.json").read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--reward-model", required=True, help="a tvr-rl train output for reward=dense")
    parser.add_argument("--frames", type=int, default=10000)
    parser.add_argument("--novelty", default=None, help="recon | demo (default: the recipe's)")
    parser.add_argument("--demo-weight", type=float, default=None, help="v of the near-goal demo discount (ours)")
    args = parser.parse_args()
    model = Path(args.reward_model).resolve()
    dense = [f"reward.model={model}"] + ([f"reward.novelty={args.novelty}"] if args.novelty else [])
    dense += [f"reward.demo_weight={args.demo_weight}"] if args.demo_weight is not None else []
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp)
        rows = {
            "distance": run(runs, "distance", "distance", args.frames, []),
            "dense batched": run(
                runs, "dense batched", "dense", args.frames, [*dense, "collector.reward_mode=batched"]
            ),
            "dense bf16": run(
                runs,
                "dense bf16",
                "dense",
                args.frames,
                [*dense, "collector.reward_mode=batched", "reward.precision=bfloat16"],
            ),
            "dense step": run(runs, "dense step", "dense", args.frames, [*dense, "collector.reward_mode=step"]),
        }
    base = rows["distance"]["loop_s"]
    print(f"{'run':<15}{'loop s':>9}{'collect s':>11}{'train s':>9}{'eval s':>8}{'/ distance':>12}")
    for name, t in rows.items():
        print(
            f"{name:<15}{t['loop_s']:>9.1f}{t['collect_s']:>11.1f}{t['train_s']:>9.1f}{t['eval_s']:>8.1f}"
            f"{t['loop_s'] / base:>12.2f}"
        )
    print(f"lap_joint sac dense batched bfloat16 / distance wall time={rows['dense bf16']['loop_s'] / base:.2f}")
    print(f"lap_joint sac dense batched / distance wall time={rows['dense batched']['loop_s'] / base:.2f}")


if __name__ == "__main__":
    main()
