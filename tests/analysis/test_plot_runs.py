"""plot_runs on hand-made CSVs with known answers, and on CSVs written by real smoke runs of the recipe."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import pytest

from tvr_rl.analysis import load_curves, plot_runs

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "rl"))
from sac_recipe_utils import run_recipe  # noqa: E402


def _write_run(root: Path, reward: str, seed: int, rows: list[tuple[int, float]], partial_line: str | None = None):
    path = root / "lap_joint" / reward / f"seed_{seed}" / "metrics" / "eval.csv"
    path.parent.mkdir(parents=True)
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["env_steps", "success_rate", "progress_gt_final"])
        writer.writerows((s, v, v) for s, v in rows)
        if partial_line:
            f.write(partial_line)  # a row being written when the file was read


def test_known_answers(tmp_path):
    exp = tmp_path / "exp"
    # dense: 4 seeds, finals 0.2, 0.4, 0.6, 1.0 -> IQM 0.5; seed 3 is still running (only to step 200).
    _write_run(exp, "dense", 0, [(0, 0.0), (100, 0.1), (200, 0.2), (300, 0.2)])
    _write_run(exp, "dense", 1, [(0, 0.0), (100, 0.3), (200, 0.4), (300, 0.4)], partial_line="400,0.")
    _write_run(exp, "dense", 2, [(0, 0.0), (100, 0.5), (200, 0.6), (300, 0.6)])
    _write_run(exp, "dense", 3, [(0, 0.0), (100, 0.9), (200, 1.0)])
    # distance: every seed below every dense seed at the end; sparse: one seed, never succeeds.
    _write_run(exp, "distance", 0, [(0, 0.0), (150, 0.05), (300, 0.1)])
    _write_run(exp, "distance", 1, [(0, 0.0), (150, 0.1), (300, 0.15)])
    _write_run(exp, "sparse", 0, [(0, 0.0), (300, 0.0)])

    result = plot_runs(exp, tmp_path / "report", aggregate="iqm", seed=0)
    rows = {r["reward"]: r for r in result["rows"]}
    assert rows["dense"]["final_iqm"] == pytest.approx(0.5)
    assert (
        rows["dense"]["seeds"] == 4 and rows["dense"]["env_steps_min"] == 200 and rows["dense"]["env_steps_max"] == 300
    )
    assert rows["distance"]["final_iqm"] == pytest.approx(0.125)
    # dense IQM at step 100 over (0.1, 0.3, 0.5, 0.9) = 0.4; at 150 (interpolated) = mean(0.35, 0.55) = 0.45;
    # at 200 over (0.2, 0.4, 0.6, 1.0) = 0.5: the first grid step reaching 50%. Never 80%.
    assert rows["dense"]["steps_to_50"] == 200 and rows["dense"]["steps_to_80"] is None
    assert rows["sparse"]["steps_to_50"] is None
    # each run's first evaluation at or above 50%: never, never, 100, 100 -> the median seed has not reached it
    assert rows["dense"]["median_seed_steps_to_50"] is None
    low = {r["reward"]: r for r in plot_runs(exp, tmp_path / "low", thresholds=(0.3,), seed=0)["rows"]}
    assert low["dense"]["median_seed_steps_to_30"] == 100  # never (0.2 at best), 100, 100, 100
    assert low["distance"]["median_seed_steps_to_30"] is None
    improvement = result["improvement"]["lap_joint"]
    assert improvement["distance"] == (1.0, 1.0, 1.0)
    assert improvement["sparse"][0] == 1.0
    assert rows["distance"]["p_dense_better"] == 1.0 and rows["dense"]["p_dense_better"] is None
    for key in ("curves_png", "summary_md", "summary_csv"):
        assert Path(result[key]).stat().st_size > 0
    md = Path(result["summary_md"]).read_text()
    assert "| lap_joint | dense | 4 | 200–300 | 0.500 |" in md and "not reached" in md
    # every run: last evaluation, final, best and where it was first reached
    assert "| lap_joint | dense | 3 | 200 | 1.000 | 1.000 | 200 |" in md
    assert "| lap_joint | sparse | 0 | 300 | 0.000 | 0.000 | 0 |" in md
    assert "has 1 seed: too few to rank the rewards" in md  # sparse: one seed
    assert plot_runs(exp, tmp_path / "again", seed=0)["rows"] == result["rows"]  # seeded bootstrap

    mean = plot_runs(exp, tmp_path / "mean", aggregate="mean", metric="progress_gt_final")
    assert {r["reward"]: r for r in mean["rows"]}["dense"]["final_mean"] == pytest.approx(0.55)


def test_missing_experiment_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="RUNS_DIR/EXPERIMENT"):
        plot_runs(tmp_path / "nope", tmp_path / "out")


@pytest.mark.slow
def test_real_runs(tmp_path):
    # one multirun (Hydra's basic launcher: the four runs one after another in one process), as users sweep
    result = run_recipe(
        "-m",
        "preset=smoke",
        "reward=distance,sparse",
        "seed=0,1",
        "collector.total_frames=200",
        "eval.every=100",
        "logger.log_every=100",
        f"logger.runs_dir={tmp_path / 'runs'}",
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    exp = tmp_path / "runs" / "smoke"
    assert len(load_curves(exp)) == 4
    result = plot_runs(exp, tmp_path / "report")
    assert {(r["reward"], r["seeds"], r["env_steps_max"]) for r in result["rows"]} == {
        ("distance", 2, 200),
        ("sparse", 2, 200),
    }
    assert (tmp_path / "report" / "curves.png").stat().st_size > 1000
    assert "Probability of improvement" in (tmp_path / "report" / "summary.md").read_text()
