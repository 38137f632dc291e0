"""Gather complete SAC runs, cut at an env-step budget, into one experiment folder for :func:`tvr_rl.analysis.plot_runs`.

A figure compares runs of several experiments (a reward's seeds from one session, another reward's from another)
at one budget; :func:`collect_runs` copies each chosen run's ``metrics/eval.csv`` up to the budget into
``<out>/<task>/<name>/seed_<k>/metrics/eval.csv``. A run that has not reached the budget is left out (and counted),
so a figure never mixes finished and unfinished runs.

Examples:
    >>> from tvr_rl.analysis import collect_runs, plot_runs
    >>> groups = collect_runs(
    ...     "docs/results/lap_joint_sac/runs",
    ...     ["dense=cpu_50k_seated_neargoal/dense", "distance=cpu_50k_rerun/distance"],
    ...     "scratch/a50",
    ...     budget=50000,
    ... )  # doctest: +SKIP
    >>> plot_runs("scratch/a50", "scratch/a50_report")  # doctest: +SKIP
"""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

STEP_KEY = "env_steps"


@dataclass(frozen=True)
class RunGroup:
    """One group of runs: ``name=<experiment>/<reward>[:<seed>,<seed>,...]``, the runs of ``<reward>`` in
    ``RUNS_DIR/<experiment>/<task>/``, all their seeds or the ones listed, shown as ``name`` in the figure."""

    name: str
    experiment: str
    reward: str
    seeds: tuple[int, ...] | None = None

    @classmethod
    def parse(cls, text: str) -> RunGroup:
        """The group that ``text`` (``name=<experiment>/<reward>[:<seeds, comma-separated>]``) names."""
        usage = "write name=<experiment>/<reward>[:<seed>,<seed>,...], e.g. dense=cpu_50k/dense:0,1"
        name, sep, spec = text.partition("=")
        path, _, seeds = spec.partition(":")
        parts = path.split("/")
        if not sep or not name or "/" in name or len(parts) != 2 or not all(parts):
            raise ValueError(f"run group {text!r} is not name=<experiment>/<reward>; {usage}")
        try:
            seed_list = tuple(int(s) for s in seeds.split(",")) if seeds else None
        except ValueError:
            raise ValueError(f"run group {text!r}: seeds {seeds!r} are not comma-separated integers; {usage}") from None
        if seed_list is not None and min(seed_list) < 0:
            raise ValueError(f"run group {text!r}: seeds must be >= 0, got {seeds!r}; {usage}")
        return cls(name, parts[0], parts[1], seed_list)


@dataclass(frozen=True)
class Collected:
    """What :func:`collect_runs` did with one group: ``kept`` runs written, ``short`` ones that had not reached the
    budget, ``missing`` ones without an ``eval.csv``; the group's seeds were written as ``seed + seed_offset``."""

    name: str
    experiment: str
    reward: str
    kept: int
    short: int
    missing: int
    seed_offset: int


def collect_runs(
    runs_dir: str | os.PathLike,
    groups: Sequence[str | RunGroup],
    out: str | os.PathLike,
    budget: int,
    *,
    task: str = "lap_joint",
) -> list[Collected]:
    """Copy the ``eval.csv`` rows up to ``budget`` env steps of every run in ``groups`` that reached it into ``out``.

    Args:
        runs_dir: the recipe's ``runs_dir`` (holds ``<experiment>/<task>/<reward>/seed_<k>/metrics/eval.csv``).
        groups: :class:`RunGroup` or their text, ``name=<experiment>/<reward>[:<seeds>]``. A name given more than
            once pools its groups into one row of the figure: the n-th repeat's seed k is written as
            ``seed_<100 n + k>`` (``dense=a/dense dense=b/dense``: a's seeds 0-9 and b's as 100-109).
        out: a new (or empty) folder; it receives ``<task>/<name>/seed_<k>/metrics/eval.csv``, what
            :func:`tvr_rl.analysis.plot_runs` reads.
        budget: env steps; a run is kept when its last row up to ``budget`` is at ``budget``.
        task: the task folder of the runs.

    Returns:
        One :class:`Collected` per group, in order.
    """
    runs_dir, out = Path(runs_dir), Path(out)
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise ValueError(f"budget must be a positive number of env steps, got {budget!r}; pass e.g. 50000")
    if not groups:
        raise ValueError("collect_runs needs at least one run group, name=<experiment>/<reward>; got none")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise FileExistsError(f"{out} exists and is not an empty folder; pass a new folder for the collected runs")
    parsed = [group if isinstance(group, RunGroup) else RunGroup.parse(group) for group in groups]
    sources = [runs_dir / g.experiment / task / g.reward for g in parsed]
    for group, source in zip(parsed, sources, strict=True):
        if not source.is_dir():
            raise FileNotFoundError(
                f"run group {group.name}={group.experiment}/{group.reward}: {source} is not a folder; name an "
                f"<experiment>/<reward> of {runs_dir} with task {task!r}"
            )
    repeats: dict[str, int] = {}
    results = []
    for group, source in zip(parsed, sources, strict=True):
        offset = 100 * repeats.get(group.name, 0)
        repeats[group.name] = repeats.get(group.name, 0) + 1
        runs = [source / f"seed_{s}" for s in group.seeds] if group.seeds is not None else _seed_dirs(source)
        kept = short = missing = 0
        for run in runs:
            eval_csv = run / "metrics" / "eval.csv"
            if not eval_csv.is_file():
                missing += 1
                continue
            text = _rows_up_to(eval_csv, budget)
            if text is None:
                short += 1
                continue
            target = out / task / group.name / f"seed_{int(run.name.removeprefix('seed_')) + offset}" / "metrics"
            if target.exists():
                raise ValueError(
                    f"{run} and an earlier run of {group.name!r} both become {target.parent.name} (a seed >= 100 "
                    "beside a pooled repeat); give the groups different names"
                )
            target.mkdir(parents=True)
            (target / "eval.csv").write_text(text)
            kept += 1
        results.append(Collected(group.name, group.experiment, group.reward, kept, short, missing, offset))
    return results


def _seed_dirs(source: Path) -> list[Path]:
    """The ``seed_<k>`` folders of a reward folder, by seed."""
    runs = [p for p in source.glob("seed_*") if p.is_dir() and p.name.removeprefix("seed_").isdigit()]
    return sorted(runs, key=lambda p: int(p.name.removeprefix("seed_")))


def _rows_up_to(path: Path, budget: int) -> str | None:
    """The header and the rows of ``path`` with ``env_steps <= budget``, as written (a last line without its
    newline, a row still being written, is not a row); ``None`` when the run has not reached ``budget``."""
    text = path.read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    lines = text.splitlines(keepends=True)
    header = next(csv.reader([lines[0]])) if lines else []
    if STEP_KEY not in header:
        raise KeyError(f"{path} has no {STEP_KEY!r} column (its columns: {header}); pass the runs of the SAC recipe")
    column = header.index(STEP_KEY)
    kept, last = [lines[0]], None
    for line in lines[1:]:
        if not line.strip():
            continue
        row = next(csv.reader([line]))
        try:
            step = int(row[column])
        except (IndexError, ValueError):
            raise ValueError(
                f"{path}: row {line.strip()!r} has no integer {STEP_KEY}; restore the file from git"
            ) from None
        if step <= budget:
            kept.append(line)
            last = step
    return "".join(kept) if last is not None and last >= budget else None
