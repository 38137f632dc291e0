"""Learning curves of SAC runs: collecting, loading, IQM / mean with seeded bootstrap CIs, plots and a summary.

Examples:
    >>> from tvr_rl.analysis import plot_runs
    >>> result = plot_runs("runs/cpu_lap_joint", "reports/cpu_lap_joint")  # doctest: +SKIP
    >>> result["summary_md"]  # doctest: +SKIP
    PosixPath('reports/cpu_lap_joint/summary.md')
"""

from __future__ import annotations

from tvr_rl.analysis.collect import Collected, RunGroup, collect_runs
from tvr_rl.analysis.curves import Curve, common_grid, final_value, load_curves, on_grid, read_csv_column
from tvr_rl.analysis.plot import aggregate_curve, plot_runs, steps_to_reach
from tvr_rl.analysis.stats import (
    AGGREGATES,
    aggregate_fn,
    bootstrap_ci,
    iqm,
    probability_of_improvement,
    probability_of_improvement_ci,
)

__all__ = [
    "AGGREGATES",
    "Collected",
    "Curve",
    "RunGroup",
    "aggregate_curve",
    "aggregate_fn",
    "bootstrap_ci",
    "collect_runs",
    "common_grid",
    "final_value",
    "iqm",
    "load_curves",
    "on_grid",
    "plot_runs",
    "probability_of_improvement",
    "probability_of_improvement_ci",
    "read_csv_column",
    "steps_to_reach",
]
