"""Evaluate a SAC run's checkpoint again, as the recipe's evaluation does, and print the ``eval.csv`` row.

    python tools/reeval_checkpoint.py <run dir> --frames 100000 [--frames 95000 ...] [--stochastic SEED]

The run's own ``config.yaml`` builds the evaluation env and the agent (``recipes/sac/sac.py``'s code path:
``make_environment``, ``make_sac_agent``, ``make_loss_module``, the batched learned reward as the relabel of
``reward_mode=batched`` runs); the checkpoint's networks act deterministically on the fixed evaluation seeds
(``eval.seed_offset`` + 0 … ``eval.episodes`` - 1). The columns are ``eval.csv``'s; ``env_steps``, ``updates`` and
``episodes`` come from the checkpoint's counters, ``time_s`` is its loop time. The same checkpoint gives the same
row the run wrote at that step (the evaluation depends on nothing else), which is what this checks when both
exist, and what restores a row the run wrote but lost (docs/results/lap_joint_sac.md, ninth session).

``--stochastic SEED`` evaluates the stochastic policy instead (actions sampled as in training, torch seeded with
SEED before each checkpoint's episodes): the same episodes, the policy the run collects with, not the recipe's row.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from tvr_rl.rl.reevaluate import load_run, reevaluate  # noqa: F401  (load_run: episode_frames.py's)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a SAC run directory (config.yaml, checkpoints/)")
    parser.add_argument("--frames", type=int, action="append", required=True, help="the checkpoint's env steps")
    parser.add_argument(
        "--stochastic", type=int, metavar="SEED", help="sample the actions (torch seeded with SEED), as in training"
    )
    args = parser.parse_args()
    writer = None
    for frames in args.frames:
        row = reevaluate(args.run, frames, args.stochastic)
        if writer is None:
            writer = csv.DictWriter(sys.stdout, fieldnames=list(row))
            writer.writeheader()
        writer.writerow(row)
        sys.stdout.flush()


if __name__ == "__main__":
    main()
