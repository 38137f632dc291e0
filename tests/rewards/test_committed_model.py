"""The reward model committed with docs/results still scores fresh held-out lap-joint trajectories as reported."""

from __future__ import annotations

from pathlib import Path

from tvr_rl.demos.collect import record_demos
from tvr_rl.evaluation.evaluate import evaluate
from tvr_rl.evaluation.offdemo import DEFAULT_HORIZON, OFFDEMO_POLICIES
from tvr_rl.rewards import RewardSpec

MODEL = Path(__file__).parents[2] / "docs" / "results" / "models" / "lap_joint"


def test_committed_default_model_separates_new_successes_from_failures(tmp_path):
    for policy in ("expert", "failing"):
        record_demos(
            "lap_joint",
            policy,
            tmp_path / policy,
            episodes=2,
            seed=5000,
            env_options={"image_size": 64},
            progress=False,
        )
    metrics = evaluate(MODEL, tmp_path / "expert", tmp_path / "report", failures=tmp_path / "failing")
    assert metrics["voc"] > 0.9
    assert metrics["auroc"] == 1.0
    assert max(metrics["final_p_failure"]) < 0.5 < min(metrics["final_p_success"])


def test_committed_model_ranks_off_demo_states_like_the_distance_reward(tmp_path):
    """Off the demos' path (rollouts from the reset distribution, fixed seeds): the reward as used (novelty
    discount on, the default) ranks states with ground truth as docs/results/reward_quality.md reports; Eq. (1)
    alone ranks them the wrong way."""
    record_demos(
        "lap_joint",
        "expert",
        tmp_path / "expert",
        episodes=1,
        seed=5000,
        env_options={"image_size": 64},
        progress=False,
    )
    used = evaluate(MODEL, tmp_path / "expert", tmp_path / "used", rollouts=2)
    states = (
        len(OFFDEMO_POLICIES) * 2 * (DEFAULT_HORIZON["lap_joint"] + 1)
    )  # every step of every rollout, reset included
    assert used["novelty_weight"] == 2.0 and used["offdemo_n_states"] == states
    assert used["offdemo_spearman"] >= 0.8 and used["offdemo_far_high"] <= 0.05
    paper = evaluate(
        RewardSpec(kind="dense", model=str(MODEL), novelty_weight=0),
        tmp_path / "expert",
        tmp_path / "paper",
        rollouts=2,
    )
    assert paper["offdemo_spearman"] < 0.0 and paper["offdemo_far_high"] > 0.3
