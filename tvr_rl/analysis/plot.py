"""``plot_runs``: learning curves per reward with bootstrap CIs over seeds, and a summary of the comparison.

Rules (also written into ``summary.md``):

* every run is linearly interpolated onto the union of all runs' evaluation steps, from its first
  to its own last point (never extrapolated);
* at each step the aggregate (IQM or mean) and its percentile-bootstrap CI use the seeds that
  have reached it — at least ``min_seeds`` (default 1); where fewer than all seeds contribute
  (runs of different lengths or still running) the curve is drawn dashed;
* final performance is each run's mean over its last ``final_window`` evaluations, aggregated over seeds;
* "steps to X%" is the first grid step where the aggregate curve reaches X (else "not reached");
* "median seed to X%" is the median over seeds of each run's first evaluation at or above X (a run that never
  reaches it counts as never: "not reached" when half the seeds or more have not);
* P(dense > baseline) compares final performances over all seed pairs (ties 1/2), with a
  bootstrap CI resampling the seeds of both sides.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from tvr_rl.analysis.curves import Curve, common_grid, final_value, load_curves, on_grid
from tvr_rl.analysis.stats import aggregate_fn, bootstrap_ci, probability_of_improvement_ci

REWARD_ORDER = ("dense", "distance", "sparse")
REWARD_COLORS = {"dense": "tab:blue", "distance": "tab:orange", "sparse": "tab:green"}
OTHER_COLORS = ("tab:purple", "tab:red", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")
"""Colours of other reward names (variants such as ``dense_seated``), in order of appearance: never one of the
three rewards' own."""


def _ordered(rewards) -> list[str]:
    return sorted(rewards, key=lambda r: (REWARD_ORDER.index(r) if r in REWARD_ORDER else len(REWARD_ORDER), r))


def aggregate_curve(
    curves: list[Curve],
    grid: np.ndarray,
    *,
    aggregate: str = "iqm",
    n_boot: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
    min_seeds: int = 1,
) -> dict[str, np.ndarray]:
    """Aggregate and CI of ``curves`` at each ``grid`` step; NaN where fewer than ``min_seeds`` runs reach it.

    Returns ``{"steps", "value", "low", "high", "seeds"}`` arrays of the grid's length.
    """
    fn = aggregate_fn(aggregate)
    table = np.stack([on_grid(c, grid) for c in curves])  # [seeds, grid]
    rng = np.random.default_rng(seed)
    value, low, high = (np.full(grid.shape, np.nan) for _ in range(3))
    present = ~np.isnan(table)
    count = present.sum(axis=0)
    # the steps that the same runs reach are bootstrapped together, their runs resampled as whole curves
    for pattern in sorted({tuple(present[:, j]) for j in range(grid.size)}, reverse=True):
        rows = np.array(pattern)
        cols = np.nonzero((present == rows[:, None]).all(axis=0))[0]
        if rows.sum() < max(min_seeds, 1):
            continue
        block = table[np.ix_(rows, cols)]
        value[cols] = fn(block, axis=0)
        low[cols], high[cols] = bootstrap_ci(block, fn, n_boot=n_boot, confidence=confidence, rng=rng)
    return {"steps": grid, "value": value, "low": low, "high": high, "seeds": count}


def steps_to_reach(curve: dict[str, np.ndarray], threshold: float) -> int | None:
    """The first grid step where the aggregate reaches ``threshold`` (None: not reached)."""
    hit = np.nonzero(np.nan_to_num(curve["value"], nan=-np.inf) >= threshold)[0]
    return int(curve["steps"][hit[0]]) if hit.size else None


def seed_steps_to_reach(curves: list[Curve], threshold: float) -> float | None:
    """The median over ``curves`` of each run's first evaluation step at or above ``threshold`` (None: the median
    run has not reached it)."""
    firsts = []
    for c in curves:
        hit = np.nonzero(np.nan_to_num(c.values, nan=-np.inf) >= threshold)[0]
        firsts.append(float(c.env_steps[hit[0]]) if hit.size else np.inf)
    median = float(np.median(firsts))
    return None if not np.isfinite(median) else median


def _fmt_steps(value: int | None) -> str:
    return "not reached" if value is None else f"{int(value):,}"


def plot_runs(
    experiment_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    metric: str = "success_rate",
    aggregate: str = "iqm",
    seed: int = 0,
    n_boot: int = 2000,
    confidence: float = 0.95,
    thresholds: tuple[float, ...] = (0.5, 0.8),
    final_window: int = 1,
    min_seeds: int = 1,
    reference: str = "dense",
) -> dict:
    """Plot ``metric`` vs env steps per reward (one panel per task) and summarise the comparison.

    Args:
        experiment_dir: ``RUNS_DIR/EXPERIMENT`` holding ``<task>/<reward>/seed_<k>/metrics/eval.csv``.
        out_dir: where ``curves.png``, ``summary.md`` and ``summary.csv`` go (created).
        metric: an eval column (``success_rate``; ``progress_gt_final`` ...). Compare runs on a
            ground-truth metric, never on their own reward's scale.
        aggregate: ``iqm`` (interquartile mean, robust) or ``mean`` over seeds.
        seed: seed of every bootstrap (the same inputs give the same CIs).
        n_boot, confidence: bootstrap resamples and CI level.
        thresholds: levels of the "env steps to reach" columns.
        final_window: evaluations averaged for a run's final performance.
        min_seeds: seeds a grid step needs to be aggregated.
        reference: the reward compared with each other one by P(reference > other).

    Returns:
        ``{"curves_png", "summary_md", "summary_csv"}`` paths, ``"rows"`` (the CSV rows as dicts) and
        ``"improvement"`` ``{task: {baseline: (p, low, high)}}``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = load_curves(experiment_dir, metric)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tasks = sorted({c.task for c in curves})
    rng = np.random.default_rng(seed)  # one stream, drawn in a fixed order: the same inputs give the same CIs
    stats = {"aggregate": aggregate, "n_boot": n_boot, "confidence": confidence}
    rows: list[dict] = []
    improvement: dict[str, dict[str, tuple[float, float, float]]] = {}

    fig, axes = plt.subplots(1, len(tasks), figsize=(5.5 * len(tasks), 4), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        task_curves = [c for c in curves if c.task == task]
        task_rows, finals = _plot_task(
            ax, task_curves, rng, thresholds=thresholds, final_window=final_window, min_seeds=min_seeds, **stats
        )
        improvement[task] = _compare_with_reference(task_rows, finals, reference, rng, n_boot, confidence)
        rows += task_rows
        _label_panel(ax, task, metric, aggregate, confidence)
    fig.tight_layout()
    png = out / "curves.png"
    fig.savefig(png, dpi=120)
    plt.close(fig)

    csv_path = _write_summary_csv(rows, out / "summary.csv")
    md = out / "summary.md"
    md.write_text(
        _markdown(
            rows,
            improvement,
            metric=metric,
            aggregate=aggregate,
            confidence=confidence,
            thresholds=thresholds,
            final_window=final_window,
            reference=reference,
            experiment_dir=Path(experiment_dir),
            seed=seed,
            n_boot=n_boot,
        )
        + _per_run_markdown(curves, metric)
    )
    return {"curves_png": png, "summary_md": md, "summary_csv": csv_path, "rows": rows, "improvement": improvement}


def _plot_task(
    ax,
    task_curves: list[Curve],
    rng: np.random.Generator,
    *,
    aggregate: str,
    n_boot: int,
    confidence: float,
    thresholds: tuple[float, ...],
    final_window: int,
    min_seeds: int,
) -> tuple[list[dict], dict[str, np.ndarray]]:
    """One task's panel: per reward, the aggregate curve (solid where every seed reached the step, dashed where not)
    with its CI band; returns the task's summary rows and each reward's final values per seed."""
    fn = aggregate_fn(aggregate)
    grid = common_grid(task_curves)
    rows: list[dict] = []
    finals: dict[str, np.ndarray] = {}
    others = iter(OTHER_COLORS * 4)
    for reward in _ordered({c.reward for c in task_curves}):
        group = sorted((c for c in task_curves if c.reward == reward), key=lambda c: c.seed)
        agg = aggregate_curve(
            group,
            grid,
            aggregate=aggregate,
            n_boot=n_boot,
            confidence=confidence,
            seed=int(rng.integers(2**31)),
            min_seeds=min_seeds,
        )
        color = REWARD_COLORS.get(reward) or next(others, None)
        full = agg["seeds"] == len(group)
        solid = np.where(full, agg["value"], np.nan)
        ax.plot(grid, solid, color=color, label=f"{reward} ({len(group)} seeds)")
        ax.plot(grid, agg["value"], color=color, linestyle="--", linewidth=1.0)  # includes the partial part
        ax.fill_between(grid, agg["low"], agg["high"], color=color, alpha=0.2, linewidth=0)
        finals[reward] = np.array([final_value(c, final_window) for c in group])
        lo, hi = bootstrap_ci(finals[reward], fn, n_boot=n_boot, confidence=confidence, rng=rng)
        row = {
            "task": group[0].task,
            "reward": reward,
            "seeds": len(group),
            "env_steps_min": int(min(c.env_steps[-1] for c in group)),
            "env_steps_max": int(max(c.env_steps[-1] for c in group)),
            f"final_{aggregate}": fn(finals[reward]),
            "final_ci_low": lo,
            "final_ci_high": hi,
        }
        for t in thresholds:
            row[f"steps_to_{round(100 * t)}"] = steps_to_reach(agg, t)
        for t in thresholds:
            row[f"median_seed_steps_to_{round(100 * t)}"] = seed_steps_to_reach(group, t)
        rows.append(row)
    return rows, finals


def _compare_with_reference(
    task_rows: list[dict],
    finals: dict[str, np.ndarray],
    reference: str,
    rng: np.random.Generator,
    n_boot: int,
    confidence: float,
) -> dict[str, tuple[float, float, float]]:
    """P(``reference`` > other) on one task's final values, with its bootstrap CI, for every other reward of
    ``finals`` (none without ``reference`` runs), drawn from ``rng`` in ``finals``' order; writes it into the
    ``p_<reference>_better``, ``p_ci_low`` and ``p_ci_high`` columns of ``task_rows`` (None where not compared)."""
    improvement: dict[str, tuple[float, float, float]] = {}
    if reference in finals:
        for other in finals:
            if other != reference:
                improvement[other] = probability_of_improvement_ci(
                    finals[reference], finals[other], n_boot=n_boot, confidence=confidence, rng=rng
                )
    for row in task_rows:
        p = improvement.get(row["reward"])
        row[f"p_{reference}_better"], row["p_ci_low"], row["p_ci_high"] = p if p else (None, None, None)
    return improvement


def _label_panel(ax, task: str, metric: str, aggregate: str, confidence: float) -> None:
    """Title, axis labels, grid and legend of one task's panel (y from -0.02 to 1.02 for ``success_rate``)."""
    ax.set_title(task)
    ax.set_xlabel("env steps")
    ax.set_ylabel(f"{metric} ({aggregate}, {round(100 * confidence)}% CI)")
    if metric == "success_rate":
        ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def _per_run_markdown(curves: list[Curve], metric: str) -> str:
    """Every run: its last evaluation step, its final value and its best (the first step that reached it)."""
    lines = [
        "",
        f"Every run ({metric}):",
        "",
        "| task | reward | seed | last evaluation | final | best | first reached at |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in sorted(
        curves,
        key=lambda c: (c.task, REWARD_ORDER.index(c.reward) if c.reward in REWARD_ORDER else 9, c.reward, c.seed),
    ):
        values = np.nan_to_num(c.values, nan=-np.inf)
        best = int(np.argmax(values))
        lines.append(
            f"| {c.task} | {c.reward} | {c.seed} | {int(c.env_steps[-1]):,} | {c.values[-1]:.3f} | {c.values[best]:.3f} | "
            f"{int(c.env_steps[best]):,} |"
        )
    return "\n".join(lines) + "\n"


def _write_summary_csv(rows: list[dict], path: Path) -> Path:
    """``summary.csv``: one row per (task, reward), empty cells for None."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows({k: ("" if v is None else v) for k, v in row.items()} for row in rows)
    return path


def _markdown(
    rows,
    improvement,
    *,
    metric,
    aggregate,
    confidence,
    thresholds,
    final_window,
    reference,
    experiment_dir,
    seed,
    n_boot,
) -> str:
    pct = round(100 * confidence)
    lines = [
        f"# {experiment_dir.name}: {metric}",
        "",
        "![curves](curves.png)",
        "",
        f"Final {metric} ({aggregate} over seeds of each run's last {final_window} evaluation(s), {pct}% bootstrap CI):",
        "",
        "| task | reward | seeds | env steps (min–max) | final | CI | "
        + " | ".join(f"steps to {round(100 * t)}%" for t in thresholds)
        + " | "
        + " | ".join(f"median seed to {round(100 * t)}%" for t in thresholds)
        + " |",
        "|---|---|---|---|---|---|" + "---|" * (2 * len(thresholds)),
    ]
    for r in rows:
        keys = [f"steps_to_{round(100 * t)}" for t in thresholds]
        keys += [f"median_seed_steps_to_{round(100 * t)}" for t in thresholds]
        steps = " | ".join(_fmt_steps(r[k]) for k in keys)
        lines.append(
            f"| {r['task']} | {r['reward']} | {r['seeds']} | {r['env_steps_min']:,}–{r['env_steps_max']:,} | "
            f"{r[f'final_{aggregate}']:.3f} | [{r['final_ci_low']:.3f}, {r['final_ci_high']:.3f}] | {steps} |"
        )
    lines += ["", f"Probability of improvement P({reference} > baseline) on final {metric} ({pct}% bootstrap CI):", ""]
    lines += ["| task | baseline | P | CI |", "|---|---|---|---|"]
    for task, pairs in improvement.items():
        for other, (p, lo, hi) in pairs.items():
            lines.append(f"| {task} | {other} | {p:.3f} | [{lo:.3f}, {hi:.3f}] |")
    if not any(improvement.values()):
        lines.append(f"| – | – | no {reference!r} runs (or no baseline) | – |")
    fewest = min(r["seeds"] for r in rows)
    if fewest < 5:
        lines += [
            "",
            f"**A reward here has {fewest} seed{'s' if fewest > 1 else ''}: too few to rank the rewards.** "
            + (
                "A CI over one seed is that seed's value; P over one pair of runs is 0, 1/2 or 1."
                if fewest == 1
                else "The CIs are wide and move with each added seed; a ranking needs ten or more."
            ),
        ]
    lines += [
        "",
        "How these numbers are made: each run is interpolated linearly onto the union of all runs' evaluation "
        "steps, up to its own last point (never extrapolated); each step is aggregated over the seeds that reached "
        "it (dashed where not all have); steps to X% is the first step where the aggregate curve reaches X; "
        "median seed to X% is the median over seeds of each run's first evaluation at or above X; "
        f"P(X > Y) counts seed pairs with ties as 1/2. Bootstrap: {n_boot} resamples of seeds, seed {seed}.",
        "",
    ]
    return "\n".join(lines)
