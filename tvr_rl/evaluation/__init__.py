"""Evaluation of a learned reward before any RL: reward-quality metrics on demos (VOC, AUROC, monotonicity), the
off-demo rollouts scored against the simulator's ground truth, and ``tvr-rl evaluate`` (numbers and figures).

Imports go one way: :mod:`~tvr_rl.evaluation.evaluate` uses :mod:`~tvr_rl.evaluation.offdemo`, which uses
:mod:`~tvr_rl.evaluation.metrics` and :mod:`~tvr_rl.analysis.figures`; all read the reward of
:mod:`tvr_rl.rewards`.
"""

from tvr_rl.evaluation.evaluate import FIGURES, demo_metrics, evaluate
from tvr_rl.evaluation.metrics import (
    auroc,
    correlation_with_ground_truth,
    monotonicity_rate,
    progress_along_demo,
    spearman,
    value_order_correlation,
)
from tvr_rl.evaluation.offdemo import OFFDEMO_POLICIES, offdemo_metrics, offdemo_rollouts, score_rollouts

__all__ = [
    "FIGURES",
    "OFFDEMO_POLICIES",
    "auroc",
    "correlation_with_ground_truth",
    "demo_metrics",
    "evaluate",
    "monotonicity_rate",
    "offdemo_metrics",
    "offdemo_rollouts",
    "progress_along_demo",
    "score_rollouts",
    "spearman",
    "value_order_correlation",
]
