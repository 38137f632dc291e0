"""The pre-registered reward comparison: run blocks of its runs, see what is complete, compute its table and figures.

    python benchmarks/comparison.py run benchmarks/comparison/lap_joint.yaml --block 0   # resumable; 2 runs at a time
    python benchmarks/comparison.py run benchmarks/comparison/lap_joint.yaml --block 5 6 7  # blocks back to back
    python benchmarks/comparison.py status benchmarks/comparison/lap_joint.yaml
    git add $(python benchmarks/comparison.py files benchmarks/comparison/lap_joint.yaml)  # complete runs' metrics
    python benchmarks/comparison.py report benchmarks/comparison/lap_joint.yaml          # from the committed eval.csv
    python benchmarks/comparison.py guard --ref <commit>                                  # a short dense run, here vs there

``run`` checks out the plan's commit in a worktree (``$TMPDIR/tvr_rl_comparison/<commit>``) and runs the recipe there,
its run folders written into this checkout's ``runs_dir``: every run of a plan is the same code, whatever this
checkout holds now. A killed run continues from its checkpoint when the same command runs again; a complete run is
skipped. A block is the same seeds for every row on one machine: one that cannot finish on its machine is rerun whole.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tvr_rl.analysis.comparison import (
    GOALS,
    Plan,
    Run,
    RunResult,
    all_runs,
    block_runs,
    check_provenance,
    compare_rows,
    goal_check,
    is_complete,
    launches,
    load_plan,
    load_results,
    reached,
    run_metrics,
    simpler_row,
    summarize,
)

ROOT = Path(__file__).resolve().parent.parent


def git(*args: str, cwd: Path = ROOT) -> str:
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True).stdout.strip()


def check_committed(plan: Plan) -> None:
    """The plan file must be committed as it is: its runs are decided before they start."""
    rel = os.path.relpath(plan.path.resolve(), ROOT)
    if git("status", "--porcelain", "--", rel) or not git("log", "-1", "--format=%H", "--", rel):
        sys.exit(f"error: {rel} is not committed as it is; commit the plan before any of its runs")


def worktree(commit: str) -> Path:
    """A checkout of ``commit`` (made once): the code every run of the plan uses."""
    path = Path(tempfile.gettempdir()) / "tvr_rl_comparison" / commit
    if not (path / ".git").exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(["git", "worktree", "prune"], cwd=ROOT, check=True)
        subprocess.run(["git", "worktree", "add", "--detach", str(path), commit], cwd=ROOT, check=True)
    if git("rev-parse", "HEAD", cwd=path) != commit or git("status", "--porcelain", "--untracked-files=no", cwd=path):
        sys.exit(f"error: {path} is not a clean checkout of {commit}; remove it (git worktree remove --force {path})")
    return path


def launch(plan: Plan, run: Run, code: Path, log_dir: Path) -> subprocess.Popen:
    runs_dir = (ROOT / plan.runs_dir).resolve()
    command = [sys.executable, "recipes/sac/sac.py", *run.overrides, f"logger.runs_dir={runs_dir}"]
    log = open(log_dir / f"{plan.name}_{run.row}_seed_{run.seed}.log", "a")
    env = {**os.environ, "PYTHONPATH": str(code), "PYTHONUNBUFFERED": "1"}
    print(f"start {run.row} seed {run.seed}: {' '.join(command[1:])}", flush=True)
    return subprocess.Popen(command, cwd=code, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=False)


def run_blocks(plan: Plan, blocks: list[int], jobs: int) -> int:
    """Every run of ``blocks`` not complete yet, ``jobs`` at a time, block after block: the next block's first run
    starts as soon as a core is free, so no core waits for the last run of a block."""
    try:
        planned = [(block, block_runs(plan, block)) for block in blocks]
    except ValueError as err:  # a block the plan lacks, before any checkout
        print(f"error: {err}", file=sys.stderr)
        return 2
    check_committed(plan)
    code = worktree(plan.commit)
    todo = []
    for block, runs in planned:
        runs = [run for run in runs if not is_complete(plan, run, ROOT)]
        print(f"{plan.name} block {block} (seeds {plan.blocks[block]}): {len(runs)} runs to go", flush=True)
        todo += runs
    print(f"code at {code}", flush=True)
    log_dir = ROOT / "logs" / "comparison"
    log_dir.mkdir(parents=True, exist_ok=True)
    running: list[tuple[Run, subprocess.Popen]] = []
    failed = []
    while todo or running:
        while todo and len(running) < jobs:
            run = todo.pop(0)
            running.append((run, launch(plan, run, code, log_dir)))
        time.sleep(5)
        for run, proc in list(running):
            if proc.poll() is not None:
                running.remove((run, proc))
                ok = proc.returncode == 0 and is_complete(plan, run, ROOT)
                print(f"{'done' if ok else 'FAILED'} {run.row} seed {run.seed} (exit {proc.returncode})", flush=True)
                if not ok:
                    failed.append(run)
    if failed:
        print(f"{len(failed)} runs failed; rerun the same command (they continue from their checkpoints)")
    return 1 if failed else 0


def status(plan: Plan) -> int:
    """Each block's runs: complete (the commit and CPU they ran on), partial, or not started."""
    for block, seeds in enumerate(plan.blocks):
        cells = []
        for run in block_runs(plan, block):
            steps = reached(ROOT / run.run_dir)
            done = steps >= plan.total_frames
            cells.append(done)
            if not done and (ROOT / run.run_dir).exists():
                print(f"  partial: {run.run_dir} ({steps} env steps recorded)")
        cpus = {
            (launch.get("cpu"), launch.get("cpu_family"), launch.get("cpu_model_number"))
            for run in block_runs(plan, block)
            for launch in launches(ROOT / run.run_dir)
        }
        print(f"block {block} seeds {list(seeds)}: {sum(cells)}/{len(cells)} complete; CPUs {sorted(map(str, cpus))}")
    complete = sum(is_complete(plan, run, ROOT) for run in all_runs(plan))
    print(f"{plan.name}: {complete}/{len(all_runs(plan))} runs complete")
    return 0


def _ci(value, ci) -> str:
    return f"{value:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]"


def _p(entry) -> str:
    return "" if entry is None else f"{entry[0]:.2f} [{entry[1]:.2f}, {entry[2]:.2f}]"


def markdown_table(plan: Plan, table: list[dict]) -> str:
    b, r = plan.baseline, plan.reference
    steps = " | ".join(f"steps to {round(100 * t)}%" for t in plan.thresholds)
    head = (
        f"| row | runs | AUC IQM [95% CI] | AUC mean | final IQM [95% CI] | final mean | {steps} | "
        f"P(AUC > {b}) | P(final > {b}) | P(AUC > {r}) |"
    )
    lines = [head, "|" + " --- |" * (head.count("|") - 1)]
    for row in table:
        if not row["runs"]:
            lines.append(f"| {row['row']} | 0 |" + " |" * (head.count("|") - 3))
            continue
        reach = " | ".join(
            "not reached" if row[f"steps_to_{round(100 * t)}"] is None else f"{row[f'steps_to_{round(100 * t)}']:,}"
            for t in plan.thresholds
        )
        lines.append(
            f"| {row['row']} | {row['runs']} | {_ci(row['auc_iqm'], row['auc_iqm_ci'])} | {row['auc_mean']:.2f} | "
            f"{_ci(row['final_iqm'], row['final_iqm_ci'])} | {row['final_mean']:.2f} | {reach} | "
            f"{_p(row.get(f'p_auc_over_{b}'))} | {_p(row.get(f'p_final_over_{b}'))} | {_p(row.get(f'p_auc_over_{r}'))} |"
        )
    return "\n".join(lines)


def runs_table(plan: Plan, results: list[RunResult]) -> str:
    """Every run: one line per row, one column per seed, each cell ``AUC / final``; a run not complete is blank."""
    cells = {(r.row, r.seed): run_metrics(plan, r) for r in results}
    lines = ["| row | " + " | ".join(f"seed {s}" for s in plan.seeds) + " |", "|" + " --- |" * (len(plan.seeds) + 1)]
    for row in plan.rows:
        found = (cells.get((row.name, s)) for s in plan.seeds)
        lines.append(
            f"| {row.name} | "
            + " | ".join("" if m is None else f"{m['auc']:.2f} / {m['final']:.2f}" for m in found)
            + " |"
        )
    return "\n".join(lines)


def figures(plan: Plan, results: list[RunResult], out: Path, n_boot: int) -> list[Path]:
    """The mean-of-seeds IQM success curves with CI bands, the performance profiles of AUC and final success, and
    P(row > baseline) with its CI."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from tvr_rl.analysis.curves import Curve
    from tvr_rl.analysis.plot import aggregate_curve
    from tvr_rl.analysis.stats import performance_profile

    names = [row.name for row in plan.rows if any(r.row == row.name for r in results)]
    colors = dict(zip(names, plt.cm.tab10.colors, strict=False))
    paths = []
    fig, ax = plt.subplots(figsize=(8, 5))
    for name in names:
        mine = [r for r in results if r.row == name]
        curves = [Curve(plan.task, name, r.seed, r.steps, r.success, Path()) for r in mine]
        agg = aggregate_curve(curves, mine[0].steps, n_boot=n_boot, seed=names.index(name))
        ax.plot(agg["steps"], agg["value"], color=colors[name], label=f"{name} ({len(mine)})")
        ax.fill_between(agg["steps"], agg["low"], agg["high"], color=colors[name], alpha=0.15, linewidth=0)
    ax.set(xlabel="env steps", ylabel="success (IQM over seeds, 95% CI)", ylim=(-0.02, 1.02), title=plan.name)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    paths.append(out / "curves.png")
    fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)
    metrics = {
        key: {n: [run_metrics(plan, r)[key] for r in results if r.row == n] for n in names} for key in ("auc", "final")
    }
    taus = np.linspace(0, 1, 21)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, key in zip(axes, ("auc", "final"), strict=True):
        for name, (frac, lo, hi) in performance_profile(metrics[key], taus, n_boot=n_boot).items():
            ax.plot(taus, frac, color=colors[name], label=name)
            ax.fill_between(taus, lo, hi, color=colors[name], alpha=0.15, linewidth=0)
        ax.set(xlabel=f"{key} success tau", title=f"performance profile: {key}")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("fraction of runs > tau")
    axes[1].legend(fontsize=7)
    paths.append(out / "profiles.png")
    fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)
    return paths


def report(plan: Plan, out: Path | None, n_boot: int) -> int:
    """Every number and figure of the plan from the committed ``eval.csv`` files: ``summary.md``, ``summary.json``,
    ``curves.png``, ``profiles.png`` in ``out`` (default ``docs/results/<task>_sac/comparison``)."""
    import json

    results, missing = load_results(plan, ROOT)
    if not results:
        sys.exit(
            f"error: no complete run of {plan.path} yet; run a block first (python benchmarks/comparison.py run ...)"
        )
    rel = os.path.relpath(plan.path.resolve(), ROOT)
    inside = not rel.startswith("..")
    problems = check_provenance(plan, results, (git("log", "-1", "--format=%cI", "--", rel) if inside else "") or None)
    if not inside or not git("log", "-1", "--format=%H", "--", rel):
        problems.append(f"{rel} is not a committed plan of this repository")
    out = ROOT / (out or Path(f"docs/results/{plan.task}_sac/comparison"))
    out.mkdir(parents=True, exist_ok=True)
    table = summarize(plan, results, n_boot=n_boot)
    kinds = sorted({r.cpu for r in results})
    parts = [
        f"# {plan.name}: {len(results)} of {len(all_runs(plan))} runs complete" + ("" if not missing else " (PARTIAL)"),
        "",
        f"Plan `{rel}`, code at `{plan.commit}`; {plan.total_frames:,} env steps; evaluation: "
        f"{plan.eval['episodes']} episodes from reset seed {plan.eval['seed_offset']}, every {plan.eval['every']:,} steps. "
        f"AUC: mean success over the evaluations from {plan.auc_from:,} to {plan.total_frames:,}. "
        "IQM over seeds; 95% stratified-bootstrap CIs (rliable).",
        "",
        markdown_table(plan, table),
    ]
    for kind in kinds if len(kinds) > 1 else ():
        parts += [
            "",
            f"## CPU {kind}",
            "",
            markdown_table(plan, summarize(plan, [r for r in results if r.cpu == kind], n_boot=n_boot)),
        ]
    goal = GOALS.get(plan.name)
    checks = goal_check(plan, table, goal) if goal else []
    simpler = simpler_row(table, goal) if goal else None
    if checks:
        verdict = {True: "met", False: "missed", None: "not measured"}
        parts += ["", "## The goal (fixed with the plan; reported against, not tuned toward)", ""]
        parts += [f"- {c['criterion']}: {c['value']} — **{verdict[c['met']]}**" for c in checks]
        parts += [
            f"- a simpler row that does as well (AUC and final IQM >= {goal.documented}'s; of "
            f"{', '.join(goal.simpler)}): "
            + (f"**{simpler}**, which becomes the documented method" if simpler else "none")
        ]
    parts += ["", "## Every run: AUC / final success", "", runs_table(plan, results)]
    parts += ["", "CPUs: " + "; ".join(kinds)]
    if missing:
        parts += ["", f"Not complete ({len(missing)}): " + ", ".join(f"{r.row}/{r.seed}" for r in missing)]
    if problems:
        parts += ["", "PROVENANCE PROBLEMS:", *(f"- {p}" for p in problems)]
    figure_paths = figures(plan, results, out, n_boot)
    parts += ["", *(f"![{p.stem}]({p.name})" for p in figure_paths)]
    text = "\n".join(parts) + "\n"
    (out / "summary.md").write_text(text)
    (out / "summary.json").write_text(
        json.dumps(
            {
                "plan": rel,
                "table": table,
                "goal": checks,
                "simpler_row": simpler,
                "missing": [f"{r.row}/{r.seed}" for r in missing],
                "problems": problems,
            },
            indent=1,
            default=list,
        )
        + "\n"
    )
    print(text)
    return 1 if problems else 0


GUARD_OVERRIDES = (
    "preset=cpu",
    "reward=dense",
    "seed=0",
    "collector.total_frames=3000",
    "collector.init_random_frames=1000",
    "eval.every=1000",
    "eval.episodes=3",
    "collector.frames_per_batch=500",
    "logger.log_every=500",
    "logger.epoch_frames=500",
    "logger.experiment=guard",
    "logger.progress_bar=false",
)


def guard(ref: str, frames: int) -> int:
    """A short dense SAC run on this working tree and on ``ref``, on this machine; their eval and train rows
    compared value for value (timing columns left out). Exit 0 when identical."""
    ref = git("rev-parse", ref)
    scratch = Path(tempfile.mkdtemp(prefix="tvr_rl_guard_"))
    runs = {}
    for label, code in (("ref", worktree(ref)), ("here", ROOT)):
        overrides = [
            o if not o.startswith("collector.total_frames") else f"collector.total_frames={frames}"
            for o in GUARD_OVERRIDES
        ]
        command = [sys.executable, "recipes/sac/sac.py", *overrides, f"logger.runs_dir={scratch / label}"]
        env = {**os.environ, "PYTHONPATH": str(code), "PYTHONUNBUFFERED": "1"}
        print(
            f"{label}: {code} ({git('rev-parse', 'HEAD', cwd=code)[:12]}{'' if label == 'ref' else ' + working tree'})"
        )
        done = subprocess.run(command, cwd=code, env=env, capture_output=True, text=True)
        if done.returncode:
            sys.exit(f"error: the {label} run failed (exit {done.returncode}): {done.stderr.strip().splitlines()[-1:]}")
        runs[label] = scratch / label / "guard" / "lap_joint" / "dense" / "seed_0" / "metrics"
    same = True
    for name in ("eval", "train"):
        differences, rows = compare_rows(runs["ref"] / f"{name}.csv", runs["here"] / f"{name}.csv")
        same = same and not differences
        if differences:
            print(f"{name}.csv DIFFERS; first differences: {differences[:5]}")
        else:
            print(f"{name}.csv identical: {rows} rows (timing columns left out)")
    print("guard: identical" if same else "guard: CHANGED (say what changed in the commit message, or fix it)")
    return 0 if same else 1


def uncommitted(plan: Plan) -> int:
    """The files to commit of each complete run git does not track yet: ``config.yaml``, ``meta.json`` and
    ``metrics/`` (never checkpoints or Hydra's folder), one path a line, for ``git add $(... files PLAN)``."""
    tracked = set(git("ls-files", "--", plan.runs_dir).splitlines())
    for run in all_runs(plan):
        folder = run.run_dir  # relative to the checkout, as git names it
        if is_complete(plan, run, ROOT) and (folder / "metrics" / "eval.csv").as_posix() not in tracked:
            metrics = sorted(p.relative_to(ROOT) for p in (ROOT / folder / "metrics").iterdir())
            paths = [folder / "config.yaml", folder / "meta.json", *metrics]
            print("\n".join(p.as_posix() for p in paths if (ROOT / p).is_file()))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="verb", required=True)
    p_run = sub.add_parser("run", help="run blocks of a plan (resumable)")
    p_run.add_argument("plan")
    p_run.add_argument("--block", type=int, nargs="+", required=True, help="one or more blocks, run in this order")
    p_run.add_argument("--jobs", type=int, default=2, help="runs at a time (one core each)")
    p_status = sub.add_parser("status", help="which runs of a plan are complete")
    p_status.add_argument("plan")
    p_files = sub.add_parser("files", help="the files to commit of complete runs git does not track yet")
    p_files.add_argument("plan")
    p_report = sub.add_parser("report", help="every number and figure of a plan from its committed eval.csv files")
    p_report.add_argument("plan")
    p_report.add_argument("--out", type=Path, default=None, help="default: docs/results/<task>_sac/comparison")
    p_report.add_argument("--n-boot", type=int, default=2000)
    p_guard = sub.add_parser("guard", help="a short dense run here and on a reference commit, rows compared")
    p_guard.add_argument("--ref", default="HEAD", help="the reference commit (default: HEAD, i.e. uncommitted changes)")
    p_guard.add_argument("--frames", type=int, default=3000, help="env steps of each run (default: %(default)s)")
    args = parser.parse_args(argv)
    if args.verb == "guard":
        return guard(args.ref, args.frames)
    plan = load_plan(args.plan)
    if args.verb == "run":
        return run_blocks(plan, args.block, args.jobs)
    if args.verb == "report":
        return report(plan, args.out, args.n_boot)
    if args.verb == "files":
        return uncommitted(plan)
    return status(plan)


if __name__ == "__main__":
    sys.exit(main())
