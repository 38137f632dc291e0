"""The quality of a two-view reward on paired episodes: each view's, their minimum, mean and weighted mean."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import spearmanr

from tvr_rl.demos import load_demos_with_meta
from tvr_rl.evaluation.views import paired_views_quality
from tvr_rl.rewards import RewardSpec


def test_two_views_scored_on_the_same_episodes(smoke_checkpoint, lap_joint_demos):
    episodes = [(d, m, "demos") for d, m in load_demos_with_meta(lap_joint_demos["expert"])]
    episodes += [(d, m, "failures") for d, m in load_demos_with_meta(lap_joint_demos["failing"])]
    main = RewardSpec(kind="dense", model=str(smoke_checkpoint), novelty_weight=0)  # Eq. (1) alone
    view = RewardSpec(kind="dense", model=str(smoke_checkpoint))  # with the novelty discount: p lower off the demos
    metrics, p = paired_views_quality(main, view, episodes, episodes, view_weight=0.9)
    assert metrics["n_success"] == 1 and metrics["n_failed"] == 1
    for a, b, low, mean, weighted in zip(p["main"], p["view"], p["min"], p["mean"], p["weighted"], strict=True):
        np.testing.assert_array_equal(low, np.minimum(a, b))
        np.testing.assert_allclose(mean, (a + b) / 2)
        np.testing.assert_allclose(weighted, 0.1 * a + 0.9 * b)
    assert set(metrics) == {"n_success", "n_failed", "main", "view", "min", "mean", "weighted"}
    for name in ("main", "view", "min", "mean", "weighted"):  # episode 0 is the expert, episode 1 the failure
        success, failure = p[name]
        voc = spearmanr(success, np.arange(len(success))).statistic
        assert metrics[name]["voc"] == pytest.approx(voc), name
        s_final, f_final = float(success[-1]), float(failure[-1])
        assert metrics[name]["auroc"] == (s_final > f_final) + 0.5 * (s_final == f_final), name
        assert metrics[name]["final_p_failure_max"] == pytest.approx(f_final)
    with pytest.raises(ValueError, match="the paired episodes differ"):
        paired_views_quality(main, view, episodes, episodes[::-1])
    with pytest.raises(ValueError, match="2 episodes from the main camera, 1 from the view's"):
        paired_views_quality(main, view, episodes, episodes[:1])
    with pytest.raises(ValueError, match=r"view_weight=1.5 must be in \[0, 1\]"):
        paired_views_quality(main, view, episodes, episodes, view_weight=1.5)
