"""Copy the eval.csv of complete SAC runs into one scratch experiment for ``tvr-rl plot``, cut at a budget.

    python tools/collect_runs.py <scratch> 50000 dense=cpu_50k_seated_neargoal/dense distance=cpu_50k_rerun/distance

Each ``name=<experiment>/<reward>[:<seed>,<seed>,...]`` becomes ``<scratch>/lap_joint/<name>/seed_<k>/metrics/eval.csv``
holding the run's rows up to the budget; a run that has not reached the budget is left out (and counted), so a
figure never mixes finished and unfinished runs. Runs are read from ``docs/results/lap_joint_sac/runs`` (``--runs``).

A name given more than once pools its groups into one row of the figure: the n-th repeat's seed k is written as
``seed_<100 n + k>`` (``dense=a/dense dense=b/dense``: a's seeds 0-9 and b's as 100-109), so no two runs share a folder.
"""

from __future__ import annotations

import argparse
import csv
import shutil
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="the scratch experiment to write (replaced)")
    parser.add_argument("budget", type=int, help="env steps: rows up to it, runs that reached it")
    parser.add_argument("groups", nargs="+", help="name=<experiment>/<reward>[:<seeds, comma-separated>]")
    parser.add_argument("--runs", type=Path, default=Path("docs/results/lap_joint_sac/runs"), help="the runs_dir")
    parser.add_argument("--task", default="lap_joint")
    args = parser.parse_args()
    shutil.rmtree(args.out, ignore_errors=True)
    repeats: dict[str, int] = {}
    for group in args.groups:
        name, _, spec = group.partition("=")
        offset = 100 * repeats.get(name, 0)
        repeats[name] = repeats.get(name, 0) + 1
        path, _, seeds = spec.partition(":")
        experiment, reward = path.split("/")
        source = args.runs / experiment / args.task / reward
        if not source.is_dir():
            raise SystemExit(f"{group}: {source} is not a directory; name=<experiment>/<reward> under {args.runs}")
        dirs = [source / f"seed_{s}" for s in seeds.split(",")] if seeds else sorted(source.glob("seed_*"))
        kept = short = 0
        for run in dirs:
            eval_csv = run / "metrics" / "eval.csv"
            if not eval_csv.exists():
                continue
            rows = list(csv.reader(eval_csv.open()))
            rows = [rows[0]] + [row for row in rows[1:] if int(row[0]) <= args.budget]
            if len(rows) < 2 or int(rows[-1][0]) < args.budget:
                short += 1
                continue
            seed = int(run.name.removeprefix("seed_")) + offset
            out = args.out / args.task / name / f"seed_{seed}" / "metrics"
            out.mkdir(parents=True)
            with (out / "eval.csv").open("w", newline="") as f:
                csv.writer(f).writerows(rows)
            kept += 1
        pooled = f" (pooled, seeds + {offset})" if offset else ""
        print(
            f"{name}: {kept} runs of {experiment}/{reward} reaching {args.budget} env steps ({short} short of it){pooled}"
        )


if __name__ == "__main__":
    main()
