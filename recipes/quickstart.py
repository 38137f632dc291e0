"""The whole pipeline on the lap joint at small scale, on a CPU: the README's main command.

    python recipes/quickstart.py [--out quickstart] [--seeds 1] [--sac-frames 10000] [--jobs 2]

Stages (each one is skipped on a rerun when its output is complete, so a killed quickstart resumes):

1. demos      tvr-rl demo: 2 expert demos to learn from; held-out experts, an inexpert and failing ones to score
2. tvfs       tvr-rl sample: the paper's TVFS (I=50, N=5, K=10) around the 2 demos
3. train      tvr-rl train: the representation (``--train-preset``, smoke by default)
4. evaluate   tvr-rl evaluate: VOC / AUROC, the paper's progress figures, off-demo rollouts (reward landscape)
5. sac        recipes/sac/sac.py: dense, distance and sparse rewards x ``--seeds`` seeds, short runs, ``--jobs`` at a time
6. plot       tvr-rl plot: final ground-truth progress and success rate vs env steps per reward, summary tables
7. report     <out>/report/index.md linking every figure and table

Everything goes under ``--out``; the SAC runs under ``<out>/runs/quickstart/``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from tvr_rl.demos.collect import record_demos
from tvr_rl.rewards.evaluate import evaluate
from tvr_rl.sampling import load_pairs_meta, sample
from tvr_rl.training import train

HERE = Path(__file__).resolve().parent
TASK = "lap_joint"
IMAGE_SIZE = 64
REWARDS = ("dense", "distance", "sparse")


def stage(name: str, done: bool) -> bool:
    """Print the stage header; True when the stage must run."""
    print(f"\n=== {name} {'(done, reused)' if done else ''}", flush=True)
    return not done


def demos_stage(out: Path) -> dict[str, Path]:
    sets = {
        "train": ("expert", 2, 0),  # the one or two demonstrations the reward is learned from
        "eval": ("expert", 5, 1000),  # held-out seeds, never seen in training
        "inexpert": ("inexpert", 1, 1000),
        "failing": ("failing", 5, 1000),
    }
    paths = {}
    for name, (policy, episodes, seed) in sets.items():
        path = out / "demos" / name
        if stage(
            f"demos/{name}: {episodes} x {policy}, seeds {seed}..{seed + episodes - 1}",
            (path / "summary.json").exists(),
        ):
            summary = record_demos(
                TASK, policy, path, episodes=episodes, seed=seed, env_options={"image_size": IMAGE_SIZE}, overwrite=True
            )
            print(json.dumps({k: summary[k] for k in ("success_rate", "mean_length", "seconds")}))
        paths[name] = path
    return paths


def run_parallel(jobs: list[tuple[list[str], Path]], n: int) -> None:
    """Run the SAC commands ``n`` at a time (one torch thread each); a job's ``done`` marker once it succeeds."""
    pending, running = list(jobs), []
    while pending or running:
        while pending and len(running) < n:
            cmd, run_dir = pending.pop(0)
            running.append((subprocess.Popen(cmd, stdout=subprocess.DEVNULL), cmd, run_dir))
        time.sleep(0.5)
        for job in list(running):
            proc, cmd, run_dir = job
            if proc.poll() is None:
                continue
            running.remove(job)
            if proc.returncode != 0:
                for other, *_ in running:
                    other.wait()
                raise subprocess.CalledProcessError(proc.returncode, cmd)
            (run_dir / "done").write_text("ok\n")
            print(f"sac done: {run_dir.relative_to(run_dir.parents[3])}", flush=True)


def dataset_done(path: Path) -> bool:
    """A complete TVFS dataset of this tvr_rl's format (an older format is resampled)."""
    try:
        load_pairs_meta(path)
    except (FileNotFoundError, ValueError):
        return False
    return (path / "summary.json").exists()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="quickstart", help="where everything goes")
    parser.add_argument("--seeds", type=int, default=1, help="SAC seeds per reward")
    parser.add_argument("--sac-frames", type=int, default=10000, help="env steps per SAC run")
    parser.add_argument("--train-preset", default="smoke", choices=["smoke", "default"], help="representation budget")
    parser.add_argument("--workers", type=int, default=1, help="TVFS worker processes")
    parser.add_argument("--jobs", type=int, default=2, help="SAC runs at a time (one core each)")
    args = parser.parse_args()
    out = Path(args.out).resolve()
    start = time.perf_counter()

    demos = demos_stage(out)

    data = out / "data"
    if stage("tvfs: I=50, N=5, K=10 around the training demos", dataset_done(data)):
        print(json.dumps(sample(demos["train"], data, workers=args.workers, overwrite=True), default=str))

    model = out / "model"
    done = (model / "checkpoint.pt").exists() and json.loads((model / "config.json").read_text()).get(
        "preset"
    ) == args.train_preset
    if stage(f"train: preset {args.train_preset}", done and (model / "done").exists()):
        result = train(data, demos["train"], model, preset=args.train_preset)
        (model / "done").write_text(f"{result.step}\n")

    reports = out / "report"
    evaluated = reports / "reward" / "metrics.json"
    if stage(
        "evaluate: held-out experts vs failing, and off-demo rollouts",
        evaluated.exists() and "offdemo_spearman" in json.loads(evaluated.read_text()),
    ):
        metrics = evaluate(model, demos["eval"], reports / "reward", failures=demos["failing"], rollouts=3)
        keys = ("voc", "corr_progress_gt", "auroc", "final_p_failure", "offdemo_spearman", "offdemo_far_high")
        print(json.dumps({k: metrics[k] for k in keys}))
    if stage("evaluate: the inexpert demo", (reports / "reward_inexpert" / "metrics.json").exists()):
        evaluate(model, demos["inexpert"], reports / "reward_inexpert", failures=demos["failing"])

    runs = out / "runs"
    jobs = []
    for reward in REWARDS:
        for seed in range(args.seeds):
            run_dir = runs / "quickstart" / TASK / reward / f"seed_{seed}"
            if not stage(f"sac: reward={reward} seed={seed}", (run_dir / "done").exists()):
                continue
            cmd = [
                sys.executable,
                str(HERE / "sac" / "sac.py"),
                "preset=quickstart",
                f"task={TASK}",
                f"reward={reward}",
                f"seed={seed}",
                "experiment=quickstart",
                f"runs_dir={runs}",
                f"collector.total_frames={args.sac_frames}",
                "progress_bar=false",  # runs share the terminal's stderr, --jobs at a time: "sac done" lines instead
            ]
            if reward == "dense":
                cmd.append(f"reward_model={model}")
            jobs.append((cmd, run_dir))
    run_parallel(jobs, args.jobs)

    if stage("plot: success rate and final ground-truth progress vs env steps", False):
        from tvr_rl.analysis import plot_runs

        plot_runs(runs / "quickstart", reports / "sac")
        plot_runs(runs / "quickstart", reports / "sac_progress", metric="progress_gt_final")
        plot_runs(runs / "quickstart", reports / "sac_progress_max", metric="progress_gt_max")

    write_report(reports, time.perf_counter() - start)
    print(f"\nreport: {reports / 'index.md'}  ({(time.perf_counter() - start) / 60:.1f} min)")
    return 0


def write_report(reports: Path, seconds: float) -> None:
    metrics = json.loads((reports / "reward" / "metrics.json").read_text())
    lines = [
        "# tvr_rl quickstart report",
        "",
        f"Lap-joint assembly at {IMAGE_SIZE} px, made by `python recipes/quickstart.py` ({seconds / 60:.1f} min for this invocation).",
        "",
        "## Reward quality (held-out expert demos vs failing ones)",
        "",
        f"- VOC (Spearman of learned progress with time, experts): {metrics['voc']:.3f}",
        f"- correlation with ground-truth progress: {metrics['corr_progress_gt']:.3f}",
        f"- AUROC of final progress, successful vs failed: {metrics['auroc']}",
        f"- final progress of the failures: {', '.join(f'{p:.2f}' for p in metrics['final_p_failure'])}",
        "",
        "![learned progress on a successful and a failed trajectory](reward/progress_success_vs_failure.png)",
        "",
        "![learned progress against the hand-crafted rewards, inexpert demo](reward_inexpert/progress_vs_handcrafted.png)",
        "",
        "## Reward quality off the demos' path (where RL explores)",
        "",
        f"{metrics['offdemo_n_states']} states visited by random, noisy-expert, away-and-back and drift rollouts from the "
        "reset distribution (fixed seeds), scored with the reward SAC uses "
        f"(novelty weight {metrics['novelty_weight']:g}; 0 would be the paper's Eq. (1) alone):",
        "",
        f"- Spearman of the learned reward with ground-truth progress: {metrics['offdemo_spearman']:.3f} "
        f"(the distance reward: {metrics['offdemo_spearman_distance']:.3f})",
        f"- share of far states (ground truth < 0.3) with a learned reward > 0.5: {metrics['offdemo_far_high']:.3f}",
        f"- share of states farther from the seat than their start that are paid more than the start: "
        f"{metrics['offdemo_away_rewarded']:.3f} (the distance reward: {metrics['offdemo_away_rewarded_distance']:.3f})",
        "",
        "![the learned reward against ground-truth progress on off-demo states](reward/reward_landscape.png)",
        "",
        "## SAC: dense vs distance vs sparse rewards",
        "",
        "Short runs (`--sac-frames` env steps each; the comparison itself is `preset=cpu`, 50k steps, "
        "docs/results/lap_joint_sac.md). Ground truth moves long before the success rate does: the best progress "
        "reached in an evaluation episode (1 = seated, 0 = no closer than the start, rotation counted), then the "
        "progress at the episode's end.",
        "",
        "![best ground-truth progress in an episode against env steps](sac_progress_max/curves.png)",
        "",
        _embedded_summary(reports / "sac_progress_max" / "summary.md"),
        "",
        "![final ground-truth progress against env steps](sac_progress/curves.png)",
        "",
        _embedded_summary(reports / "sac_progress" / "summary.md"),
        "",
        "![success rate against env steps](sac/curves.png)",
        "",
        _embedded_summary(reports / "sac" / "summary.md"),
    ]
    (reports / "index.md").write_text("\n".join(lines) + "\n")


def _embedded_summary(path: Path) -> str:
    """``tvr-rl plot``'s summary.md without its title and figure (index.md has both)."""
    if not path.exists():
        return "(no SAC summary)"
    keep = [line for line in path.read_text().splitlines() if not line.startswith(("# ", "!["))]
    return "\n".join(keep).strip()


if __name__ == "__main__":
    sys.exit(main())
