"""A growing pool's chains against agents from scratch of another store, over the first episodes.

    .venv/bin/python scripts/growing_baseline.py docs/results/neural-growing/neural-growing.sqlite \
        --seed 0 --baseline docs/results/neural-rho-map/neural-rho-map.sqlite --baseline-study pool

A growing pool has few agents from scratch (its first `start`); a pool of the same learner
from scratch, on other targets, is a larger baseline. Prints, for each curve of the growing
study and for the baseline study's agents cut to the growing study's episode count, the mean
return over those episodes (AUC) with its percentile-bootstrap interval (20 000 resamples,
95 %, seed 0, as the report's), each chain minus the baseline (unpaired: other targets), and
one chain minus another, paired by agent (agent k of every chain has the same target and seed).
On Five Rooms it also prints the mean shortest-path length of each curve's targets and each
chain minus the baseline at equal paths: the difference less the baseline's slope of AUC on
path length (least squares) times the difference in mean path length, its interval from the
same resamples with the slope refitted in each.
``--seed`` picks the growing study of one seed, or, given several times, pools theirs;
``--baseline-curve`` picks the curve of agents from scratch of a baseline study that has
several, ``--baseline-seed`` its seed(s). Where the baseline has agents of a chain's targets,
JAX seeds, learner and episodes (a growing study of the same name, seed, family and size with
more agents from scratch), each chain is also compared with them paired, over all pairs and
over the first and the second half of the chain's agents, and the second half's gain less the
first's (the halves' pairs resampled apart), above 0 where the later agents gain more (from more
advisors, or from what some earlier ones are: a trapped agent of the first half lowers it).
``--quantity bumps`` compares the wall bumps per episode instead of the return (the paper's
"safer": a difference below 0 is bumps a chain saves, and the halves' line is above 0 where the
later agents bump more), ``--quantity bump-rate`` the bumps per step (a run's bumps over its
steps: an agent that reaches its goal sooner has fewer steps to bump in, which this takes
out), with the same intervals and pairs.
Both stores are opened read-only.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from multiadvisor.envs.paths import shortest_path_length
from multiadvisor.experiments import stats
from multiadvisor.experiments.store import ResultsStore


def _curves(path: str, study: str, seeds: list[int] | None = None) -> dict[str, list[dict]]:
    """Curve label -> runs of the study named ``study``: of its one seed, or of each of
    ``seeds`` pooled (each run tagged with its study's seed and family)."""
    with ResultsStore.open_existing(path) as store:
        rows = [r for r in store.studies() if r["name"] == study and (seeds is None or r["seed"] in seeds)]
        if len(rows) != (1 if seeds is None else len(set(seeds))):
            where = "" if seeds is None else f" of seed {', '.join(map(str, sorted(set(seeds))))}"
            raise SystemExit(f"{path}: {len(rows)} studies named {study!r}{where}; need one a seed "
                             "(--seed picks them)")
        curves: dict[str, list[dict]] = {}
        for row in rows:
            for run in store.runs(study_id=int(row["id"])):
                curves.setdefault(run["curve"], []).append({**run, "study_seed": row["seed"], "study_family": row["family"]})
    return curves


def path_adjusted_difference(a, a_paths, b, b_paths, n_boot: int, seed: int = 0, ci: float = 0.95):
    """(diff, low, high): mean(a) - mean(b) less slope x (mean(a_paths) - mean(b_paths)), the slope
    that of b's values (AUC, or bumps) on its targets' shortest-path lengths (least squares),
    refitted in every resample; the two samples resampled independently. None where b's paths
    are all one length."""
    a, a_paths, b, b_paths = (np.asarray(x, dtype=float) for x in (a, a_paths, b, b_paths))

    def adjusted(ia, ib):  # rows of indices: one estimate per row
        xb, pb = b[ib], b_paths[ib]
        dp = pb - pb.mean(axis=-1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            slope = np.sum(dp * (xb - xb.mean(axis=-1, keepdims=True)), axis=-1) / np.sum(dp * dp, axis=-1)
        return a[ia].mean(axis=-1) - xb.mean(axis=-1) - slope * (a_paths[ia].mean(axis=-1) - pb.mean(axis=-1))

    if np.ptp(b_paths) == 0:
        return None
    point = float(adjusted(np.arange(a.size), np.arange(b.size)))
    index_a, index_b = stats.independent_indices(a.size, b.size, n_boot, seed)
    boot = adjusted(index_a, index_b)
    low, high = stats.percentile_interval(boot[np.isfinite(boot)], ci)  # less resamples of one path length
    return point, float(low), float(high)


def _same_task(runs: list[dict], values, base_runs: list[dict], base) -> list[tuple[int, float, float]]:
    """(agent k, value, baseline value) for each run that has a baseline run of the same target,
    JAX seed, learner and episodes (a growing study of the same name, seed, family and size with
    more agents from scratch has them: plan_growing draws its targets and keys from these alone)."""
    def task(run: dict) -> tuple:
        return (run["member_i"], run["member_j"], run["seed"], run["episodes"],
                json.dumps(run["config_json"], sort_keys=True))

    by_task = {task(r): v for r, v in zip(base_runs, base)}
    return [(int(r["run_key"].rsplit("-", 1)[-1]), v, by_task[task(r)]) for r, v in zip(runs, values)
            if task(r) in by_task]


def _paired_difference(pairs: list[tuple[int, float, float]], boot: dict) -> tuple[float, float, float]:
    """The paired difference (run minus its baseline run) of ``_same_task``'s pairs, with its interval."""
    return stats.paired_bootstrap_difference([a for _, a, _ in pairs], [b for _, _, b in pairs], **boot)


def _paths(runs: list[dict]) -> np.ndarray:
    """The shortest-path length of each Five Rooms run's target."""
    return np.array([shortest_path_length((r["member_i"], r["member_j"])) for r in runs], dtype=float)


#: what ``--quantity`` compares, and the words its lines say it in
QUANTITIES = {"return": "AUC", "bumps": "bumps per episode", "bump-rate": "bumps per step"}


def _per_run(path: str, runs: list[dict], episodes: int, quantity: str = "return") -> np.ndarray:
    """Each run's mean of ``quantity`` (an episode column) over its first ``episodes``, or for
    "bump-rate" its bumps over its steps in them."""
    with ResultsStore.open_existing(path) as store:
        table = store.episode_table([r["id"] for r in runs], episodes)
    if quantity == "bump-rate":
        return stats.bump_rate(table["bumps"], table["length"])
    return table[quantity].mean(axis=1)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("store", help="the store of the growing study")
    parser.add_argument("--study", default="growing", help="the growing study's name (default growing)")
    parser.add_argument("--seed", type=int, action="append",
                        help="the growing study's seed, where the store holds several; given again, the seeds' "
                             "runs are pooled")
    parser.add_argument("--baseline", required=True, help="a store with agents from scratch of the same learner")
    parser.add_argument("--baseline-study", default="pool", help="their study's name (default pool)")
    parser.add_argument("--baseline-curve", help="the curve of agents from scratch, where that study has several "
                                                 "(its label, e.g. 'no advice')")
    parser.add_argument("--baseline-seed", type=int, action="append",
                        help="the baseline study's seed, where its store holds several; given again, pooled")
    parser.add_argument("--quantity", choices=tuple(QUANTITIES), default="return",
                        help="the episodes' return (default; its mean is the AUC), their wall bumps, or the "
                             "bumps per step")
    parser.add_argument("--n-boot", type=int, default=20_000)
    args = parser.parse_args(argv)
    if args.n_boot < 1:
        parser.error("--n-boot must be at least 1")
    try:
        return _compare(args)
    except ValueError as error:  # a store that is missing or not one: named, no traceback
        raise SystemExit(str(error)) from None


def _compare(args) -> int:
    growing = _curves(args.store, args.study, args.seed)
    episodes = min(int(r["episodes"]) for runs in growing.values() for r in runs)
    curves = _curves(args.baseline, args.baseline_study, args.baseline_seed)
    if args.baseline_curve is not None:
        if args.baseline_curve not in curves:
            raise SystemExit(f"{args.baseline}: study {args.baseline_study!r} has no curve {args.baseline_curve!r}; "
                             f"its curves: {', '.join(map(repr, curves))}")
        curves = {args.baseline_curve: curves[args.baseline_curve]}
    (base_label, base_runs), *more = curves.items()
    if more:
        raise SystemExit(f"{args.baseline}: study {args.baseline_study!r} has several curves ({', '.join(map(repr, curves))}); "
                         "give one of agents from scratch with --baseline-curve")
    if base_runs[0]["advisor_ids_json"]:
        raise SystemExit(f"{args.baseline}: curve {base_label!r} of study {args.baseline_study!r} is advised; "
                         "the baseline is agents from scratch")
    if min(int(r["episodes"]) for r in base_runs) < episodes:
        raise SystemExit(f"{args.baseline}: its runs are shorter than the growing study's {episodes} episodes")
    base = _per_run(args.baseline, base_runs, episodes, args.quantity)
    measure = QUANTITIES[args.quantity]
    digits = 4 if args.quantity == "bump-rate" else 1  # bumps per step are about 0.1

    def interval(value: float, low: float, high: float) -> str:
        return f"{value:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"
    boot = dict(n_boot=args.n_boot, ci=0.95, seed=0)

    def show(label: str, values: np.ndarray) -> None:
        mean, low, high = stats.bootstrap_ci(values, **boot)
        print(f"{label}: {values.size} runs, {measure} over {episodes} episodes {interval(mean, low, high)}")

    five_rooms = all(r["study_family"] == "five_rooms" for runs in (base_runs, *growing.values()) for r in runs)
    base_paths = _paths(base_runs) if five_rooms else None
    show(f"baseline ({args.baseline_study}: {base_label}, first {episodes} episodes)", base)
    if five_rooms:
        print(f"  its targets' shortest paths: {base_paths.mean():.1f} steps on average")
    chains = {}
    for label, runs in growing.items():
        values = _per_run(args.store, runs, episodes, args.quantity)
        show(label, values)
        diff, low, high = stats.bootstrap_difference(values, base, **boot)
        print(f"  minus the baseline (unpaired): {interval(diff, low, high)}")
        if five_rooms:
            paths = _paths(runs)
            adjusted = path_adjusted_difference(values, paths, base, base_paths, args.n_boot)
            print(f"  its targets' shortest paths: {paths.mean():.1f} steps on average; minus the baseline at equal "
                  f"paths (the baseline's slope of {measure} on path length): "
                  + ("n/a (the baseline's targets are all one length)" if adjusted is None else
                     interval(*adjusted)))
        paired = _same_task(runs, values, base_runs, base)
        if paired:
            diff, low, high = _paired_difference(paired, boot)
            print(f"  minus the baseline's agents of the same target and seed (paired): "
                  f"{interval(diff, low, high)}, {len(paired)} pairs")
            ks = sorted({k for k, _, _ in paired})
            if runs[0]["advisor_ids_json"] and len(ks) >= 4:  # a chain's first and second half: does it gain with k?
                middle = ks[len(ks) // 2]
                halves = {"first": [p for p in paired if p[0] < middle], "second": [p for p in paired if p[0] >= middle]}
                for name, half in halves.items():
                    diff, low, high = _paired_difference(half, boot)
                    k_range = f"{min(k for k, _, _ in half)}-{max(k for k, _, _ in half)}"
                    print(f"    agents {k_range} ({name} half): {interval(diff, low, high)}, {len(half)} pairs")
                gains = {name: [a - b for _, a, b in half] for name, half in halves.items()}
                # other agents: the halves resampled apart
                diff, low, high = stats.bootstrap_difference(gains["second"], gains["first"], **boot)
                change = "gain" if args.quantity == "return" else "difference"
                print(f"    second half's {change} minus the first's: {interval(diff, low, high)}")
        elif all(r["kind"] == "growing" for r in base_runs):
            print("  no agent of the baseline has a target, seed, learner and episodes of this curve's (a growing "
                  "study pairs with one of the same name, seed, family and size)")
        if len(runs) > 1 and runs[0]["advisor_ids_json"]:
            chains[label] = {(r["study_seed"], r["run_key"].rsplit("-", 1)[-1]): v for r, v in zip(runs, values)}
    labels = list(chains)
    for k, a in enumerate(labels):  # the chains' agent k shares its target and seed
        for b in labels[k + 1:]:
            keys = sorted(set(chains[a]) & set(chains[b]))
            diff, low, high = stats.paired_bootstrap_difference([chains[a][i] for i in keys],
                                                                [chains[b][i] for i in keys], **boot)
            print(f"{a} minus {b} (paired by agent: the same target): {interval(diff, low, high)}, "
                  f"{len(keys)} pairs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
