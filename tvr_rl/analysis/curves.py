"""Loading learning curves from run directories and putting them on a common env-step grid.

Runs live at ``<experiment_dir>/<task>/<reward>/seed_<k>/metrics/eval.csv`` (``tvr_rl.logging``).
A run may be shorter than the others or still in progress: it is read up to its last complete row.
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Curve:
    """One run's evaluation curve: ``env_steps [N]`` (increasing) and ``values [N]`` of one metric."""

    task: str
    reward: str
    seed: int
    env_steps: np.ndarray
    values: np.ndarray
    path: Path


def read_csv_column(
    path: str | os.PathLike, column: str, step_key: str = "env_steps", *, finite: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """``(steps, values)`` of ``column`` in a metrics CSV, sorted by step.

    A last line without its newline (a row being written by a running run) and rows with an empty
    cell are skipped; of rows with the same step, the first is kept. ``finite``: a NaN or infinite value is a
    one-line error naming the file, the column and the step (a statistic over it would be one of fewer seeds).
    """
    steps, values = [], []
    try:
        with open(path, newline="") as f:
            text = f.read()
    except UnicodeDecodeError as err:
        raise ValueError(
            f"{path} is not a text CSV (undecodable byte at {err.start}); write it again or remove it"
        ) from None
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # the last line is still being written: not a row yet
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is None or column not in reader.fieldnames or step_key not in reader.fieldnames:
        raise KeyError(f"{path} has no {column!r} / {step_key!r} column; its columns are {reader.fieldnames}")
    for row in reader:
        try:
            s, v = float(row[step_key]), float(row[column])
        except (TypeError, ValueError):
            continue  # an empty cell
        if finite and not np.isfinite(v):
            raise ValueError(
                f"{path}: {column}={row[column]} at {step_key}={row[step_key]}; a statistic over it would count a seed "
                "without a value: rerun that evaluation, or remove the run"
            )
        steps.append(s)
        values.append(v)
    order = np.argsort(steps, kind="stable")
    steps_arr, values_arr = np.asarray(steps)[order], np.asarray(values)[order]
    keep = np.concatenate([[True], np.diff(steps_arr) > 0]) if steps_arr.size else np.zeros(0, bool)
    return steps_arr[keep], values_arr[keep]


def load_curves(experiment_dir: str | os.PathLike, metric: str = "success_rate", split: str = "eval") -> list[Curve]:
    """Every run's curve of ``metric`` under ``experiment_dir`` (runs without a row yet are skipped)."""
    root = Path(experiment_dir)
    if not root.is_dir():
        raise FileNotFoundError(
            f"{root} is not a folder; pass RUNS_DIR/EXPERIMENT (it holds <task>/<reward>/seed_<k>/)"
        )
    curves = []
    for path in sorted(root.glob(f"*/*/seed_*/metrics/{split}.csv")):
        run = path.parent.parent
        seed_name = run.name.removeprefix("seed_")
        if not seed_name.isdigit():
            continue
        steps, values = read_csv_column(path, metric, finite=True)
        if steps.size:
            curves.append(Curve(run.parent.parent.name, run.parent.name, int(seed_name), steps, values, run))
    if not curves:
        raise FileNotFoundError(f"no runs with rows in {root}/<task>/<reward>/seed_<k>/metrics/{split}.csv")
    return curves


def common_grid(curves: list[Curve]) -> np.ndarray:
    """The sorted union of the runs' evaluation steps (the runs of one recipe share them)."""
    return np.unique(np.concatenate([c.env_steps for c in curves]))


def on_grid(curve: Curve, grid: np.ndarray) -> np.ndarray:
    """``curve`` linearly interpolated onto ``grid``; NaN before its first and after its last point."""
    out = np.interp(grid, curve.env_steps, curve.values)
    out[(grid < curve.env_steps[0]) | (grid > curve.env_steps[-1])] = np.nan
    return out


def final_value(curve: Curve, window: int = 1) -> float:
    """The mean of the run's last ``window`` evaluations (its own last point, finished or not)."""
    if window < 1:
        raise ValueError(f"final_window must be >= 1, got {window}")
    return float(np.mean(curve.values[-window:]))
