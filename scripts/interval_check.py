"""Whether a report's verdicts rest on the narrowness of percentile intervals of few runs.

    .venv/bin/python scripts/interval_check.py docs/results/rho-map/rho-map.sqlite

Every comparison the report of the store judges (the paper's claims, a study file's [[compare]]
tables, the safety comparisons against no advice, a rho map's claims and its cells against no
advice) is judged again with Student's t interval of the mean difference: of the pairs'
differences where the runs are pairs, Welch's for unpaired curves. The t interval keeps its
level for normal differences at any number of runs, where the percentile bootstrap's of 10
pairs misses a zero effect about 10 % of the time at 95 % (docs/design.md, section 12). Prints,
per kind of comparison, how many are shown (holds or contradicted) by the report's rule, by the
t interval, and by both, and each comparison the two rules decide differently, with both
intervals; the last line is a JSON summary. The store is opened read-only.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from scipy import stats as scipy_stats

from multiadvisor.experiments import analysis, rho_map_render
from multiadvisor.experiments.claims import CONTRADICTED, HOLDS, NOT_RUN, NOT_SHOWN
from multiadvisor.experiments.comparisons import MIN_RUNS, pair_runs
from multiadvisor.experiments.report import counted_rows
from multiadvisor.experiments.store import ResultsStore


def t_interval(a: np.ndarray, b: np.ndarray, paired: bool, ci: float) -> tuple[float, float, float]:
    """(mean difference, low, high): Student's t interval of the mean of the pairs' differences,
    or Welch's of the difference of two means; (diff, nan, nan) with fewer than MIN_RUNS."""
    if paired:
        d = a - b
        if d.size < MIN_RUNS:
            return float(d.mean()), np.nan, np.nan
        half = scipy_stats.t.ppf((1 + ci) / 2, d.size - 1) * d.std(ddof=1) / np.sqrt(d.size)
        return float(d.mean()), float(d.mean() - half), float(d.mean() + half)
    diff = float(a.mean() - b.mean())
    if min(a.size, b.size) < MIN_RUNS:
        return diff, np.nan, np.nan
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    if va + vb == 0:
        return diff, diff, diff
    dof = (va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1))
    half = scipy_stats.t.ppf((1 + ci) / 2, dof) * np.sqrt(va + vb)
    return diff, diff - half, diff + half


def t_outcome(low: float, high: float) -> str:
    if low > 0:
        return HOLDS
    if high < 0:
        return CONTRADICTED
    return NOT_SHOWN


def judged(data: dict) -> list[tuple[str, int, str, dict]]:
    """(kind, study id, metric, comparison) of every comparison the report's data judges, each
    once: a comparison two claims share, and a twin's in the safety table and the cells against
    no advice (the runs of a count a pool caps, which the report counts once there too), are
    left out the second time."""
    out = []
    for claim in data["claims"]:
        for result in claim["results"]:
            out += [("claims", result["study_id"], c["metric"], c) for c in result["comparisons"]]
    for study in data["studies"]:
        out += [("compare tables", study["id"], c["metric"], c) for c in study.get("comparisons", [])]
        safety = study.get("safety", {})
        out += [("safety", study["id"], c["metric"], c) for label, counted in counted_rows(safety).items()
                if counted == label for c in safety[label].values()]
    for rho_map in data["maps"]:
        repeated = rho_map_render._repeated(rho_map)
        sets = [("map claims", claim) for claim in rho_map["claims"]]
        if rho_map.get("against_none"):
            sets.append(("map cells against no advice", rho_map["against_none"]))
        out += [(kind, rho_map["study_id"], claim["metric"], c) for kind, claim in sets
                for entry in claim["per_rho"] for c in entry["comparisons"]
                if kind == "map claims" or c["a"] not in repeated]  # its cells as its report counts them
    seen, unique = set(), []
    for kind, study_id, metric, comp in out:  # a comparison two claims share (claims 1 and 2), once
        key = (kind, study_id, comp["a"], comp["b"], metric, comp.get("quantity", "return"))
        if comp["outcome"] != NOT_RUN and key not in seen:
            seen.add(key)
            unique.append((kind, study_id, metric, comp))
    return unique


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("db", help="a results store (SQLite)")
    parser.add_argument("--ci", type=float, default=0.95, help="interval level (default 0.95, the report's)")
    args = parser.parse_args(argv)
    data = analysis.analyse(args.db, optimal_return=None, ci=args.ci)
    with ResultsStore.open_existing(args.db) as store:
        studies = {s.row["id"]: s for s in analysis._load(store, None)[0]}
    counts: dict[str, dict[str, int]] = {}
    differ = []
    for kind, study_id, metric, comp in judged(data):
        study = studies[study_id]
        quantity = comp.get("quantity", "return")
        roles = (study.row.get("definition_json") or {}).get("curve_roles", {})  # a capped count's labels
        curve_a, curve_b = (study.curves[roles.get(label, label)] for label in (comp["a"], comp["b"]))
        a = analysis._per_run(curve_a, metric, quantity)
        b = analysis._per_run(curve_b, metric, quantity)
        rows_a, rows_b, _ = pair_runs(curve_a, curve_b)
        paired = bool(rows_a)
        diff, low, high = t_interval(a[rows_a] if paired else a, b[rows_b] if paired else b, paired, args.ci)
        outcome = t_outcome(low, high)
        shown = {"report": comp["outcome"] != NOT_SHOWN, "t": outcome != NOT_SHOWN}
        tally = counts.setdefault(kind, {"judged": 0, "shown by the report": 0, "shown by t": 0, "shown by both": 0})
        tally["judged"] += 1
        tally["shown by the report"] += shown["report"]
        tally["shown by t"] += shown["t"]
        tally["shown by both"] += shown["report"] and outcome == comp["outcome"]
        if outcome != comp["outcome"]:
            differ.append({"kind": kind, "study": study.row["name"], "a": comp["a"], "b": comp["b"], "metric": metric,
                           "quantity": quantity, "report": comp["outcome"], "t": outcome,
                           "bootstrap": [comp["diff"]["value"], comp["diff"]["low"], comp["diff"]["high"]],
                           "t_interval": [diff, low, high]})
    for kind, tally in counts.items():
        print(f"{kind}: " + ", ".join(f"{n} {what}" for what, n in tally.items()))
    for d in differ:
        print(f"  {d['study']}: {d['a']} - {d['b']} ({d['metric']} of {d['quantity']}): report {d['report']} "
              f"{d['bootstrap'][0]:.4g} [{d['bootstrap'][1]:.4g}, {d['bootstrap'][2]:.4g}], t {d['t']} "
              f"[{d['t_interval'][1]:.4g}, {d['t_interval'][2]:.4g}]")
    print(json.dumps({"store": args.db, "ci": args.ci, "counts": counts, "differ": differ}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
