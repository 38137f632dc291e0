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

import yaml

PLAN_KEYS = (
    "name task commit preset total_frames eval seeds block_size experiment runs_dir baseline reference auc_from "
    "thresholds rows question"
).split()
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
    missing = sorted(set(PLAN_KEYS) - set(raw) - {"question"})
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
    )


def run_of(plan: Plan, row: Row, seed: int) -> Run:
    """The recipe overrides of one (row, seed): the plan's settings, then the row's, then its name and seed."""
    overrides = (
        f"preset={plan.preset}",
        f"task={plan.task}",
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
