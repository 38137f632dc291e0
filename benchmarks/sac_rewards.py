"""Wall time of a whole SAC run with the documented learned reward against the distance reward (lap joint, `cpu`
preset), side by side.

Each row is a pair of ``recipes/sac/sac.py`` runs launched together, as a user launches them (the preset's
networks, batch, evaluation and checkpoints, ``--frames`` env steps, the same seed, one torch thread each): the
distance reward and one dense variant. The ratio is the dense run's ``metrics/timing.json`` ``loop_s`` over its
pair's distance run, so both ran on the same cores at the same time. Rows (``--rows``):

- ``dense``: ``reward=dense``, the documented reward (float32, batched, eager);
- ``compiled``: the same with ``reward.compile=true`` (its compile time, ``reward_compile_s``, is inside ``loop_s``);
- ``bf16``: the same with ``reward.precision=bfloat16``.

Target (issue 41): a whole ``cpu``-preset dense run <= 1.15x the distance run's wall time.

    python benchmarks/sac_rewards.py [--frames 50000] [--rows dense,compiled] [--seed 0] [--keep DIR]

``--keep DIR`` keeps each run's ``config.yaml``, ``meta.json`` and ``metrics/`` under ``DIR/<row>/<reward>/``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

RECIPE = Path(__file__).resolve().parents[1] / "recipes" / "sac" / "sac.py"
ROWS = {
    "dense": [],
    "compiled": ["reward.compile=true"],
    "bf16": ["reward.precision=bfloat16"],
}


def launch(runs: Path, experiment: str, reward: str, frames: int, seed: int, extra: list[str]) -> subprocess.Popen:
    cmd = [
        sys.executable,
        str(RECIPE),
        "preset=cpu",
        "task=lap_joint",
        f"reward={reward}",
        f"seed={seed}",
        f"logger.experiment={experiment}",
        f"logger.runs_dir={runs}",
        f"collector.total_frames={frames}",
        "logger.progress_bar=false",
        *extra,
    ]
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def pair(runs: Path, row: str, frames: int, seed: int) -> dict[str, dict]:
    """The distance run and the ``row`` dense run, side by side; their ``timing.json``."""
    procs = {
        "distance": launch(runs, row, "distance", frames, seed, []),
        "dense": launch(runs, row, "dense", frames, seed, ROWS[row]),
    }
    errors = {reward: proc.communicate()[1] for reward, proc in procs.items()}
    for reward, proc in procs.items():
        if proc.returncode:
            last = errors[reward].strip().splitlines()[-1] if errors[reward].strip() else "no message"
            raise SystemExit(f"sac_rewards.py: error: the {row} pair's {reward} run failed: {last}")
    folders = {reward: runs / row / "lap_joint" / reward / f"seed_{seed}" for reward in procs}
    return {reward: json.loads((folder / "metrics" / "timing.json").read_text()) for reward, folder in folders.items()}


def keep(runs: Path, out: Path, row: str, seed: int) -> None:
    for reward in ("distance", "dense"):
        src = runs / row / "lap_joint" / reward / f"seed_{seed}"
        dst = out / row / reward
        dst.mkdir(parents=True, exist_ok=True)
        for name in ("config.yaml", "meta.json"):
            shutil.copy2(src / name, dst / name)
        shutil.copytree(src / "metrics", dst / "metrics", dirs_exist_ok=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=50000, help="env steps of each run (the cpu preset's 50000)")
    parser.add_argument("--rows", default="dense,compiled", help=f"comma-separated, of {', '.join(ROWS)}")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keep", type=Path, default=None, help="keep each run's config, meta and metrics here")
    args = parser.parse_args()
    rows = [r for r in args.rows.split(",") if r]
    bad = [r for r in rows if r not in ROWS]
    if bad or not rows:
        parser.error(f"--rows {args.rows!r}: pass names of {', '.join(ROWS)}")
    if args.frames < 1:
        parser.error(f"--frames {args.frames}: pass a whole number >= 1")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for row in rows:
            results[row] = pair(Path(tmp), row, args.frames, args.seed)
            if args.keep is not None:
                keep(Path(tmp), args.keep, row, args.seed)
    print(f"{'pair':<10}{'run':<10}{'loop s':>9}{'collect s':>11}{'train s':>9}{'eval s':>8}{'compile s':>11}")
    for row, pair_timing in results.items():
        for reward, t in pair_timing.items():
            compile_s = f"{t['reward_compile_s']:.1f}" if "reward_compile_s" in t else "-"
            print(
                f"{row:<10}{reward:<10}{t['loop_s']:>9.1f}{t['collect_s']:>11.1f}{t['train_s']:>9.1f}"
                f"{t['eval_s']:>8.1f}{compile_s:>11}"
            )
    for row, pair_timing in results.items():
        ratio = pair_timing["dense"]["loop_s"] / pair_timing["distance"]["loop_s"]
        print(f"lap_joint sac {row} / distance wall time={ratio:.2f}x (target <= 1.15x)")


if __name__ == "__main__":
    main()
