"""Interval estimates and learning-curve metrics over runs.

All intervals are percentile bootstraps over runs: resample the runs of a curve with
replacement, recompute the statistic, and take the (1-ci)/2 and (1+ci)/2 percentiles of the
resampled statistics. Runs are the independent unit (each has its own door configuration and
seed), so episodes are never resampled on their own. Written here rather than through rliable,
whose bootstrap loops over resamples in Python: ``curve_with_band`` draws all resamples as one
(n_boot, runs) matrix of multinomial weights, so 2000 resamples of 100 runs x 1000 episodes is
one matrix product. Every function is deterministic given its ``seed``.

Metrics take a (runs, episodes) array and return one value per run; the window of
``jumpstart`` and ``long_run`` is the first / last 10% of episodes (at least one).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

#: return of an episode that never reaches the goal: -1 on each of the 500 steps (docs/design.md section 2)
WORST_RETURN = -500.0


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


def _percentiles(boot: np.ndarray, ci: float, axis: int | None = None) -> tuple:
    return np.percentile(boot, [100.0 * (1.0 - ci) / 2.0, 100.0 * (1.0 + ci) / 2.0], axis=axis)


def bootstrap_ci(
    values, statistic: Callable = np.mean, n_boot: int = 2000, ci: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(point, low, high): statistic of the values and its percentile-bootstrap interval."""
    _check(n_boot, ci)
    x = _sample(values, "bootstrap_ci")
    rng = np.random.default_rng(seed)
    boot = _over_rows(statistic, x[rng.integers(0, x.size, size=(int(n_boot), x.size))])
    low, high = _percentiles(boot, ci)
    return float(statistic(x)), float(low), float(high)


def bootstrap_difference(
    a, b, statistic: Callable = np.mean, n_boot: int = 2000, ci: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(diff, low, high) for statistic(a) - statistic(b), the two groups resampled independently
    (they are different runs, not pairs)."""
    _check(n_boot, ci)
    xa, xb = _sample(a, "bootstrap_difference (a)"), _sample(b, "bootstrap_difference (b)")
    rng = np.random.default_rng(seed)
    boot_a = _over_rows(statistic, xa[rng.integers(0, xa.size, size=(int(n_boot), xa.size))])
    boot_b = _over_rows(statistic, xb[rng.integers(0, xb.size, size=(int(n_boot), xb.size))])
    low, high = _percentiles(boot_a - boot_b, ci)
    return float(statistic(xa) - statistic(xb)), float(low), float(high)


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
    low, high = _percentiles(weights @ r, ci, axis=0)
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


def normalised_score(returns, optimal, worst: float = WORST_RETURN) -> np.ndarray:
    """(return - worst) / (optimal - worst) per run: 0 for an episode that never reaches the
    goal, 1 for an optimal one. The plain ratio return / optimal is not used because optimal
    returns run from 46 down to -8: they cross 0, where the ratio is undefined or flips sign."""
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
