"""IQM, bootstrap CIs and probability of improvement against answers worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from tvr_rl.analysis import bootstrap_ci, iqm, probability_of_improvement, probability_of_improvement_ci
from tvr_rl.analysis.stats import mean


def test_iqm_known_values():
    assert iqm([0.2, 0.4, 0.6, 1.0]) == pytest.approx(0.5)  # drops 0.2 and 1.0
    assert iqm([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 100.0]) == pytest.approx(4.5)  # middle four
    assert iqm([0.1, 0.2, 0.9]) == pytest.approx(0.4)  # fewer than 4 values: the mean


def test_bootstrap_is_seeded_and_brackets_the_statistic():
    x = np.random.default_rng(0).normal(size=12)
    a = bootstrap_ci(x, np.mean, n_boot=500, rng=3)
    assert a == bootstrap_ci(x, np.mean, n_boot=500, rng=3)
    assert a != bootstrap_ci(x, np.mean, n_boot=500, rng=4)
    assert a[0] <= x.mean() <= a[1] and x.min() <= a[0] and a[1] <= x.max()
    assert bootstrap_ci([0.4], np.mean) == (0.4, 0.4)


@pytest.mark.parametrize("statistic", [iqm, mean])
def test_bootstrap_of_all_resamples_at_once_is_the_one_by_one_bootstrap(statistic):
    # iqm and mean take axis: every resample in one call; a statistic without axis is called per resample
    x = np.random.default_rng(1).random(7).round(1)  # ties, as in success rates
    one_by_one = bootstrap_ci(x, lambda row: statistic(row), n_boot=300, rng=5)
    assert bootstrap_ci(x, statistic, n_boot=300, rng=5) == one_by_one
    assert statistic(np.stack([x, x[::-1]]), axis=1).tolist() == [statistic(x)] * 2


def test_probability_of_improvement():
    assert probability_of_improvement([0.8, 0.9, 1.0], [0.1, 0.2, 0.3]) == 1.0
    assert probability_of_improvement([0.1, 0.2], [0.8, 0.9]) == 0.0
    assert probability_of_improvement([0.5, 0.5], [0.5, 0.5]) == 0.5  # ties count 1/2
    assert probability_of_improvement([1.0, 0.0], [0.5]) == 0.5
    p, lo, hi = probability_of_improvement_ci([0.8, 0.9, 1.0], [0.1, 0.2, 0.3], rng=0)
    assert (p, lo, hi) == (1.0, 1.0, 1.0)


def test_a_table_of_curves_is_bootstrapped_seed_by_seed_in_one_call():
    """Rows (seeds) resampled whole: each column's interval brackets its IQM; a constant column has no width."""
    from tvr_rl.analysis.stats import bootstrap_ci

    table = np.array([[0.0, 0.2, 0.5], [0.0, 0.4, 0.9], [0.0, 0.6, 1.0], [0.0, 0.1, 0.7]])
    low, high = bootstrap_ci(table, iqm, n_boot=400, rng=2)
    assert low.shape == high.shape == (3,) and low[0] == high[0] == 0.0
    assert np.all(low <= iqm(table, axis=0)) and np.all(iqm(table, axis=0) <= high)
    assert np.array_equal(low, bootstrap_ci(table, iqm, n_boot=400, rng=2)[0])  # seeded


def test_performance_profile_is_the_fraction_of_runs_above_each_tau():
    from tvr_rl.analysis.stats import performance_profile

    profile = performance_profile({"a": [0.1, 0.5, 0.9], "b": [0.0, 0.0, 1.0]}, [0.0, 0.5, 0.95], n_boot=200, rng=1)
    assert profile["a"][0].tolist() == pytest.approx([1.0, 1 / 3, 0.0])  # strictly above tau, as rliable
    assert profile["b"][0].tolist() == pytest.approx([1 / 3, 1 / 3, 1 / 3])
    again = performance_profile({"a": [0.1, 0.5, 0.9], "b": [0.0, 0.0, 1.0]}, [0.0, 0.5, 0.95], n_boot=200, rng=1)
    assert np.array_equal(profile["a"][1], again["a"][1])
