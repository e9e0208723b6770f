"""Comparing the runs of two curves: intervals of one curve's metric, the planner's pairs
(run r of both curves), and the difference of means (paired where the runs are pairs) with
rliable's interquartile means and probability of improvement beside it."""

from __future__ import annotations

import re

import numpy as np

from multiadvisor.experiments import stats
from multiadvisor.experiments.claims import CONTRADICTED, HOLDS, NOT_SHOWN, comparison_outcome, within_resampling_error

_RUN_INDEX = re.compile(r"-(\d+)$")  # the planner's run keys end in the run index r: "...-007"
#: fewer runs than this in a curve (or pairs) and its interval says nothing: 'not shown'
MIN_RUNS = 2


def interval(values: np.ndarray, boot: dict) -> dict:
    point, low, high = stats.bootstrap_ci(values, **boot)
    return {"value": point, "low": low, "high": high, "runs": int(np.size(values))}


def iqm_interval(values: np.ndarray, boot: dict) -> dict:
    """rliable's IQM and its stratified-bootstrap interval (one stratum: the curve's runs)."""
    from rliable.metrics import aggregate_iqm

    index = stats.bootstrap_indices(values.size, boot["n_boot"], boot["seed"])
    low, high = stats.percentile_interval(stats.iqm(values[index], axis=1), boot["ci"])
    return {"value": float(aggregate_iqm(values[:, None])), "low": float(low), "high": float(high),
            "runs": int(values.size)}


def run_index(run: dict) -> int | None:
    match = _RUN_INDEX.search(run["run_key"])
    return int(match.group(1)) if match else None


def task(run: dict) -> tuple:
    member = (run.get("curve_json") or {}).get("member")
    return ("member", member) if member is not None else ("columns", run["member_i"], run["member_j"])


def pair_runs(curve_a, curve_b) -> tuple[list[int], list[int], str]:
    """(rows of A, rows of B, note) of the planner's pairs (each curve has ``runs``, its run rows): run r of both curves (matched by
    the run key's index suffix), checked to share their target and seed. Empty lists, with
    the reason in the note, when the curves are not paired."""
    index_a = [run_index(r) for r in curve_a.runs]
    index_b = [run_index(r) for r in curve_b.runs]
    if None in index_a or None in index_b:
        return [], [], "run keys carry no run index"
    if len(set(index_a)) != len(index_a) or len(set(index_b)) != len(index_b):
        return [], [], "a run index repeats within a curve"
    row_a = {r: k for k, r in enumerate(index_a)}
    row_b = {r: k for k, r in enumerate(index_b)}
    shared = sorted(set(row_a) & set(row_b))
    if not shared:
        return [], [], "no run index in both curves"
    for r in shared:
        run_a, run_b = curve_a.runs[row_a[r]], curve_b.runs[row_b[r]]
        if task(run_a) != task(run_b) or run_a["seed"] != run_b["seed"]:
            return [], [], f"run {r} of the two curves differs in target or seed"
    return [row_a[r] for r in shared], [row_b[r] for r in shared], ""


def compare(values_a: np.ndarray, values_b: np.ndarray, rows_a: list[int], rows_b: list[int], boot: dict) -> dict:
    """The difference of means (paired where ``rows_a``/``rows_b`` give the pairs) with the
    resampling error of its bounds (``stats.bound_limits``: ``low_limit``, ``high_limit``) and
    its two-sided p-value (``stats.bootstrap_p_value``: ``p``), the IQMs and their difference,
    and the probability of improvement P(A > B), each with its interval. The resamples are those of ``stats.paired_bootstrap_difference`` (or, unpaired,
    ``stats.bootstrap_difference``) with the same seed."""
    from rliable.metrics import probability_of_improvement

    n_boot, seed, ci = boot["n_boot"], boot["seed"], boot["ci"]
    paired = bool(rows_a)
    if paired:
        a, b = values_a[rows_a], values_b[rows_b]
        index_a = index_b = stats.bootstrap_indices(a.size, n_boot, seed)
    else:
        a, b = values_a, values_b
        index_a, index_b = stats.independent_indices(a.size, b.size, n_boot, seed)
    resampled_a, resampled_b = a[index_a], b[index_b]  # (n_boot, runs) each, shared by the three statistics
    resampled = resampled_a.mean(axis=1) - resampled_b.mean(axis=1)
    low, high = stats.percentile_interval(resampled, ci)
    low_limit, high_limit = stats.bound_limits(resampled, ci)
    p_value = stats.bootstrap_p_value(resampled)
    iqm_low, iqm_high = stats.percentile_interval(stats.iqm(resampled_a, axis=1) - stats.iqm(resampled_b, axis=1), ci)
    poi_low, poi_high = stats.percentile_interval(
        stats.probability_of_improvement(resampled_a, resampled_b, axis_samples=True), ci)
    return {
        "diff": {"value": float(a.mean() - b.mean()), "low": float(low), "high": float(high),
                 "low_limit": low_limit, "high_limit": high_limit, "p": p_value},
        "paired": paired,
        "pairs": len(rows_a),
        "iqm_diff": {"value": float(stats.iqm(a) - stats.iqm(b)), "low": float(iqm_low), "high": float(iqm_high)},
        "probability_of_improvement": {"value": float(probability_of_improvement(a[:, None], b[:, None])),
                                       "low": float(poi_low), "high": float(poi_high)},
    }


def fdr_kept(comparisons: list[dict], q: float, any_dependence: bool = False) -> list[bool]:
    """Which of a family of judged comparisons the Benjamini-Hochberg procedure (or with
    ``any_dependence`` the Benjamini-Yekutieli one) keeps at false discovery rate ``q`` over the
    family (``stats.benjamini_hochberg`` on their p-values): one flag per comparison, set where
    its outcome is shown either way (holds or contradicted) and its p-value is rejected, so the
    kept are the procedure's rejections less any not shown. A comparison without a difference
    (not run) is not of the family."""
    family = [k for k, c in enumerate(comparisons) if "diff" in c]
    kept = [False] * len(comparisons)
    if family:
        rejected = stats.benjamini_hochberg([comparisons[k]["diff"]["p"] for k in family], q, any_dependence)
        for k, rejects in zip(family, rejected):
            kept[k] = bool(rejects) and comparisons[k]["outcome"] in (HOLDS, CONTRADICTED)
    return kept


def too_few_runs(compared: dict, runs_a: int, runs_b: int) -> bool:
    """Whether a comparison (``compare``'s result) rests on fewer than MIN_RUNS runs or pairs."""
    return min(runs_a, runs_b) < MIN_RUNS or (compared["paired"] and compared["pairs"] < MIN_RUNS)


def judge(compared: dict, runs_a: int, runs_b: int) -> None:
    """Sets the ``outcome`` of a comparison (``compare``'s result, updated in place), with a
    ``note`` where too few runs, or a bound within its resampling error of 0, decide nothing."""
    if too_few_runs(compared, runs_a, runs_b):
        compared.update(outcome=NOT_SHOWN, note=f"fewer than {MIN_RUNS} runs in a curve")
        return
    compared["outcome"] = comparison_outcome(compared["diff"])
    if within_resampling_error(compared["diff"]):
        compared["note"] = "the interval's bound is within its resampling error of 0"
