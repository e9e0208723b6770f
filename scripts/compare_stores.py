"""One study's curves in two results stores, paired run by run.

    .venv/bin/python scripts/compare_stores.py docs/results/neural-claims-300/claims.sqlite \
        docs/results/neural-claims/claims.sqlite --study neural-claims

Two stores that planned a study alike (the same study name and seed: the same targets, seeds
and advisors) but computed it with something else changed, a pool trained longer say, hold
pairs: run r of a curve in A and in B. For each curve both stores hold, the script checks that
every pair has the same target and seed, then prints each store's mean of the metric and the
paired difference A - B with its percentile-bootstrap interval (the report's settings: 20 000
resamples, 95 %, seed 0), the pairs whose returns are the same in every episode (in Five Rooms
mostly runs that never reach the goal in either store; scripts/same_rows.py compares whole
rows), and each store's share of episodes above the family's worst return (in Five Rooms: the
episodes that reach the goal). Both stores are opened read-only. The last
line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from multiadvisor.experiments import stats
from multiadvisor.experiments.store import ResultsStore
from multiadvisor.families import get_family


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("a", help="results store A")
    parser.add_argument("b", help="results store B")
    parser.add_argument("--study", required=True, help="the study both stores hold")
    parser.add_argument("--metric", choices=sorted(stats.METRICS), default="auc", help="per-run metric (default auc)")
    parser.add_argument("--n-boot", type=int, default=stats.N_BOOT, help="bootstrap resamples")
    args = parser.parse_args(argv)
    if args.n_boot < 1:
        parser.error("--n-boot must be at least 1")
    return args


def load(path: str, study: str) -> tuple[dict[str, dict[str, tuple]], str]:
    """curve -> run key -> (target and seed, returns) of the study's done runs, and its family.
    SystemExit for a store that cannot be read, or a study name it holds under no or several
    (profile, family, seed)."""
    try:
        with ResultsStore.open_existing(path) as store:
            found = [s for s in store.studies() if s["name"] == study]
            if len(found) != 1:
                raise SystemExit(f"{path}: {len(found)} studies named {study!r} (one needed)")
            curves: dict[str, dict[str, tuple]] = {}
            for run in store.runs(study_id=found[0]["id"]):
                pair = ((run["member_i"], run["member_j"], run["seed"]), store.episodes(run["id"])["return"])
                curves.setdefault(run["curve"], {})[run["run_key"]] = pair
    except ValueError as error:  # a missing or foreign store, as ResultsStore says
        raise SystemExit(str(error)) from None
    return curves, found[0]["family"]


def compare(a: dict, b: dict, metric: str, worst: float | None, n_boot: int = stats.N_BOOT) -> dict[str, dict]:
    """Per curve both hold with at least one run key in common: the metric's means, the paired
    difference A - B [interval], the pairs with the same returns, the shares of episodes above
    ``worst`` (None where the family has no worst return). SystemExit where a pair differs in
    target or seed."""
    out = {}
    for curve in [c for c in a if c in b]:
        keys = sorted(set(a[curve]) & set(b[curve]))
        if not keys:
            continue
        unlike = [k for k in keys if a[curve][k][0] != b[curve][k][0]]
        if unlike:
            raise SystemExit(f"curve {curve!r}: runs {', '.join(unlike[:3])} have other targets or seeds "
                             "in the two stores: not pairs")
        ra = np.stack([a[curve][k][1] for k in keys]).astype(float)
        rb = np.stack([b[curve][k][1] for k in keys]).astype(float)
        ma, mb = stats.METRICS[metric](ra), stats.METRICS[metric](rb)
        diff, low, high = stats.paired_bootstrap_difference(ma, mb, n_boot=n_boot)
        out[curve] = {"pairs": len(keys), "a": float(np.mean(ma)), "b": float(np.mean(mb)),
                      "difference": [diff, low, high], "same_returns": int(sum(np.array_equal(x, y) for x, y in zip(ra, rb))),
                      "goal_a": None if worst is None else float(np.mean(ra > worst)),
                      "goal_b": None if worst is None else float(np.mean(rb > worst))}
    return out


def main(argv=None) -> None:
    args = parse_args(argv)
    (a, family), (b, _) = load(args.a, args.study), load(args.b, args.study)
    worst = get_family(family).worst_return
    result = compare(a, b, args.metric, worst, args.n_boot)
    if not result:
        raise SystemExit(f"study {args.study!r}: no curve with runs of the same key in both stores")
    for curve, r in result.items():
        d = r["difference"]
        goal = "" if worst is None else f"  goal A {100 * r['goal_a']:.1f} %  B {100 * r['goal_b']:.1f} %"
        print(f"{curve:40s} {args.metric} A {r['a']:7.1f}  B {r['b']:7.1f}  A - B {d[0]:+7.1f} [{d[1]:+.1f}, {d[2]:+.1f}]"
              f"  ({r['pairs']} pairs, {r['same_returns']} with the same returns){goal}")
    print(json.dumps({"a": args.a, "b": args.b, "study": args.study, "metric": args.metric, "curves": result}))


if __name__ == "__main__":
    sys.exit(main())
