"""What the learning correction (Eq. 6) leaves in an advised agent's actor, on Five Rooms.

    .venv/bin/python scripts/correction_effect.py docs/results/neural-no-biases/neural-no-biases.sqlite \
        --study neural-no-biases-40 --advisors 30 --rho 1.0

Two curves of one study that differ only in the correction (the same advisors, rho, targets
and seeds, run r of each a pair) end with different actors. For each pair the script reads
both agents' checkpoints after their last episode and the run's advice (Eq. 7 of its
advisors' actors) and measures, over the cells of the target's shortest path from the start
(the goal excluded):

- the probability that the actor pi_L alone, the advice pi_E alone and the executed policy
  (Eq. 4 of the two) give the actions that lead to the goal fastest;
- the same for the actor and the executed policy in the path cells where the advice gives those
  actions less than half its probability ("advice wrong") and in the others ("advice right");
- the probability that the actor, the advice and the executed policy give the actions that
  bump into a wall or the grid's edge (leave the agent where it is), over the free cells that
  have such an action, the goal excluded;
- the share of 20 episodes (drawn actions, seed 0) that reach the goal when the executed
  policy runs alone, learning nothing, and when the actor does without the advice, and their
  bumps a step (bumps over steps).

With ``--windows K`` it reads the episode rows only (no checkpoint: it runs on a committed
store) and measures, in each of K equal windows of the episodes, each run's bumps a step (its
bumps over its steps in the window), the share of its episodes that reach the goal and its
mean return: when during learning the two curves part.

It prints each curve's means and the paired difference (with the correction minus without)
with its percentile-bootstrap interval (20 000 resamples, 95 %, seed 0). The store is opened
read-only; without ``--windows`` its agents' checkpoints must be where its agents table
points. The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys

import jax
import numpy as np

from multiadvisor.envs import five_rooms
from multiadvisor.envs.paths import optimal_policy, shortest_path
from multiadvisor.experiments import stats
from multiadvisor.experiments.checkpoints import checkpoint_paths, load_run_agent
from multiadvisor.experiments.store import ResultsStore
from multiadvisor.families import get_family
from multiadvisor.learner import equations
from multiadvisor.learner.evaluation import executed_policy, rollout

EPISODES = 20
MEASURES = ("advice on the path", "actor on the path", "executed on the path",
            "actor, advice right", "actor, advice wrong", "executed, advice right", "executed, advice wrong",
            "advice into walls", "actor into walls", "executed into walls", "goal, executed alone", "goal, actor alone",
            "bumps a step, executed alone", "bumps a step, actor alone")


def bump_actions(doors) -> np.ndarray:
    """(cells, actions): whether the action bumps into a wall or the grid's edge (its move
    leaves the cell unchanged)."""
    moves = five_rooms.transition_table(doors)
    return moves == np.arange(moves.shape[0])[:, None]


def into_walls(policy: np.ndarray, doors) -> float:
    """The mean probability ``policy`` gives the actions that bump into a wall or the grid's edge
    (``bump_actions``), over the free cells that have one, the goal excluded (an episode ends
    there: no action is taken in it)."""
    bumps = bump_actions(doors)
    cell = np.arange(bumps.shape[0])
    cells = ~five_rooms.wall_mask(doors).reshape(-1) & bumps.any(axis=1) & (cell != five_rooms.GOAL_CELL)
    return float(np.sum(np.where(bumps, policy, 0.0), axis=1)[cells].mean())


def paired_summary(a: np.ndarray, b: np.ndarray, n_boot: int) -> dict:
    """The means of ``a`` (with the correction) and ``b`` (without) and their paired difference
    with its interval, over the pairs where neither is NaN (a run without cells or steps of the
    kind measured), and how many pairs those are; None for each where no pair is left."""
    keep = ~(np.isnan(a) | np.isnan(b))
    if not keep.any():
        return {"with": None, "without": None, "difference": None, "pairs": 0}
    diff, low, high = stats.paired_bootstrap_difference(a[keep], b[keep], n_boot=n_boot)
    return {"with": float(a[keep].mean()), "without": float(b[keep].mean()), "difference": [diff, low, high],
            "pairs": int(keep.sum())}


def paired_text(summary: dict, pairs: int) -> str:
    """A ``paired_summary`` (with some pairs left) as printed: both means, the difference and
    its interval, and the pairs used where fewer than ``pairs``."""
    diff, low, high = summary["difference"]
    return (f"{summary['with']:8.3f} {summary['without']:8.3f}  {diff:+.3f} [{low:+.3f}, {high:+.3f}]"
            + ("" if summary["pairs"] == pairs else f" ({summary['pairs']} pairs)"))


def pair_arguments(doc: str) -> argparse.ArgumentParser:
    """A parser of the arguments that pick two curves' pairs (``pairs``) and their bootstrap,
    described by the second paragraph of ``doc``."""
    parser = argparse.ArgumentParser(description=" ".join(doc.split("\n\n")[1].split()))
    parser.add_argument("db", help="results store")
    parser.add_argument("--study", required=True, help="the study of the two curves")
    parser.add_argument("--advisors", type=int, default=30, help="the curves' advisor count (default 30)")
    parser.add_argument("--rho", type=float, default=1.0, help="the curves' rho (default 1.0)")
    parser.add_argument("--n-boot", type=int, default=stats.N_BOOT, help="bootstrap resamples")
    return parser


def parse_args(argv=None):
    parser = pair_arguments(__doc__)
    parser.add_argument("--windows", type=int, default=None,
                        help="measure the episode rows in this many equal windows instead of the final actors")
    args = parser.parse_args(argv)
    if args.n_boot < 1:
        parser.error("--n-boot must be at least 1")
    if args.windows is not None and args.windows < 1:
        parser.error("--windows must be at least 1")
    return args


def pairs(store: ResultsStore, study: str, advisors: int, rho: float) -> list[tuple[dict, dict]]:
    """(with the correction, without) run pairs of ``study``'s two curves, by run index."""
    found = [s for s in store.studies() if s["name"] == study]
    if len(found) != 1:
        raise SystemExit(f"{store.path}: {'no' if not found else len(found)} studies named {study!r}"
                         + (" (other profiles, families or seeds): not one study" if found else ""))
    runs = [r for r in store.runs(found[0]["id"], kind="advised")
            if r["curve_json"].get("n_advisors") == advisors and r["rho"] is not None and abs(r["rho"] - rho) < 1e-12]
    # run r of each curve: the run key's last part (the curves' keys differ in their role)
    by_correction = {flag: {r["run_key"].rsplit("-", 1)[-1]: r for r in runs if bool(r["correction"]) == flag}
                     for flag in (True, False)}
    keys = sorted(set(by_correction[True]) & set(by_correction[False]))
    if not keys:
        raise SystemExit(f"{study}: no pair of runs with {advisors} advisors at rho = {rho}, with and without the correction")
    for key in keys:
        a, b = by_correction[True][key], by_correction[False][key]
        if (a["member_i"], a["member_j"], a["seed"], a["advisor_ids_json"]) != (b["member_i"], b["member_j"], b["seed"],
                                                                                 b["advisor_ids_json"]):
            raise SystemExit(f"{study}: runs {key} differ in target, seed or advisors: not a pair")
    return [(by_correction[True][k], by_correction[False][k]) for k in keys]


def executed_alone(episodes: dict) -> tuple[float, float]:
    """(the share of episodes that reach the goal, bumps a step: all bumps over all steps) of
    ``rollout``'s episodes."""
    steps = max(1, int(np.asarray(episodes["length"]).sum()))
    return float(np.mean(np.asarray(episodes["terminated"]))), float(np.asarray(episodes["bumps"]).sum() / steps)


def measure(store: ResultsStore, run: dict, family, by_id: dict, paths: dict, tables: dict, rollouts) -> dict:
    """The measures of one run (the module docstring); ``tables`` caches actors by run id."""
    def table(run_id: int) -> np.ndarray:
        if run_id not in tables:
            tables[run_id] = np.asarray(load_run_agent(store, by_id[run_id], paths[run_id], family).advice_table())
        return tables[run_id]

    doors = (run["member_i"], run["member_j"])
    cells = np.asarray(shortest_path(doors)[:-1])
    best = optimal_policy(doors)[cells] > 0  # the actions that lead to the goal fastest
    actor = table(run["id"])
    advice = np.asarray(equations.combine_advisors(np.stack([table(i) for i in run["advisor_ids_json"]]), run["rho"]))
    executed = np.asarray(executed_policy(actor, advice))

    def on_path(policy: np.ndarray) -> np.ndarray:
        return np.sum(np.where(best, policy[cells], 0.0), axis=-1)

    wrong = on_path(advice) < 0.5

    def where(policy: np.ndarray, cells_of: np.ndarray) -> float:
        return float(on_path(policy)[cells_of].mean()) if cells_of.any() else float("nan")
    params = five_rooms.make_params(doors)
    key = jax.random.PRNGKey(0)
    (goal_executed, bumps_executed), (goal_actor, bumps_actor) = (
        executed_alone(rollouts(policy, params, key)) for policy in (executed, executed_policy(actor, None)))
    return {
        "actor on the path": float(on_path(actor).mean()),
        "advice on the path": float(on_path(advice).mean()),
        "executed on the path": float(on_path(executed).mean()),
        "actor, advice right": where(actor, ~wrong),
        "actor, advice wrong": where(actor, wrong),
        "executed, advice right": where(executed, ~wrong),
        "executed, advice wrong": where(executed, wrong),
        "advice into walls": into_walls(advice, doors),
        "actor into walls": into_walls(actor, doors),
        "executed into walls": into_walls(executed, doors),
        "goal, executed alone": goal_executed,
        "goal, actor alone": goal_actor,
        "bumps a step, executed alone": bumps_executed,
        "bumps a step, actor alone": bumps_actor,
        "path cells where the advice is wrong": int(wrong.sum()),
    }


def window_measures(store: ResultsStore, run_ids: list[int], family, windows: int) -> tuple[list, dict]:
    """(the windows' episode ranges, measure -> (runs, windows) array) from the runs' episode rows."""
    ep = store.episode_table(run_ids)
    n = ep["return"].shape[1]
    if n < windows:
        raise SystemExit(f"{n} episodes a run cannot make {windows} windows")
    edges = np.linspace(0, n, windows + 1).round().astype(int)
    success = np.asarray(family.episode_success(ep["return"], ep["length"]), dtype=float)
    by_window = {name: np.stack([reduce(lo, hi) for lo, hi in zip(edges[:-1], edges[1:])], axis=1)
                 for name, reduce in (
                     ("bumps a step", lambda lo, hi: ep["bumps"][:, lo:hi].sum(1) / np.maximum(1, ep["length"][:, lo:hi].sum(1))),
                     ("goal reached", lambda lo, hi: success[:, lo:hi].mean(1)),
                     ("mean return", lambda lo, hi: ep["return"][:, lo:hi].mean(1)))}
    return [(int(lo) + 1, int(hi)) for lo, hi in zip(edges[:-1], edges[1:])], by_window


def timeline(args, store: ResultsStore, family) -> int:
    """The ``--windows`` mode: the curves' episode rows, window by window."""
    found = pairs(store, args.study, args.advisors, args.rho)
    ranges, with_ = window_measures(store, [a["id"] for a, _ in found], family, args.windows)
    _, without = window_measures(store, [b["id"] for _, b in found], family, args.windows)
    print(f"{args.study}: {len(found)} pairs, {args.advisors} advisors, rho = {args.rho}; with - without [95% CI]")
    summary = {}
    for name in with_:
        print(f"{name}:")
        summary[name] = []
        for w, (lo, hi) in enumerate(ranges):
            a, b = with_[name][:, w], without[name][:, w]
            diff, low, high = stats.paired_bootstrap_difference(a, b, n_boot=args.n_boot)
            summary[name].append({"episodes": [lo, hi], "with": float(a.mean()), "without": float(b.mean()),
                                  "difference": [diff, low, high]})
            print(f"  episodes {lo:3d}-{hi:3d} {a.mean():9.3f} {b.mean():9.3f}  {diff:+.3f} [{low:+.3f}, {high:+.3f}]")
    print(json.dumps({"study": args.study, "advisors": args.advisors, "rho": args.rho, "pairs": len(found),
                      "windows": summary}))
    return 0


def main(argv=None) -> int:
    args = parse_args(argv)
    family = get_family("five_rooms")
    if args.windows is not None:
        with ResultsStore.open_existing(args.db) as store:
            return timeline(args, store, family)
    env = family.jax_env()
    rollouts = jax.jit(lambda policy, params, key: rollout(env, policy, params, key, EPISODES))
    with ResultsStore.open_existing(args.db) as store:
        context = ({r["id"]: r for r in store.runs(status="done")}, checkpoint_paths(store), {}, rollouts)
        rows = [(measure(store, a, family, *context), measure(store, b, family, *context))
                for a, b in pairs(store, args.study, args.advisors, args.rho)]
    wrong = [a["path cells where the advice is wrong"] for a, _ in rows]
    print(f"{args.study}: {len(rows)} pairs, {args.advisors} advisors, rho = {args.rho}; path cells where the advice "
          f"gives the fastest actions less than half its probability: median {np.median(wrong):.0f} "
          f"({min(wrong)} to {max(wrong)})")
    print(f"{'measure':34s} {'with':>8s} {'without':>8s}  with - without [95% CI]")
    summary = {}
    for name in MEASURES:
        summary[name] = paired_summary(np.array([row[0][name] for row in rows]),
                                       np.array([row[1][name] for row in rows]), args.n_boot)
        if not summary[name]["pairs"]:  # no run has path cells of that kind (advice right, or wrong, everywhere)
            print(f"{name:34s} {'-':>8s} {'-':>8s}  no pair has such cells")
            continue
        print(f"{name:34s} {paired_text(summary[name], len(rows))}")
    print(json.dumps({"study": args.study, "advisors": args.advisors, "rho": args.rho, "pairs": len(rows),
                      "measures": summary}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
