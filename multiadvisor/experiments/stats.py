"""Interval estimates and learning-curve metrics over runs.

All intervals are percentile bootstraps over runs: resample the runs of a curve with
replacement, recompute the statistic, and take the (1-ci)/2 and (1+ci)/2 percentiles of the
resampled statistics. Runs are the independent unit (each has its own task and seed), so
episodes are never resampled on their own. Resampling is stratified as rliable's
``StratifiedBootstrap`` is: runs are drawn with replacement within each stratum (rliable's
task), each stratum keeping its size; one stratum, the default, is the plain bootstrap.

A comparison of two curves whose run r share their task and seed (the planner's pairs)
resamples the pairs: the same indices for both curves (``paired_bootstrap_difference``).

The resampling is written here: rliable's ``library`` module, which holds its bootstrap and
its performance profiles, imports ``arch``, which fails to import under pandas 3
(docs/experiments.md); and its per-resample Python loop would cost 2000 calls per interval.
The statistics themselves are rliable's: ``rliable.metrics.aggregate_iqm`` and
``probability_of_improvement`` give the point values, and the vectorised forms used on the
resamples are tested equal to them. Every function is deterministic given its ``seed``.

Metrics take a (runs, episodes) array and return one value per run; the window of
``jumpstart`` and ``long_run`` is the first / last 10% of episodes (at least one).
"""

from __future__ import annotations

from typing import Callable

import numpy as np


def _check(n_boot: int, ci: float) -> None:
    if int(n_boot) < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")
    if not 0.0 < ci < 1.0:
        raise ValueError(f"ci must lie in (0, 1), got {ci}")


def _sample(values, name: str) -> np.ndarray:
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    if x.size == 0:
        raise ValueError(f"{name}: no values to bootstrap")
    return x


def _over_rows(statistic: Callable, samples: np.ndarray) -> np.ndarray:
    """statistic applied to each row of (n_boot, n) samples; vectorised when it takes ``axis``."""
    try:
        out = np.asarray(statistic(samples, axis=1), dtype=np.float64)
        if out.shape == (samples.shape[0],):
            return out
    except TypeError:
        pass
    return np.array([statistic(row) for row in samples], dtype=np.float64)


def percentile_interval(boot: np.ndarray, ci: float, axis: int | None = None) -> tuple:
    """The (1-ci)/2 and (1+ci)/2 percentiles of resampled statistics (along ``axis``)."""
    return np.percentile(boot, [100.0 * (1.0 - ci) / 2.0, 100.0 * (1.0 + ci) / 2.0], axis=axis)


#: resamples of every interval the report states: enough that a 95% bound moves by a few
#: hundredths of its interval's width from one resampling seed to another
N_BOOT = 20_000
#: how many standard errors of the resampling a bound must clear 0 by for a verdict
RESAMPLING_Z = 3.0


def bound_limits(resampled, ci: float, z: float = RESAMPLING_Z) -> tuple[float, float]:
    """How far the interval's two bounds can sit from where infinitely many resamples would put
    them: (the low end of the lower bound, the high end of the upper bound).

    The p-percentile of n resamples estimates the bootstrap distribution's p-quantile; by the
    binomial count of resamples below that quantile, the order statistics at ranks
    n p -/+ z sqrt(n p (1 - p)) enclose it with the confidence of z normal standard errors
    (distribution-free). A bound is clear of 0 when that whole range is: with 2 000
    resamples a lower bound of +0.4 can be -0.5 under another seed. Too few resamples for
    those ranks (n p below z sqrt(n p (1 - p))): the range is unbounded (-inf, +inf), so no
    bound is clear of 0."""
    d = np.sort(np.asarray(resampled, dtype=np.float64).reshape(-1))
    n = d.size
    if n == 0:
        raise ValueError("bound_limits: no resampled values")
    p = (1.0 - ci) / 2.0
    spread = z * np.sqrt(n * p * (1.0 - p))
    low_rank = int(np.floor(n * p - spread))
    high_rank = n - 1 - low_rank  # mirrored: the same count of resamples beyond it
    if low_rank < 0:
        return -np.inf, np.inf
    return float(d[low_rank]), float(d[high_rank])


def bootstrap_p_value(resampled) -> float:
    """Two-sided p-value of "the difference is 0" from the resampled differences of its
    percentile interval: twice the smaller share of resamples at or beyond 0 on either side,
    counted as a Monte Carlo p-value is ((k + 1) / (n + 1), never 0 from finitely many
    resamples). It is the interval's test: the (1 - alpha) interval excludes 0 where this is
    below alpha, up to that count and the percentile's interpolation."""
    d = np.asarray(resampled, dtype=np.float64).reshape(-1)
    if d.size == 0:
        raise ValueError("bootstrap_p_value: no resampled values")
    tail = min(int(np.count_nonzero(d <= 0.0)), int(np.count_nonzero(d >= 0.0)))
    return float(min(1.0, 2.0 * (tail + 1) / (d.size + 1)))


def benjamini_hochberg(p_values, q: float, any_dependence: bool = False) -> np.ndarray:
    """Which of m hypotheses the Benjamini-Hochberg step-up procedure rejects at false
    discovery rate ``q``: with p sorted, every one up to the largest rank k whose p_(k) <=
    k q / m (a boolean per p-value, in the given order). It holds the rate for independent
    tests and for positively dependent ones; ``any_dependence``: the Benjamini-Yekutieli
    procedure instead, which holds it under any dependence by dividing q by 1 + 1/2 + ... + 1/m."""
    if not 0.0 < q < 1.0:
        raise ValueError(f"q must lie in (0, 1), got {q}")
    p = np.asarray(p_values, dtype=np.float64).reshape(-1)
    if np.any(~np.isfinite(p)) or np.any((p < 0.0) | (p > 1.0)):
        raise ValueError("p-values must lie in [0, 1]")
    if any_dependence:
        q = q / float(np.sum(1.0 / np.arange(1, p.size + 1))) if p.size else q
    order = np.argsort(p, kind="stable")
    below = p[order] <= q * np.arange(1, p.size + 1) / max(p.size, 1)
    rejected = np.zeros(p.size, dtype=bool)
    if below.any():
        rejected[order[: np.flatnonzero(below)[-1] + 1]] = True
    return rejected


def bootstrap_ci(
    values, statistic: Callable = np.mean, n_boot: int = 2000, ci: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(point, low, high): statistic of the values and its percentile-bootstrap interval."""
    _check(n_boot, ci)
    x = _sample(values, "bootstrap_ci")
    rng = np.random.default_rng(seed)
    boot = _over_rows(statistic, x[rng.integers(0, x.size, size=(int(n_boot), x.size))])
    low, high = percentile_interval(boot, ci)
    return float(statistic(x)), float(low), float(high)


def bootstrap_difference(
    a, b, statistic: Callable = np.mean, n_boot: int = 2000, ci: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(diff, low, high) for statistic(a) - statistic(b), the two groups resampled independently
    (they are different runs, not pairs)."""
    _check(n_boot, ci)
    xa, xb = _sample(a, "bootstrap_difference (a)"), _sample(b, "bootstrap_difference (b)")
    index_a, index_b = independent_indices(xa.size, xb.size, n_boot, seed)
    low, high = percentile_interval(_over_rows(statistic, xa[index_a]) - _over_rows(statistic, xb[index_b]), ci)
    return float(statistic(xa) - statistic(xb)), float(low), float(high)


def bootstrap_indices(n: int, n_boot: int = 2000, seed: int = 0, strata=None) -> np.ndarray:
    """(n_boot, n) run indices, one resample per row: each position k is filled by a run drawn
    with replacement from the runs of k's stratum (``strata``: one label per run; None: one
    stratum, where the draws are those of ``bootstrap_ci`` with the same seed)."""
    n, n_boot = int(n), int(n_boot)
    if n < 1:
        raise ValueError("bootstrap_indices: no runs to resample")
    rng = np.random.default_rng(seed)
    if strata is None:
        return rng.integers(0, n, size=(n_boot, n))
    labels = np.asarray(strata).reshape(-1)
    if labels.size != n:
        raise ValueError(f"strata: one label per run needed, got {labels.size} for {n} runs")
    out = np.empty((n_boot, n), dtype=np.int64)
    for label in dict.fromkeys(labels.tolist()):  # first-seen order: deterministic
        members = np.flatnonzero(labels == label)
        out[:, members] = members[rng.integers(0, members.size, size=(n_boot, members.size))]
    return out


def independent_indices(n_a: int, n_b: int, n_boot: int = 2000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Run indices of two unpaired samples, (n_boot, n_a) and (n_boot, n_b), drawn one after
    the other from one generator (those of ``bootstrap_difference``)."""
    rng = np.random.default_rng(seed)
    return rng.integers(0, int(n_a), size=(int(n_boot), int(n_a))), rng.integers(0, int(n_b), size=(int(n_boot), int(n_b)))


def paired_bootstrap_difference(
    a, b, statistic: Callable = np.mean, n_boot: int = 2000, ci: float = 0.95, seed: int = 0, strata=None
) -> tuple[float, float, float]:
    """(diff, low, high) for statistic(a) - statistic(b) where a[r] and b[r] are a pair: every
    resample takes the same indices from both, so what the pair shares (its task) cancels."""
    _check(n_boot, ci)
    xa, xb = _sample(a, "paired_bootstrap_difference (a)"), _sample(b, "paired_bootstrap_difference (b)")
    if xa.size != xb.size:
        raise ValueError(f"paired samples need equal sizes, got {xa.size} and {xb.size}")
    index = bootstrap_indices(xa.size, n_boot, seed, strata)
    low, high = percentile_interval(_over_rows(statistic, xa[index]) - _over_rows(statistic, xb[index]), ci)
    return float(statistic(xa) - statistic(xb)), float(low), float(high)


def iqm(values, axis: int | None = None):
    """Interquartile mean: the mean of the middle 50% (rliable's ``aggregate_iqm``, scipy's
    ``trim_mean`` cutting 25% at each end); ``axis`` as in NumPy, for a matrix of resamples."""
    from scipy.stats import trim_mean

    return trim_mean(np.asarray(values, dtype=np.float64), 0.25, axis=axis)


def probability_of_improvement(x, y, axis_samples: bool = False):
    """P(X > Y) of rliable (Agarwal et al. 2021): the share of pairs (x_i, y_j) with
    x_i > y_j, ties counting a half (the Mann-Whitney U statistic over n_x n_y). With
    ``axis_samples`` the inputs are (resamples, runs) matrices and one value per row returns."""
    xs, ys = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if not axis_samples:
        xs, ys = xs.reshape(1, -1), ys.reshape(1, -1)
    greater = (xs[:, :, None] > ys[:, None, :]).mean(axis=(1, 2))
    ties = (xs[:, :, None] == ys[:, None, :]).mean(axis=(1, 2))
    out = greater + 0.5 * ties
    return out if axis_samples else float(out[0])


def performance_profile(scores, taus) -> np.ndarray:
    """rliable's run-score distribution: for each threshold tau, the share of runs whose score
    exceeds tau (a (..., runs) array gives (..., taus))."""
    s = np.asarray(scores, dtype=np.float64)
    return (s[..., :, None] > np.asarray(taus, dtype=np.float64)).mean(axis=-2)


def curve_with_band(
    returns, n_boot: int = 2000, ci: float = 0.95, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-episode mean over runs and its percentile-bootstrap band, each of shape (episodes,).
    One resample of runs is one row of multinomial counts, so all resampled mean curves are
    ``weights @ returns`` at once."""
    _check(n_boot, ci)
    r = _runs_by_episodes(returns)
    n = r.shape[0]
    rng = np.random.default_rng(seed)
    weights = rng.multinomial(n, np.full(n, 1.0 / n), size=int(n_boot)) / n  # (n_boot, runs)
    low, high = percentile_interval(weights @ r, ci, axis=0)
    return r.mean(axis=0), low, high


def _runs_by_episodes(returns) -> np.ndarray:
    r = np.asarray(returns, dtype=np.float64)
    if r.ndim != 2 or r.shape[0] == 0 or r.shape[1] == 0:
        raise ValueError(f"expected a non-empty (runs, episodes) array, got shape {r.shape}")
    return r


def metric_window(n_episodes: int) -> int:
    """Episodes in the jumpstart / long-run window: 10% of them, at least one."""
    return max(1, int(n_episodes) // 10)


def jumpstart(returns) -> np.ndarray:
    """Per run: mean return over the first 10% of episodes."""
    r = _runs_by_episodes(returns)
    return r[:, : metric_window(r.shape[1])].mean(axis=1)


def long_run(returns) -> np.ndarray:
    """Per run: mean return over the last 10% of episodes."""
    r = _runs_by_episodes(returns)
    return r[:, -metric_window(r.shape[1]) :].mean(axis=1)


def area_under_curve(returns) -> np.ndarray:
    """Per run: mean return over all episodes (the area under the learning curve per episode)."""
    return _runs_by_episodes(returns).mean(axis=1)


def bump_rate(bumps, lengths) -> np.ndarray:
    """Per run: its bumps over its steps, over all the episodes given ((runs, episodes) each;
    a run of no steps: 0)."""
    return _runs_by_episodes(bumps).sum(axis=1) / np.maximum(_runs_by_episodes(lengths).sum(axis=1), 1)


#: metric name (as used by claims and the report) -> per-run function
METRICS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "jumpstart": jumpstart,
    "long_run": long_run,
    "auc": area_under_curve,
}
METRIC_DESCRIPTIONS = {
    "jumpstart": "jumpstart: mean return over the first 10% of episodes",
    "long_run": "long run: mean return over the last 10% of episodes",
    "auc": "area under the curve: mean return over all episodes",
}


def normalised_score(returns, optimal, worst: float) -> np.ndarray:
    """(return - worst) / (optimal - worst) per run: 0 for an episode that never reaches the
    goal (``worst``: the family's ``worst_return``), 1 for an optimal one. The plain ratio
    return / optimal is not used because Five Rooms' optimal returns run from 46 down to -8:
    they cross 0, where the ratio is undefined or flips sign."""
    r = _runs_by_episodes(returns)
    opt = np.asarray(optimal, dtype=np.float64).reshape(-1)
    if opt.shape != (r.shape[0],):
        raise ValueError(f"need one optimal return per run: {opt.shape[0]} for {r.shape[0]} runs")
    if np.any(opt <= worst):
        raise ValueError(f"optimal returns must exceed the worst return {worst}")
    return (r - worst) / (opt - worst)[:, None]


def moving_average(values, window: int) -> np.ndarray:
    """Trailing mean over the last ``window`` entries along the last axis; the first entries
    average what exists so far, so the curve keeps its length and its jumpstart."""
    x = np.asarray(values, dtype=np.float64)
    window = int(window)
    if window <= 1:
        return x.copy()
    csum = np.cumsum(x, axis=-1)
    out = csum.copy()
    out[..., window:] = csum[..., window:] - csum[..., :-window]
    counts = np.minimum(np.arange(1, x.shape[-1] + 1), window)
    return out / counts
