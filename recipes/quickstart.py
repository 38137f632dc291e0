"""The whole pipeline on the lap joint at small scale, on a CPU: the README's main command.

    python recipes/quickstart.py [--out quickstart] [--seeds 1] [--sac-frames 15000] [--jobs 2]

Stages (each one is skipped on a rerun when its output is complete, so a killed quickstart resumes):

1. demos      tvr-rl demo: 2 expert demos to learn from (seated goal: 5 steps past the first success); held-out
              experts, an inexpert and failing ones to score
2. tvfs       tvr-rl sample: the paper's TVFS (I=50, N=5, K=10) around the 2 demos
3. train      tvr-rl train: the representation (``--train-preset``, smoke by default)
4. evaluate   tvr-rl evaluate: VOC / AUROC, the paper's progress figures, off-demo rollouts (reward landscape), all
              of the reward SAC uses (the near-goal demo discount on, v = 2)
5. sac        recipes/sac/sac.py preset=cpu: dense, distance and sparse rewards x ``--seeds`` seeds, the first
              ``--sac-frames`` env steps of the lap-joint comparison, ``--jobs`` at a time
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

from omegaconf import OmegaConf

from tvr_rl.cli import OneLineParser, check_out, one_line
from tvr_rl.demos.collect import record_demos
from tvr_rl.evaluation.evaluate import evaluate
from tvr_rl.extras import MissingExtraError
from tvr_rl.io import FolderInUseError, shown_path
from tvr_rl.rewards import RewardSpec
from tvr_rl.sampling import load_pairs_meta, sample
from tvr_rl.training import train

HERE = Path(__file__).resolve().parent
TASK = "lap_joint"
IMAGE_SIZE = 64
REWARDS = ("dense", "distance", "sparse")
SETTLE_STEPS = 5  # the training demos' goal frame is B seated, not the first frame that counts as success (ours)
SAC_REWARD = HERE / "sac" / "reward" / "dense.yaml"  # the documented method: what SAC uses, and what is evaluated
COMMITTED_MODEL = HERE.parent / "docs" / "results" / "models" / "lap_joint_seated"
"""The reward model of the SAC comparison: the same two seated demos (seeds 0, 1), the ``default`` training preset."""


def sac_reward(model: Path) -> RewardSpec:
    """The reward SAC uses (reward/dense.yaml) on ``model``."""
    return RewardSpec(**{**OmegaConf.to_container(OmegaConf.load(SAC_REWARD)), "model": str(model)})


def stage(name: str, done: bool) -> bool:
    """Print the stage header; True when the stage must run."""
    print(f"\n=== {name} {'(done, reused)' if done else ''}", flush=True)
    return not done


def demos_stage(out: Path) -> dict[str, Path]:
    train_summary = out / "demos" / "train" / "summary.json"
    if train_summary.exists() and json.loads(train_summary.read_text()).get("settle_steps", 0) != SETTLE_STEPS:
        raise ValueError(
            f"{train_summary.parent} holds demos of an older quickstart (settle_steps != {SETTLE_STEPS}); "
            "pass a new --out, or delete that folder to redo the whole quickstart there"
        )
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
                TASK,
                policy,
                path,
                episodes=episodes,
                seed=seed,
                env_options={"image_size": IMAGE_SIZE},
                overwrite=True,
                settle_steps=SETTLE_STEPS if name == "train" else 0,
            )
            print(json.dumps({k: summary[k] for k in ("success_rate", "mean_length", "seconds")}))
        paths[name] = path
    return paths


def _end_with_parent() -> None:
    """In a SAC child, before it runs: the kernel sends it SIGTERM when this quickstart ends, even by ``kill -9``
    (Linux; elsewhere the children outlive it). The main thread starts the children and lives until the end."""
    import ctypes
    import signal

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def run_parallel(jobs: list[tuple[list[str], Path]], n: int) -> None:
    """Run the SAC commands ``n`` at a time (one torch thread each); a job's ``done`` marker once it succeeds."""
    pending, running = list(jobs), []
    while pending or running:
        while pending and len(running) < n:
            cmd, run_dir = pending.pop(0)
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, preexec_fn=_end_with_parent)
            running.append((proc, cmd, run_dir))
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


def evaluated(report: Path, model: Path, offdemo: bool = False) -> bool:
    """``tvr-rl evaluate`` wrote ``report`` for ``model`` (with the off-demo rollouts when ``offdemo``)."""
    path = report / "metrics.json"
    if not path.exists():
        return False
    metrics = json.loads(path.read_text())
    scored = Path(metrics.get("model", "")).resolve()
    return scored in (model.resolve(), (model / "checkpoint.pt").resolve()) and (
        not offdemo or "offdemo_spearman" in metrics
    )


def sac_done(run_dir: Path, frames: int, reward_model: Path) -> bool:
    """A finished SAC run of these settings; one of other settings (``--sac-frames``, ``--sac-reward-model`` changed
    since) is a one-line error, since the report would mix the two."""
    if not (run_dir / "done").exists():
        return False
    from omegaconf import OmegaConf

    cfg = OmegaConf.load(run_dir / "config.yaml")
    reward = cfg.get("reward")
    model = reward.get("model") if OmegaConf.is_dict(reward) else cfg.get("reward_model")  # older runs: flat keys
    same = cfg.collector.total_frames == frames and (model is None or Path(model).resolve() == reward_model)
    if not same:
        raise ValueError(
            f"{run_dir} was run with collector.total_frames={cfg.collector.total_frames}, "
            f"reward.model={model}, not --sac-frames {frames} and {reward_model}; pass a new --out"
        )
    return True


def dataset_done(path: Path) -> bool:
    """A complete TVFS dataset of this tvr_rl's format (an older format is resampled)."""
    try:
        load_pairs_meta(path)
    except (FileNotFoundError, ValueError):
        return False
    return (path / "summary.json").exists()


def evaluate_stage(reports: Path, model: Path, sac_model: Path, demos: dict[str, Path]) -> None:
    """``tvr-rl evaluate`` of the trained model, and of the reward SAC uses (with off-demo rollouts)."""
    keys = ("voc", "corr_progress_gt", "auroc", "final_p_failure", "offdemo_spearman", "offdemo_far_high")
    if sac_model != model.resolve() and stage(
        "evaluate: the trained model, held-out experts vs failing", evaluated(reports / "reward_trained", model)
    ):
        metrics = evaluate(model, demos["eval"], reports / "reward_trained", failures=demos["failing"])
        print(json.dumps({k: metrics[k] for k in keys[:4]}))
    if stage(
        "evaluate: the SAC reward, held-out experts vs failing, and off-demo rollouts",
        evaluated(reports / "reward", sac_model, offdemo=True),
    ):
        metrics = evaluate(
            sac_reward(sac_model), demos["eval"], reports / "reward", failures=demos["failing"], rollouts=3
        )
        print(json.dumps({k: metrics[k] for k in keys}))
    if stage("evaluate: the inexpert demo", evaluated(reports / "reward_inexpert", sac_model)):
        evaluate(sac_reward(sac_model), demos["inexpert"], reports / "reward_inexpert", failures=demos["failing"])


def sac_jobs(runs: Path, sac_model: Path, seeds: int, frames: int) -> list[tuple[list[str], Path]]:
    """The SAC runs still to do: the first ``frames`` env steps of the cpu preset, each reward, each seed."""
    jobs = []
    for reward in REWARDS:
        for seed in range(seeds):
            run_dir = runs / "quickstart" / TASK / reward / f"seed_{seed}"
            if not stage(f"sac: reward={reward} seed={seed}", sac_done(run_dir, frames, sac_model)):
                continue
            cmd = [
                sys.executable,
                str(HERE / "sac" / "sac.py"),
                "preset=cpu",
                f"task={TASK}",
                f"reward={reward}",
                f"seed={seed}",
                "logger.experiment=quickstart",
                f"logger.runs_dir={runs}",
                f"collector.total_frames={frames}",
                "logger.progress_bar=false",  # runs share the terminal's stderr, --jobs at a time: "sac done" lines
            ]
            if reward == "dense":  # the documented method (reward/dense.yaml), on the chosen model
                cmd += [f"reward.model={sac_model}"]
            jobs.append((cmd, run_dir))
    return jobs


def main() -> int:
    """Run the pipeline; a bad option or input is one line, ``quickstart.py: error: ...``, exit 2."""
    parser = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="quickstart", help="where everything goes")
    parser.add_argument("--seeds", type=int, default=1, help="SAC seeds per reward")
    parser.add_argument(
        "--sac-frames",
        type=int,
        default=15000,
        help="env steps per SAC run (>= 5000, the random steps; a multiple of 1000, the preset's batch)",
    )
    parser.add_argument("--train-preset", default="smoke", choices=["smoke", "default"], help="representation budget")
    parser.add_argument(
        "--sac-reward-model",
        default="committed",
        help="the dense SAC runs' reward model: committed (docs/results/models/lap_joint_seated, the comparison's: "
        "the same demos at the default preset), trained (the one this quickstart trains), or a checkpoint folder",
    )
    parser.add_argument("--workers", type=int, default=1, help="TVFS worker processes")
    parser.add_argument("--jobs", type=int, default=2, help="SAC runs at a time (one core each)")
    args = parser.parse_args()
    try:
        return _run(args)
    except (ValueError, OSError, MissingExtraError, FolderInUseError) as err:
        print(f"{parser.prog}: error: {one_line(err)}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    out = Path(args.out).resolve()
    start = time.perf_counter()
    for flag, value in (("--seeds", args.seeds), ("--jobs", args.jobs), ("--workers", args.workers)):
        if value < 1:
            raise ValueError(f"{flag} {value}: pass a whole number >= 1, e.g. {flag} 1")
    if args.sac_frames < 5000 or args.sac_frames % 1000:
        raise ValueError(
            f"--sac-frames {args.sac_frames}: pass a multiple of 1000 (the cpu preset's batch) of at least 5000 "
            "(its random steps before SAC), e.g. 15000"
        )
    check_out(out)
    sac_model = {"committed": COMMITTED_MODEL, "trained": out / "model"}.get(args.sac_reward_model)
    sac_model = (sac_model or Path(args.sac_reward_model)).resolve()
    if args.sac_reward_model != "trained" and not (sac_model / "checkpoint.pt").exists():
        raise ValueError(
            f"--sac-reward-model {args.sac_reward_model}: {sac_model} holds no checkpoint.pt; "
            "pass committed, trained or a folder written by tvr-rl train"
        )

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
    evaluate_stage(reports, model, sac_model, demos)
    runs = out / "runs"
    run_parallel(sac_jobs(runs, sac_model, args.seeds, args.sac_frames), args.jobs)

    if stage("plot: success rate and final ground-truth progress vs env steps", False):
        from tvr_rl.analysis import plot_runs

        plot_runs(runs / "quickstart", reports / "sac")
        plot_runs(runs / "quickstart", reports / "sac_progress", metric="progress_gt_final")
        plot_runs(runs / "quickstart", reports / "sac_progress_max", metric="progress_gt_max")

    write_report(reports, time.perf_counter() - start, sac_model, model, args.sac_frames, args.seeds)
    print(f"\nreport: {shown_path(reports / 'index.md')}  ({(time.perf_counter() - start) / 60:.1f} min)")
    return 0


def write_report(reports: Path, seconds: float, sac_model: Path, trained: Path, sac_frames: int, seeds: int) -> None:
    metrics = json.loads((reports / "reward" / "metrics.json").read_text())
    own = reports / "reward_trained" / "metrics.json"
    if sac_model == trained.resolve():
        which = f"the model this quickstart trained (`{shown_path(trained)}`)"
        trained_lines = []
    else:
        which = f"`{shown_path(sac_model)}`" + (
            " (committed: the SAC comparison's model, trained on the same two seated demos at the `default` preset)"
            if sac_model == COMMITTED_MODEL.resolve()
            else ""
        )
        m = json.loads(own.read_text())
        trained_lines = [
            "## The model this quickstart trained",
            "",
            f"`{shown_path(trained)}` (held-out experts vs failing demos): VOC {m['voc']:.3f}, AUROC {m['auroc']}, final progress "
            f"of the experts {min(m['final_p_success']):.2f}–{max(m['final_p_success']):.2f} and of the failures "
            f"{min(m['final_p_failure']):.2f}–{max(m['final_p_failure']):.2f}. The `smoke` preset (200 "
            "iterations) shows the pipeline; the SAC runs below use the comparison's model, trained on the same demos "
            "at the `default` preset (`--train-preset default --sac-reward-model trained` trains and uses that here: "
            "minutes more; docs/getting-started.md says why the smoke model is not used).",
            "",
            "![learned progress on a successful and a failed trajectory](reward_trained/progress_success_vs_failure.png)",
            "",
        ]
    lines = [
        "# tvr_rl quickstart report",
        "",
        f"Lap-joint assembly at {IMAGE_SIZE} px, made by `python recipes/quickstart.py` ({seconds / 60:.1f} min for "
        "this invocation).",
        "",
        *trained_lines,
        f"## The reward SAC uses: {which}",
        "",
        f"the documented reward, p = Eq. (1) - {metrics['discounts']} (both discounts ours); held-out expert demos "
        "vs failing ones:",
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
        "## The same reward off the demos' path (where RL explores)",
        "",
        f"{metrics['offdemo_n_states']} states visited by random, noisy-expert, away-and-back and drift rollouts from the "
        "reset distribution (fixed seeds):",
        "",
        f"- Spearman of the learned reward with ground-truth progress: {metrics['offdemo_spearman']:.3f} "
        f"(the distance reward: {metrics['offdemo_spearman_distance']:.3f})",
        f"- share of far states (ground truth < 0.3) with a learned reward > 0.5: {metrics['offdemo_far_high']:.3f}",
        f"- share of states farther from the seat than their start that are paid more than the start: "
        f"{metrics['offdemo_away_rewarded']:.3f} (the distance reward: {metrics['offdemo_away_rewarded_distance']:.3f})",
        "",
        "![the learned reward against ground-truth progress on off-demo states](reward/reward_landscape.png)",
        "",
        *_sac_section(reports, sac_frames, seeds),
    ]
    (reports / "index.md").write_text("\n".join(lines) + "\n")


def _sac_section(reports: Path, sac_frames: int, seeds: int) -> list[str]:
    """The report's SAC section: the three curves of ``tvr-rl plot`` and their tables, and what its seeds can show."""
    caveat = (
        f"{seeds} seed per reward: this shows that the pipeline runs, not which reward is better. A confidence "
        "interval over one seed is that seed's value, and P(improvement) over one pair of runs is 0, 1/2 or 1."
        if seeds == 1
        else f"{seeds} seeds per reward: the intervals are wide, and a ranking needs ten or more."
    )
    return [
        "## SAC: dense vs distance vs sparse rewards",
        "",
        f"The first {sac_frames:,} env steps of the lap-joint SAC recipe (`preset=cpu`: 5,000 random steps, then SAC; "
        "evaluated every 5,000 steps on 10 fixed episodes). The full comparison is docs/results/lap_joint_sac.md. "
        "Success comes later; what moves first is where the episodes end: the ground-truth progress at an evaluation "
        "episode's last step (1 = seated, 0 = no closer than the start, rotation counted).",
        "",
        f"**{caveat}**",
        "",
        "![final ground-truth progress against env steps](sac_progress/curves.png)",
        "",
        _embedded_summary(reports / "sac_progress" / "summary.md"),
        "",
        "![best ground-truth progress in an episode against env steps](sac_progress_max/curves.png)",
        "",
        _embedded_summary(reports / "sac_progress_max" / "summary.md"),
        "",
        "![success rate against env steps](sac/curves.png)",
        "",
        _embedded_summary(reports / "sac" / "summary.md"),
    ]


def _embedded_summary(path: Path) -> str:
    """``tvr-rl plot``'s summary.md without its title and figure (index.md has both)."""
    if not path.exists():
        return "(no SAC summary)"
    keep = [line for line in path.read_text().splitlines() if not line.startswith(("# ", "!["))]
    return "\n".join(keep).strip()


if __name__ == "__main__":
    sys.exit(main())
