"""Re-evaluating a run's checkpoint gives the eval.csv row the run wrote at that step."""

from __future__ import annotations

import math

import pytest
from sac_recipe_utils import read_rows, run_recipe

from tvr_rl.rl import EVAL_METRICS
from tvr_rl.rl.reevaluate import episode_figure, reevaluate

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("reward", ["distance", "dense"])
def test_reevaluating_a_checkpoint_repeats_its_row(reward, tmp_path, smoke_checkpoint):
    extra = [f"reward.model={smoke_checkpoint}", "eval.learned_return=true"] if reward == "dense" else []
    result = run_recipe("preset=smoke", f"reward={reward}", f"logger.runs_dir={tmp_path}", *extra, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    run = tmp_path / "smoke" / "lap_joint" / reward / "seed_0"
    written = {int(r["env_steps"]): r for r in read_rows(run / "metrics" / "eval.csv")}
    row = reevaluate(run, 400)
    assert row["env_steps"] == 400
    for key in EVAL_METRICS:
        a, b = float(row[key]), float(written[400][key])
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, abs=1e-6), key
    # one evaluation episode of that checkpoint, as a figure (the camera frames where the reward renders them)
    summary = episode_figure(run, 400, tmp_path / "episode.png", episode=1)
    assert summary["steps"] == 50 and (summary["p"] is None) == (reward == "distance")
    assert (tmp_path / "episode.png").stat().st_size > (40_000 if reward == "dense" else 10_000)
    with pytest.raises(ValueError, match="episode=7 is not an evaluation episode"):
        episode_figure(run, 400, tmp_path / "e.png", episode=7)
