"""Expert demos plus random-action episodes from the reset distribution, in one demo folder.

The experiment "TVFS from the reset distribution too" of docs/results/reward_quality.md: the folder is used as
TVFS roots only (``tvr-rl sample --demos OUT``); the reward's anchors still come from the expert demos alone.

    python tools/exploration_demos.py OUT N STEPS

copies ``demos/lap_joint/demo_*`` into OUT, then records N episodes of STEPS uniform random actions; episode i
resets with seed 50000 + i (no ground truth is used: the env's own reset distribution and random actions).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import torch

from tvr_rl.demos.storage import record_demo, save_demo
from tvr_rl.envs import make_env

SEED_OFFSET = 50_000


class RandomActions:
    """Uniform random actions in [-1, 1]^6, from a generator of its own."""

    def __init__(self, seed: int):
        self.rng = np.random.default_rng([seed, 11])

    def __call__(self, td):
        td.set("action", torch.as_tensor(self.rng.uniform(-1, 1, 6), dtype=torch.float32))
        return td


def main(out: Path, episodes: int, steps: int) -> None:
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    experts = sorted(Path("demos/lap_joint").glob("demo_*"))
    for demo in experts:
        shutil.copytree(demo, out / demo.name)
    env = make_env("lap_joint", image_size=64, horizon=steps, terminate_on_success=True)
    for i in range(episodes):
        seed = SEED_OFFSET + i
        env.set_seed(seed)
        demo = record_demo(env, RandomActions(seed))
        metadata = {"task": "lap_joint", "env_options": env.options, "seed": seed, "policy": "random_actions"}
        save_demo(demo, out / f"demo_{len(experts) + i:04d}", metadata=metadata)
    env.close()


if __name__ == "__main__":
    main(Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]))
