"""Bootstrap intervals and learning-curve metrics against hand computations."""

from __future__ import annotations

import time

import numpy as np
import pytest

from multiadvisor.experiments import stats


def test_bootstrap_ci_contains_the_mean_and_is_deterministic():
    x = np.random.default_rng(1).normal(3.0, 2.0, size=40)
    point, low, high = stats.bootstrap_ci(x)
    assert point == pytest.approx(x.mean())
    assert low < point < high
    assert stats.bootstrap_ci(x, seed=0) == (point, low, high)
    assert stats.bootstrap_ci(x, seed=1) != (point, low, high)


def test_bootstrap_ci_narrows_with_more_data():
    rng = np.random.default_rng(2)
    widths = []
    for n in (10, 100, 1000):
        _, low, high = stats.bootstrap_ci(rng.normal(size=n))
        widths.append(high - low)
    assert widths[0] > widths[1] > widths[2]
    # about 2 * 1.96 / sqrt(n) for unit variance
    assert widths[2] == pytest.approx(2 * 1.96 / np.sqrt(1000), rel=0.2)


def test_bootstrap_ci_takes_any_statistic_and_degenerate_samples():
    x = np.array([1.0, 2.0, 3.0, 100.0])
    assert stats.bootstrap_ci(x, statistic=np.median)[0] == 2.5
    assert stats.bootstrap_ci(x, statistic=lambda v: float(np.max(v)))[0] == 100.0  # no axis argument
    assert stats.bootstrap_ci([5.0, 5.0, 5.0]) == (5.0, 5.0, 5.0)
    with pytest.raises(ValueError, match="no values to bootstrap"):
        stats.bootstrap_ci([])
    with pytest.raises(ValueError, match=r"ci must lie in \(0, 1\), got 1.5"):  # NumPy's percentile refuses 150 too
        stats.bootstrap_ci(x, ci=1.5)


def test_bootstrap_difference():
    rng = np.random.default_rng(3)
    a, b = rng.normal(1.0, 0.5, 30), rng.normal(0.0, 0.5, 20)
    diff, low, high = stats.bootstrap_difference(a, b)
    assert diff == pytest.approx(a.mean() - b.mean())
    assert 0 < low < diff < high
    assert stats.bootstrap_difference(a, b) == (diff, low, high)
    d2, l2, h2 = stats.bootstrap_difference(b, a)
    assert d2 == pytest.approx(-diff) and h2 < 0


def test_metrics_on_a_hand_made_array():
    returns = np.array([np.arange(20.0), np.arange(20.0) * 2])  # 2 runs, 20 episodes: window 2
    np.testing.assert_allclose(stats.jumpstart(returns), [0.5, 1.0])  # mean of episodes 0, 1
    np.testing.assert_allclose(stats.long_run(returns), [18.5, 37.0])  # mean of episodes 18, 19
    np.testing.assert_allclose(stats.area_under_curve(returns), [9.5, 19.0])
    short = np.array([[4.0, 8.0, 6.0]])  # 10% of 3 episodes rounds down to 0: one episode
    assert stats.jumpstart(short)[0] == 4.0 and stats.long_run(short)[0] == 6.0
    assert stats.metric_window(1000) == 100 and stats.metric_window(9) == 1
    assert set(stats.METRICS) == {"jumpstart", "long_run", "auc"}


def test_curve_with_band_shapes_and_coverage():
    rng = np.random.default_rng(4)
    returns = rng.normal(size=(30, 50)) + np.linspace(0, 5, 50)
    mean, low, high = stats.curve_with_band(returns)
    assert mean.shape == low.shape == high.shape == (50,)
    np.testing.assert_allclose(mean, returns.mean(axis=0))
    assert np.all(low <= mean) and np.all(mean <= high) and np.all(high - low > 0)
    again = stats.curve_with_band(returns)
    for x, y in zip((mean, low, high), again):
        np.testing.assert_array_equal(x, y)


def test_curve_with_band_is_fast_at_paper_scale():
    returns = np.random.default_rng(5).normal(size=(100, 1000))
    start = time.perf_counter()
    stats.curve_with_band(returns, n_boot=2000)
    assert time.perf_counter() - start < 5.0


def test_normalised_score_and_moving_average():
    returns = np.array([[-500.0, 46.0], [-500.0, -8.0]])
    np.testing.assert_allclose(stats.normalised_score(returns, [46.0, -8.0], -500.0), [[0.0, 1.0], [0.0, 1.0]])
    np.testing.assert_allclose(stats.moving_average([1.0, 3.0, 5.0, 7.0], 2), [1.0, 2.0, 4.0, 6.0])
    np.testing.assert_allclose(stats.moving_average([[1.0, 3.0]], 1), [[1.0, 3.0]])


def test_paired_bootstrap_resamples_the_pairs_with_the_same_indices():
    a, b = np.array([1.0, 5.0, 2.0, 9.0]), np.array([0.0, 2.0, 2.0, 4.0])
    diff, low, high = stats.paired_bootstrap_difference(a, b, n_boot=300, seed=4)
    index = np.random.default_rng(4).integers(0, 4, size=(300, 4))  # the draws of bootstrap_ci
    hand = np.percentile(a[index].mean(axis=1) - b[index].mean(axis=1), [2.5, 97.5])
    assert diff == pytest.approx(a.mean() - b.mean()) and (low, high) == pytest.approx(tuple(hand))
    # perfectly correlated pairs: every pair differs by exactly 3, whatever its level
    level = np.random.default_rng(0).normal(0.0, 100.0, size=30)
    _, low, high = stats.paired_bootstrap_difference(level + 3.0, level)
    assert (low, high) == pytest.approx((3.0, 3.0))
    _, u_low, u_high = stats.bootstrap_difference(level + 3.0, level)
    assert u_high - u_low > 50.0 and u_low < 0.0 < u_high  # unpaired: the levels' spread hides it
    with pytest.raises(ValueError, match="equal sizes"):
        stats.paired_bootstrap_difference([1.0, 2.0], [1.0])


def test_stratified_indices_resample_within_each_stratum():
    strata = np.array(["x", "x", "y", "y", "y", "z"])
    index = stats.bootstrap_indices(6, n_boot=500, seed=1, strata=strata)
    assert index.shape == (500, 6)
    assert np.all(strata[index] == strata[None, :])  # each position keeps its stratum
    assert np.all(index[:, 5] == 5)  # a stratum of one is never resampled away
    assert set(np.unique(index[:, :2])) == {0, 1} and set(np.unique(index[:, 2:5])) == {2, 3, 4}
    np.testing.assert_array_equal(stats.bootstrap_indices(6, 500, 1, strata), index)
    np.testing.assert_array_equal(stats.bootstrap_indices(6, 50, 2),
                                  np.random.default_rng(2).integers(0, 6, size=(50, 6)))
    with pytest.raises(ValueError, match="one label per run"):
        stats.bootstrap_indices(3, 10, 0, strata=["a", "b"])


def test_iqm_and_probability_of_improvement_are_rliables():
    from rliable.metrics import aggregate_iqm, probability_of_improvement

    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 1000.0])
    assert stats.iqm(x) == pytest.approx(4.5)  # the middle four: 3, 4, 5, 6; the outlier is cut
    assert aggregate_iqm(x[:, None]) == pytest.approx(4.5)
    samples = np.random.default_rng(3).normal(size=(20, 12))
    np.testing.assert_allclose(stats.iqm(samples, axis=1), [aggregate_iqm(row[:, None]) for row in samples])
    # P(X > Y) by hand: pairs (1, 2) (1, 2) lose, (2, 2) (2, 2) tie, (3, 2) (3, 2) win -> 3 / 6
    assert stats.probability_of_improvement([1.0, 2.0, 3.0], [2.0, 2.0]) == pytest.approx(0.5)
    assert stats.probability_of_improvement([3.0, 4.0], [1.0, 2.0]) == 1.0
    ys = np.round(np.random.default_rng(4).normal(size=(20, 9)), 1)  # rounding makes ties
    xs = np.round(samples, 1)
    vectorised = stats.probability_of_improvement(xs, ys, axis_samples=True)
    np.testing.assert_allclose(vectorised, [probability_of_improvement(a[:, None], b[:, None])
                                            for a, b in zip(xs, ys)])


def test_performance_profile_is_the_share_of_runs_above_each_threshold():
    scores = np.array([0.1, 0.5, 0.5, 0.9])
    np.testing.assert_allclose(stats.performance_profile(scores, [0.0, 0.5, 0.6, 1.0]), [1.0, 0.25, 0.25, 0.0])
    resamples = np.array([[0.1, 0.1, 0.9, 0.9], [0.5, 0.5, 0.5, 0.5]])
    np.testing.assert_allclose(stats.performance_profile(resamples, [0.0, 0.5]), [[1.0, 0.5], [1.0, 0.0]])


def test_bound_limits_are_the_order_statistics_of_the_bounds_resampling_error():
    # 20 000 resamples 0, 1, ..., 19 999: the 2.5% bound sits near 500; its error range is
    # ranks 500 -/+ 3 sqrt(20 000 x 0.025 x 0.975) = 500 -/+ 66.2, so values 433 and, from the
    # top, 19 999 - 433
    values = np.random.default_rng(0).permutation(20_000).astype(float)
    assert stats.bound_limits(values, 0.95) == (433.0, 19_566.0)
    assert stats.bound_limits(values, 0.95, z=0.0) == (500.0, 19_499.0)
    # too few resamples for those ranks: no bound is clear of 0
    assert stats.bound_limits([3.0, 1.0, 2.0], 0.95) == (-np.inf, np.inf)
    assert stats.bound_limits(values[:200], 0.99) == (-np.inf, np.inf)  # n p = 1 < 3 sqrt(0.995)
    with pytest.raises(ValueError, match="no resampled values"):
        stats.bound_limits([], 0.95)


def test_the_bootstrap_p_value_is_twice_the_smaller_tail_at_zero_counted_as_monte_carlo():
    """Two-sided: the resamples at or beyond 0 on the side that has fewer, (k + 1) / (n + 1)."""
    assert stats.bootstrap_p_value([-1.0, 0.0, 1, 2, 3, 4, 5, 6, 7, 8]) == pytest.approx(2 * 3 / 11)  # k = 2
    assert stats.bootstrap_p_value(np.arange(1.0, 11.0)) == pytest.approx(2 / 11)  # every one above: k = 0
    assert stats.bootstrap_p_value(-np.arange(1.0, 11.0)) == pytest.approx(2 / 11)
    assert stats.bootstrap_p_value(np.zeros(10)) == 1.0  # a difference of exactly 0 everywhere
    with pytest.raises(ValueError, match="no resampled values"):
        stats.bootstrap_p_value([])


def test_the_p_value_and_the_percentile_interval_decide_alike():
    """Where a paired difference's 95 % interval clears 0 its p-value is below 0.05, and where
    the interval holds 0 well inside it the p-value is above."""
    rng = np.random.default_rng(7)
    for shift in (0.0, 0.3, 1.5):
        diff = rng.normal(shift, 1.0, size=12)
        resampled = diff[stats.bootstrap_indices(12, 4000, seed=1)].mean(axis=1)
        low, high = stats.percentile_interval(resampled, 0.95)
        p = stats.bootstrap_p_value(resampled)
        if low > 0.02 or high < -0.02:
            assert p < 0.05
        elif low < -0.02 and high > 0.02:
            assert p > 0.05


def test_benjamini_hochberg_steps_up_to_the_largest_rank_under_its_line():
    """By hand, m = 4, q = 0.05: the lines 0.0125, 0.025, 0.0375, 0.05. Sorted, 0.03 is above
    its line 0.025 but 0.035 is under 0.0375, so the step-up rejects the three smallest (a
    step-down would stop at the first)."""
    assert stats.benjamini_hochberg([0.035, 0.9, 0.001, 0.03], 0.05).tolist() == [True, False, True, True]
    assert stats.benjamini_hochberg([0.01, 0.04, 0.03, 0.005, 0.5], 0.05).tolist() == [True, True, True, True, False]
    assert stats.benjamini_hochberg([0.02, 0.03], 0.05).tolist() == [True, True]  # 0.03 <= 2 x 0.05 / 2
    assert stats.benjamini_hochberg([0.026, 0.9], 0.05).tolist() == [False, False]  # 0.026 > 0.05 / 2
    assert stats.benjamini_hochberg([], 0.05).tolist() == []
    with pytest.raises(ValueError, match="q must lie in"):
        stats.benjamini_hochberg([0.1], 1.0)
    with pytest.raises(ValueError, match="p-values must lie in"):
        stats.benjamini_hochberg([0.1, 1.5], 0.05)


def test_a_family_keeps_the_comparisons_shown_whose_p_values_bh_rejects():
    """``comparisons.fdr_kept``: a comparison not run is outside the family (m = 4 here), one
    not shown is never kept however small its p-value (too few runs), the rest as BH decides."""
    from multiadvisor.experiments.comparisons import fdr_kept

    def compared(outcome, p):
        return {"outcome": outcome, "diff": {"value": 1.0, "low": 0.5, "high": 1.5, "p": p}}

    family = [compared("holds", 0.001), {"outcome": "not run"}, compared("not shown", 0.002),
              compared("contradicted", 0.036), compared("holds", 0.2)]
    # sorted p 0.001, 0.002, 0.036, 0.2 against 0.0125, 0.025, 0.0375, 0.05: the three smallest rejected
    assert fdr_kept(family, 0.05) == [True, False, False, True, False]
    assert fdr_kept(family, 0.01) == [True, False, False, False, False]  # 0.002 <= 2 x 0.01 / 4, 0.036 is not
    assert fdr_kept([{"outcome": "not run"}], 0.05) == [False] and fdr_kept([], 0.05) == []
