"""The reward model committed with docs/results still scores fresh held-out lap-joint trajectories as reported."""

from __future__ import annotations

from pathlib import Path

from tvr_rl.demos.collect import record_demos
from tvr_rl.rewards.evaluate import evaluate

MODEL = Path(__file__).parents[2] / "docs" / "results" / "models" / "lap_joint"


def test_committed_default_model_separates_new_successes_from_failures(tmp_path):
    for policy in ("expert", "failing"):
        record_demos("lap_joint", policy, tmp_path / policy, episodes=2, seed=5000, env_options={"image_size": 64}, progress=False)
    metrics = evaluate(MODEL, tmp_path / "expert", tmp_path / "report", failures=tmp_path / "failing")
    assert metrics["voc"] > 0.9
    assert metrics["auroc"] == 1.0
    assert max(metrics["final_p_failure"]) < 0.5 < min(metrics["final_p_success"])
