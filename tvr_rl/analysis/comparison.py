"""A pre-registered comparison: its plan (rows, seeds, budget, evaluation episodes, metrics, the code's commit), the
runs it asks for, and what is complete.

The plan is a YAML file committed before any of its runs (``benchmarks/comparison/<task>.yaml``); every run checks out
the plan's ``commit``. ``python benchmarks/comparison.py run|status|report|guard`` drives it.

    plan = load_plan("benchmarks/comparison/lap_joint.yaml")
    for run in block_runs(plan, 0):
        print(run.row, run.seed, run.overrides)
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

PLAN_KEYS = (
    "name task commit preset total_frames eval seeds block_size experiment runs_dir baseline reference auc_from "
    "thresholds rows question overrides"
).split()
OPTIONAL_KEYS = ("question", "overrides")
EVAL_KEYS = ("every", "episodes", "seed_offset")


@dataclass(frozen=True)
class Row:
    """One row: its name (the run folder's reward name) and the recipe overrides that make it."""

    name: str
    overrides: tuple[str, ...]
    about: str = ""


@dataclass(frozen=True)
class Plan:
    """A comparison fixed before its runs (see the module docstring); ``path`` is the plan file."""

    path: Path
    name: str
    task: str
    commit: str
    preset: str
    total_frames: int
    eval: dict
    seeds: tuple[int, ...]
    block_size: int
    experiment: str
    runs_dir: str
    baseline: str
    reference: str
    auc_from: int
    thresholds: tuple[float, ...]
    rows: tuple[Row, ...]
    question: str = ""
    overrides: tuple[str, ...] = ()  # recipe overrides of every row (after the preset, before the row's own)

    @property
    def blocks(self) -> list[tuple[int, ...]]:
        """The seed blocks: a block is the same seeds for every row, run on one machine."""
        return [self.seeds[i : i + self.block_size] for i in range(0, len(self.seeds), self.block_size)]

    def row(self, name: str) -> Row:
        return next(r for r in self.rows if r.name == name)


@dataclass(frozen=True)
class Run:
    """One (row, seed) of a plan: the recipe's overrides and its run folder, relative to the checkout."""

    row: str
    seed: int
    overrides: tuple[str, ...] = field(default=())
    run_dir: Path = Path()


def _fail(path, message: str):
    raise ValueError(f"{path}: {message}")


def load_plan(path: str | os.PathLike) -> Plan:
    """Read and check a plan file; each bad value is a one-line error naming the file and the key."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} is not a file; the plans are benchmarks/comparison/<task>.yaml")
    raw = yaml.safe_load(path.read_text()) or {}
    unknown = sorted(set(raw) - set(PLAN_KEYS))
    missing = sorted(set(PLAN_KEYS) - set(raw) - set(OPTIONAL_KEYS))
    if unknown or missing:
        _fail(path, f"unknown keys {unknown}, missing keys {missing}; the keys are {PLAN_KEYS}")
    if not (isinstance(raw["commit"], str) and len(raw["commit"]) == 40):
        _fail(path, f"commit={raw['commit']!r} must be the 40-hex commit the runs check out")
    if sorted(raw["eval"]) != sorted(EVAL_KEYS):
        _fail(path, f"eval={raw['eval']} must set exactly {EVAL_KEYS}")
    seeds = tuple(int(s) for s in raw["seeds"])
    if len(set(seeds)) != len(seeds) or min(seeds) < 0:
        _fail(path, f"seeds={list(seeds)} must be distinct and >= 0")
    rows = []
    for entry in raw["rows"]:
        if set(entry) - {"name", "overrides", "about"} or "name" not in entry:
            _fail(path, f"row {entry} takes name, overrides, about")
        rows.append(Row(str(entry["name"]), tuple(str(o) for o in entry.get("overrides", ())), entry.get("about", "")))
    names = [r.name for r in rows]
    if len(set(names)) != len(names):
        _fail(path, f"row names {names} must be distinct")
    for key in ("baseline", "reference"):
        if raw[key] not in names:
            _fail(path, f"{key}={raw[key]!r} is not a row; the rows are {names}")
    return Plan(
        path=path,
        **{k: raw[k] for k in ("name", "task", "commit", "preset", "experiment", "runs_dir", "baseline", "reference")},
        total_frames=int(raw["total_frames"]),
        eval={k: int(raw["eval"][k]) for k in EVAL_KEYS},
        seeds=seeds,
        block_size=int(raw["block_size"]),
        auc_from=int(raw["auc_from"]),
        thresholds=tuple(float(t) for t in raw["thresholds"]),
        rows=tuple(rows),
        question=str(raw.get("question", "")).strip(),
        overrides=tuple(str(o) for o in raw.get("overrides") or ()),
    )


def run_of(plan: Plan, row: Row, seed: int) -> Run:
    """The recipe overrides of one (row, seed): the plan's preset, task and ``overrides``, then the row's, then its
    name, seed, budget and evaluation."""
    overrides = (
        f"preset={plan.preset}",
        f"task={plan.task}",
        *plan.overrides,
        *row.overrides,
        f"reward.name={row.name}",
        f"seed={seed}",
        f"collector.total_frames={plan.total_frames}",
        *(f"eval.{k}={v}" for k, v in plan.eval.items()),
        f"logger.experiment={plan.experiment}",
        "logger.progress_bar=false",
        "checkpoint.resume=true",
    )
    run_dir = Path(plan.runs_dir) / plan.experiment / plan.task / row.name / f"seed_{seed}"
    return Run(row.name, seed, overrides, run_dir)


def block_runs(plan: Plan, block: int) -> list[Run]:
    """Every run of one block, seed by seed, each seed's rows in the plan's order."""
    if not 0 <= block < len(plan.blocks):
        raise ValueError(f"block={block} is not a block of {plan.path}; the blocks are 0..{len(plan.blocks) - 1}")
    return [run_of(plan, row, seed) for seed in plan.blocks[block] for row in plan.rows]


def all_runs(plan: Plan) -> list[Run]:
    return [run for block in range(len(plan.blocks)) for run in block_runs(plan, block)]


def reached(run_dir: str | os.PathLike) -> int:
    """The env steps a finished launch of the run recorded (``metrics/timing.json``), 0 if none."""
    timing = Path(run_dir) / "metrics" / "timing.json"
    if not timing.is_file():
        return 0
    return int(json.loads(timing.read_text()).get("env_steps", 0))


def is_complete(plan: Plan, run: Run, root: str | os.PathLike = ".") -> bool:
    return reached(Path(root) / run.run_dir) >= plan.total_frames


def launches(run_dir: str | os.PathLike) -> list[dict]:
    """The run's launches as ``meta.json`` records them (commit, CPU, start time of each)."""
    meta = Path(run_dir) / "meta.json"
    return json.loads(meta.read_text()).get("launches", []) if meta.is_file() else []


@dataclass(frozen=True)
class RunResult:
    """One complete run's success curve and where it ran."""

    row: str
    seed: int
    steps: np.ndarray
    success: np.ndarray
    cpu: str
    commits: tuple[str, ...]
    started: tuple[str, ...]


def cpu_label(launch: dict) -> str:
    """The CPU kind of a launch: model name, family and model number (two machines that print the same model name
    can still round differently)."""
    return f"{launch.get('cpu')} (family {launch.get('cpu_family')}, model {launch.get('cpu_model_number')})"


def load_results(plan: Plan, root: str | os.PathLike = ".") -> tuple[list[RunResult], list[Run]]:
    """The complete runs' results, and the runs not complete yet."""
    from tvr_rl.analysis.curves import read_csv_column

    done, missing = [], []
    for run in all_runs(plan):
        path = Path(root) / run.run_dir
        if not is_complete(plan, run, root):
            missing.append(run)
            continue
        steps, success = read_csv_column(path / "metrics" / "eval.csv", "success_rate", finite=True)
        keep = steps <= plan.total_frames  # a run extended past the budget is read up to it
        steps, success = steps[keep], success[keep]
        runs = launches(path)
        cpus = {cpu_label(launch) for launch in runs}
        done.append(
            RunResult(
                run.row,
                run.seed,
                steps,
                success,
                " / ".join(sorted(cpus)),
                tuple(launch.get("git_commit") for launch in runs),
                tuple(launch.get("started") for launch in runs),
            )
        )
    return done, missing


def run_metrics(plan: Plan, result: RunResult) -> dict[str, float]:
    """The plan's per-run metrics: ``auc`` (mean success over the evaluations from ``auc_from`` to the budget) and
    ``final`` (success at the budget)."""
    window = (result.steps >= plan.auc_from) & (result.steps <= plan.total_frames)
    at_end = result.steps == plan.total_frames
    if not window.any() or not at_end.any():
        raise ValueError(f"{result.row} seed {result.seed}: no evaluation at {plan.auc_from}..{plan.total_frames}")
    return {"auc": float(np.mean(result.success[window])), "final": float(result.success[at_end][0])}


def mean_curve_steps(plan: Plan, results: list[RunResult], threshold: float) -> int | None:
    """The first evaluation step where the row's mean success curve reaches ``threshold`` (None: never)."""
    steps = results[0].steps
    if any(not np.array_equal(r.steps, steps) for r in results):
        raise ValueError(f"the runs of {results[0].row} were evaluated at different steps; the plan fixes them")
    from tvr_rl.analysis.plot import steps_to_reach

    return steps_to_reach({"steps": steps, "value": np.mean([r.success for r in results], axis=0)}, threshold)


def check_provenance(plan: Plan, results: list[RunResult], plan_committed: str | None) -> list[str]:
    """What breaks the plan's rules: a launch on another commit, or one started before the plan was committed."""
    problems = []
    for r in results:
        if set(r.commits) != {plan.commit}:
            problems.append(f"{r.row} seed {r.seed} ran on {sorted(set(map(str, r.commits)))}, not {plan.commit}")
        if plan_committed and any(s is not None and _utc(s) < _utc(plan_committed) for s in r.started):
            problems.append(f"{r.row} seed {r.seed} started before the plan was committed ({plan_committed})")
    return problems


def _utc(stamp: str):
    from datetime import datetime

    return datetime.fromisoformat(stamp.replace("+0000", "+00:00"))


def summarize(plan: Plan, results: list[RunResult], *, n_boot: int = 2000, seed: int = 0) -> list[dict]:
    """One table row per plan row (in the plan's order) of its complete runs: IQM and mean of ``auc`` and ``final``
    with stratified-bootstrap 95% CIs, steps to each threshold of the mean curve, and P(row > baseline) and
    P(row > reference) of both metrics with their CIs (rliable, through :mod:`tvr_rl.analysis.stats`)."""
    from tvr_rl.analysis.stats import bootstrap_ci, iqm, mean, probability_of_improvement_ci

    metrics = {row.name: {"auc": [], "final": []} for row in plan.rows}
    for r in results:
        for key, value in run_metrics(plan, r).items():
            metrics[r.row][key].append(value)
    table = []
    for i, row in enumerate(plan.rows):
        mine = [r for r in results if r.row == row.name]
        out: dict = {"row": row.name, "runs": len(mine), "seeds": [r.seed for r in mine]}
        if not mine:
            table.append(out)
            continue
        for key in ("auc", "final"):
            values = metrics[row.name][key]
            out[f"{key}_iqm"] = iqm(values)
            out[f"{key}_iqm_ci"] = bootstrap_ci(values, iqm, n_boot=n_boot, rng=seed + i)
            out[f"{key}_mean"] = mean(values)
            for other in (plan.baseline, plan.reference):
                theirs = metrics[other][key]
                if other != row.name and theirs:
                    p, lo, hi = probability_of_improvement_ci(values, theirs, n_boot=n_boot, rng=seed + i)
                    out[f"p_{key}_over_{other}"] = (p, lo, hi)
        for t in plan.thresholds:
            out[f"steps_to_{round(100 * t)}"] = mean_curve_steps(plan, mine, t)
        table.append(out)
    return table


@dataclass(frozen=True)
class Goal:
    """What a comparison's documented row aims at, reported against and never tuned toward: its AUC (IQM over seeds)
    at least ``auc_ratio`` times the baseline's and at least the reference's and each of ``at_least``'s, and
    P(documented AUC > baseline AUC) at least ``p_auc`` with its 95% CI's lower bound above ``p_low``.

    ``simpler``: the rows that are the documented method with parts left out, fewest parts first: the first of them
    whose AUC IQM and final IQM are both at least the documented row's becomes the documented method
    (:func:`simpler_row`)."""

    documented: str
    at_least: tuple[str, ...] = ()
    simpler: tuple[str, ...] = ()
    auc_ratio: float = 1.5
    p_auc: float = 0.75
    p_low: float = 0.5


GOALS = {  # by plan name: issue 40's targets, fixed with the plans
    "lap_joint": Goal(
        documented="dense",
        simpler=("dense_paper", "paper_novelty", "paper_novelty_seated", "paper_novelty_neargoal"),
    ),
    "door": Goal(documented="dense_door", at_least=("env",), simpler=("door_paper",)),
}


def simpler_row(table: list[dict], goal: Goal) -> str | None:
    """The first of ``goal.simpler`` with complete runs whose AUC IQM and final IQM both reach the documented row's
    (it does as well with less, so it becomes the documented method); None if none does, or the documented row has
    no complete run."""
    rows = {row["row"]: row for row in table if row.get("runs")}
    mine = rows.get(goal.documented)
    if mine is None:
        return None
    for name in goal.simpler:
        other = rows.get(name)
        if other is not None and other["auc_iqm"] >= mine["auc_iqm"] and other["final_iqm"] >= mine["final_iqm"]:
            return name
    return None


def goal_check(plan: Plan, table: list[dict], goal: Goal) -> list[dict]:
    """Each criterion of ``goal`` on ``summarize``'s ``table``: ``{"criterion", "value", "met"}``, ``met`` None (and
    ``value`` a reason) where a row it needs has no complete run."""
    rows = {row["row"]: row for row in table if row.get("runs")}
    mine, b = rows.get(goal.documented), plan.baseline
    checks = []

    def add(criterion: str, value, met) -> None:
        checks.append({"criterion": criterion, "value": value, "met": met})

    if mine is None:
        add(f"the documented row {goal.documented}", "no complete run", None)
        return checks
    theirs = rows.get(b)
    name = f"AUC IQM of {goal.documented} >= {goal.auc_ratio:g}x {b}'s"
    if theirs is None:
        add(name, f"no complete {b} run", None)
    elif theirs["auc_iqm"] > 0:
        ratio = mine["auc_iqm"] / theirs["auc_iqm"]
        add(name, f"{ratio:.2f}x ({mine['auc_iqm']:.3f} vs {theirs['auc_iqm']:.3f})", ratio >= goal.auc_ratio)
    else:
        add(name, f"{mine['auc_iqm']:.3f} vs {b}'s 0", mine["auc_iqm"] > 0)
    for other in (o for o in (plan.reference, *goal.at_least) if o != goal.documented):
        name = f"AUC IQM of {goal.documented} >= {other}'s"
        if other not in rows:
            add(name, f"no complete {other} run", None)
        else:
            add(
                name,
                f"{mine['auc_iqm']:.3f} vs {rows[other]['auc_iqm']:.3f}",
                mine["auc_iqm"] >= rows[other]["auc_iqm"],
            )
    p = mine.get(f"p_auc_over_{b}")
    name = f"P(AUC of {goal.documented} > {b}) >= {goal.p_auc:g}, its 95% CI above {goal.p_low:g}"
    if p is None:
        add(name, f"no complete {b} run", None)
    else:
        add(name, f"{p[0]:.2f} [{p[1]:.2f}, {p[2]:.2f}]", p[0] >= goal.p_auc and p[1] > goal.p_low)
    return checks


TIMING_COLUMNS = ("time_s", "fps", "updates_per_s")  # wall-clock: never the same twice


def compare_rows(a: str | os.PathLike, b: str | os.PathLike) -> tuple[list[str], int]:
    """Two metrics CSVs (``eval.csv`` or ``train.csv``) compared value for value, the wall-clock columns
    (``TIMING_COLUMNS``, ``time_*``) left out: ``(differences, rows)``, each difference one line naming the row's
    ``env_steps``, the column and both values; none when identical."""
    import csv

    tables = []
    for path in (a, b):
        with open(path, newline="") as f:
            tables.append(
                [
                    {k: v for k, v in r.items() if k not in TIMING_COLUMNS and not k.startswith("time_")}
                    for r in csv.DictReader(f)
                ]
            )
    first, second = tables
    differences = [f"{len(first)} rows vs {len(second)}"] if len(first) != len(second) else []
    for x, y in zip(first, second, strict=False):
        for key in sorted(set(x) | set(y)):
            if x.get(key) != y.get(key):
                differences.append(f"env_steps={x.get('env_steps')} {key}: {x.get(key)} vs {y.get(key)}")
    return differences, len(first)
