"""The pre-registered reward comparison: run a block of its runs, see what is complete, compute its table and figures.

    python benchmarks/comparison.py run benchmarks/comparison/lap_joint.yaml --block 0   # resumable; 2 runs at a time
    python benchmarks/comparison.py status benchmarks/comparison/lap_joint.yaml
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

from tvr_rl.analysis.comparison import Plan, Run, all_runs, block_runs, is_complete, launches, load_plan, reached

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


def run_block(plan: Plan, block: int, jobs: int) -> int:
    check_committed(plan)
    code = worktree(plan.commit)
    todo = [run for run in block_runs(plan, block) if not is_complete(plan, run, ROOT)]
    print(f"{plan.name} block {block} (seeds {plan.blocks[block]}): {len(todo)} runs to go, code at {code}", flush=True)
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="verb", required=True)
    p_run = sub.add_parser("run", help="run one block of a plan (resumable)")
    p_run.add_argument("plan")
    p_run.add_argument("--block", type=int, required=True)
    p_run.add_argument("--jobs", type=int, default=2, help="runs at a time (one core each)")
    p_status = sub.add_parser("status", help="which runs of a plan are complete")
    p_status.add_argument("plan")
    args = parser.parse_args(argv)
    plan = load_plan(args.plan)
    if args.verb == "run":
        return run_block(plan, args.block, args.jobs)
    return status(plan)


if __name__ == "__main__":
    sys.exit(main())
