"""Reward-quality metrics on synthetic sequences with known answers, and p along a demo (Eq. (1))."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from tvr_rl.evaluation.metrics import (
    auroc,
    correlation_with_ground_truth,
    demo_observations,
    monotonicity_rate,
    progress_along_demo,
    spearman,
    value_order_correlation,
)
from tvr_rl.models import TemporalVariantModel
from tvr_rl.training.checkpoint import compute_anchors
from tvr_rl.training.synthetic import square_episode

finite = st.floats(-10, 10, allow_nan=False)


def test_voc_of_monotone_sequences():
    up = torch.linspace(0, 1, 20)
    assert value_order_correlation(up) == pytest.approx(1.0)
    assert value_order_correlation(up.flip(0)) == pytest.approx(-1.0)
    assert value_order_correlation(np.exp(np.linspace(0, 3, 9))) == pytest.approx(1.0)  # ranks, not values
    assert value_order_correlation([0.0, 0.1, 0.3]) == pytest.approx(1.0)  # a plain list is one trajectory
    assert value_order_correlation(up[:, None]) == pytest.approx(1.0)  # [T, 1] as stored in demos


def test_voc_mean_over_trajectories_skips_undefined():
    up, down = [0.0, 0.5, 1.0], [3.0, 2.0, 1.0, 0.0]
    assert value_order_correlation([up, down]) == pytest.approx(0.0)
    assert value_order_correlation([up, up, down, [5.0, 5.0]]) == pytest.approx(1 / 3)  # constant: no VOC
    assert value_order_correlation(np.stack([np.arange(4.0), np.arange(4.0)])) == pytest.approx(1.0)  # [N, T]
    assert math.isnan(value_order_correlation([2.0, 2.0, 2.0]))
    assert math.isnan(value_order_correlation([1.0]))


def test_voc_known_value_with_one_swap():
    # ranks of p: 1 3 2 4 vs time 1 2 3 4 -> 1 - 6 * sum(d^2) / (n (n^2 - 1)) = 1 - 6 * 2 / 60 = 0.8
    assert value_order_correlation([0.0, 0.6, 0.4, 1.0]) == pytest.approx(0.8)


def test_correlation_with_ground_truth():
    gt = np.linspace(0, 1, 11)
    corr = correlation_with_ground_truth(gt**3, gt)
    assert corr["spearman"] == pytest.approx(1.0)
    assert 0.9 < corr["pearson"] < 1.0  # monotone but not linear
    anti = correlation_with_ground_truth(1 - 2 * gt, gt[:, None])
    assert anti == pytest.approx({"spearman": -1.0, "pearson": -1.0})
    assert all(math.isnan(v) for v in correlation_with_ground_truth(gt, np.ones(11)).values())
    with pytest.raises(ValueError, match="one length"):
        correlation_with_ground_truth(gt, gt[:5])


def test_auroc_known_answers():
    assert auroc([0.9, 1.0, 0.8], [0.1, 0.5]) == 1.0
    assert auroc([0.1, 0.2], [0.5, 0.9]) == 0.0
    assert auroc([0.5, 0.5], [0.5, 0.5, 0.5]) == 0.5  # identical finals cannot be told apart
    # pairs (s, f): (0.2, 0.1) win, (0.2, 0.3) lose, (0.3, 0.1) win, (0.3, 0.3) tie -> (2 + 0.5) / 4
    assert auroc(torch.tensor([0.2, 0.3]), torch.tensor([0.1, 0.3])) == pytest.approx(0.625)
    with pytest.raises(ValueError, match="at least one successful and one failed"):
        auroc([0.9], [])


@settings(max_examples=50, deadline=None)
@given(st.lists(finite, min_size=1, max_size=8), st.lists(finite, min_size=1, max_size=8))
def test_auroc_is_the_pairwise_win_rate(pos, neg):
    wins = sum((s > f) + 0.5 * (s == f) for s in pos for f in neg) / (len(pos) * len(neg))
    assert auroc(pos, neg) == pytest.approx(wins)
    assert auroc(neg, pos) == pytest.approx(1 - wins)


def test_monotonicity_rate():
    p = [0.0, 0.5, 0.4, 0.4, 1.0]  # steps: +, -, =, + -> 3 of 4 do not decrease
    assert monotonicity_rate(p) == pytest.approx(0.75)
    assert monotonicity_rate(p, tolerance=0.2) == pytest.approx(1.0)
    assert monotonicity_rate(torch.linspace(1, 0, 5)) == 0.0
    assert monotonicity_rate([[0.0, 1.0], [1.0, 0.0, 2.0]]) == pytest.approx(2 / 3)  # pooled over steps
    assert math.isnan(monotonicity_rate([0.3]))
    with pytest.raises(ValueError, match="tolerance must be >= 0"):
        monotonicity_rate(p, tolerance=-0.1)


@settings(max_examples=30, deadline=None)
@given(st.lists(finite, min_size=2, max_size=20))
def test_metrics_stay_in_range(p):
    voc = value_order_correlation(p)
    assert math.isnan(voc) or -1.0 - 1e-9 <= voc <= 1.0 + 1e-9
    assert 0.0 <= monotonicity_rate(p) <= 1.0
    assert spearman(p, p) == pytest.approx(1.0) or math.isnan(spearman(p, p))


def test_progress_along_demo_is_0_at_start_and_1_at_goal():
    from tensordict.nn import TensorDictModule  # noqa: F401

    from tvr_rl.models import make_embedding_module
    from tvr_rl.rewards import LatentEmbedding, LearnedReward, ProgressRewardTransform, RewardInputs, RewardShaping

    torch.manual_seed(0)
    model = TemporalVariantModel("rgbd", latent_dim=8, image_size=64)
    demo = square_episode(length=10, image_size=64, row=20)
    anchors = compute_anchors(model, [demo])  # h_0 = h(demo[0]), h_g = h(demo[-1]["next"])
    for distance in ("l2",):  # (this random model's anchors point alike: cosine's d(h_0, h_g) is ~0)
        states = [
            LatentEmbedding(make_embedding_module(model), chunk_size=4),
            ProgressRewardTransform(anchors["h_0"], anchors["h_g"], distance=distance),
        ]
        reward = LearnedReward(states, RewardShaping(), task=None, inputs=RewardInputs(list(model.static_keys)))
        p = progress_along_demo(reward, demo)
        assert p.shape == (11,) and not p.requires_grad  # T + 1 observations
        # batched vs one-at-a-time convolutions differ in the last bits, hence the tolerance
        assert p[0] == pytest.approx(0.0, abs=1e-3) and p[-1] == pytest.approx(1.0, abs=1e-3)


def test_demo_observations_appends_the_final_next_obs():
    demo = square_episode(length=5, image_size=16, row=2)
    obs = demo_observations(demo, ["pixels"])
    assert obs.shape == (6,)
    assert torch.equal(obs["pixels"][-1], demo["next", "pixels"][-1])
    assert demo_observations(demo.exclude("next"), ["pixels"]).shape == (5,)
    with pytest.raises(KeyError, match="lacks"):
        demo_observations(demo, ["tactile"])
