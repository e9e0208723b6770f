"""A growing chain's agents trained again with some of their advisors left out.

    .venv/bin/python scripts/growing_ablation.py out/tg/growing.sqlite --seed 1 --seed 2 \
        --curve "growing pool, rho=1.0" --from-k 8

An advisor is *trapped* when its run reaches its goal in none of its episodes (every return
the family's worst, -500 on Five Rooms). For each agent k >= ``--from-k`` of the chain
``--curve`` at each seed ``--seed``, on its own target with its own JAX key, learner, rho,
correction and episodes, the script trains it again three ways, each seed's agents in one
batch:

- *as stored*: with all its advisors (Eq. 7 over agents 0..k-1 of its chain). These runs must
  give the store's episode rows, every field; the script stops if one does not, since then
  the other two would not be the stored runs less some advisors;
- *without the trapped*: with its advisors less the trapped ones;
- *from scratch and trapped only*: with the chain's agents from scratch and its trapped
  advisors only.

Then prints, over all agents and seeds, each variant's AUC (the mean return over the
episodes), the agents that reach no goal, and its paired difference from the stored runs,
with 95 % percentile-bootstrap intervals (20 000 resamples, seed 0). The store is opened
read-only and the agents' checkpoints must lie where its agents rows name them.
"""

from __future__ import annotations

import argparse
import json
import pathlib

import numpy as np

from multiadvisor.experiments import stats
from multiadvisor.experiments.runner import RunSpec
from multiadvisor.experiments.store import ResultsStore

VARIANTS = ("as stored", "without the trapped", "from scratch and trapped only")


def _reach_no_goal(returns: np.ndarray, worst: float) -> np.ndarray:
    """Per run (a row of episode returns): whether it reached its goal in none of its episodes."""
    return returns.max(axis=1) <= worst


def _chain(store: ResultsStore, path: pathlib.Path, study: str, seed: int, curve: str) -> dict:
    """One seed's growing study: its runs by run key, run ids to run keys, the checkpoint of each
    done run, its family and its trapped runs' keys."""
    rows = [r for r in store.studies() if r["name"] == study and r["seed"] == seed]
    if len(rows) != 1:
        raise SystemExit(f"{path}: {len(rows)} studies named {study!r} of seed {seed}; need one")
    study_id = int(rows[0]["id"])
    runs = {r["run_key"]: r for r in store.runs(study_id=study_id)}
    if not any(r["curve"] == curve for r in runs.values()):
        curves = sorted({r["curve"] for r in runs.values()})
        raise SystemExit(f"{path}: study {study!r} of seed {seed} has no curve {curve!r}; its curves: {curves}")
    undone = [key for key, r in runs.items() if r["status"] != "done"]
    if undone:
        raise SystemExit(f"{path}: study {study!r} of seed {seed} has runs not done ({undone[0]} first)")
    by_id = {int(r["id"]): key for key, r in runs.items()}
    checkpoints = {}
    for agent in store.agents(study_id=study_id):
        found = pathlib.Path(agent["path"])
        checkpoints[by_id[int(agent["run_id"])]] = found if found.is_absolute() else path.parent / found
    from multiadvisor.families import get_family

    family = get_family(rows[0]["family"])
    if not family.has_jax_core:
        raise SystemExit(f"family {family.name!r} has no JAX core: its runs are not trained in batches here")
    if family.worst_return is None:
        raise SystemExit(f"family {family.name!r} has no worst return: a trapped run cannot be told")
    returns = store.episode_table([int(r["id"]) for r in runs.values()])["return"]
    trapped = {key for key, never in zip(runs, _reach_no_goal(returns, family.worst_return)) if never}
    return dict(runs=runs, by_id=by_id, checkpoints=checkpoints, family=family, trapped=trapped)


def _advisor_sets(chain: dict, run: dict) -> dict[str, tuple[str, ...]]:
    """Each variant's advisors of ``run``, by run key (the store records them by run id)."""
    advisors, trapped = tuple(chain["by_id"][int(i)] for i in run["advisor_ids_json"]), chain["trapped"]
    return {"as stored": advisors,
            "without the trapped": tuple(a for a in advisors if a not in trapped),
            "from scratch and trapped only": tuple(a for a in advisors if a.startswith("scratch-") or a in trapped)}


def _train(chain: dict, keys: list[str], variant: str, tables: dict[str, np.ndarray]) -> list[dict]:
    """Episode rows of the chain's agents ``keys`` trained again with the variant's advisors,
    whose actors ``tables`` holds by run key."""
    from multiadvisor.experiments.executors import execute_batch
    from multiadvisor.learner.config import BDPIConfig
    from multiadvisor.learner.equations import combine_advisors

    runs = [chain["runs"][k] for k in keys]
    (config_json,) = {json.dumps(r["config_json"], sort_keys=True) for r in runs}
    specs, advice = [], []
    for key, run in zip(keys, runs):
        advisors = _advisor_sets(chain, run)[variant]
        if not advisors:
            raise SystemExit(f"{key}: no advisor is left for the variant {variant!r}")
        member = chain["family"].member_from_columns(run["member_i"], run["member_j"])
        specs.append(RunSpec(key, run["kind"], run["curve"], run["curve"], member, advisors,
                             float(run["rho"]), bool(run["correction"]), int(run["episodes"]), int(run["seed"])))
        advice.append(np.asarray(combine_advisors(np.stack([tables[a] for a in advisors]), float(run["rho"]))))
    _, logs = execute_batch(chain["family"], BDPIConfig.from_json(config_json), specs,
                            np.stack(advice).astype(np.float32), parallel_agents=len(specs))
    return logs


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("store", help="the store of the growing study, its agents' checkpoints where it names them")
    parser.add_argument("--study", default="growing", help="the growing study's name (default growing)")
    parser.add_argument("--seed", type=int, action="append", required=True,
                        help="a seed of the growing study; given again, the seeds' agents are pooled")
    parser.add_argument("--curve", required=True, help="the chain, by its curve label (e.g. 'growing pool, rho=1.0')")
    parser.add_argument("--from-k", type=int, default=8, help="the first agent index trained again (default 8)")
    parser.add_argument("--n-boot", type=int, default=20000)
    args = parser.parse_args(argv)
    import multiadvisor

    multiadvisor.use_all_cores()  # each batch split over the cores, before JAX starts
    path = pathlib.Path(args.store)
    auc = {v: [] for v in VARIANTS}
    stuck = {v: 0 for v in VARIANTS}
    with ResultsStore.open_existing(path) as store:
        for seed in args.seed:
            chain = _chain(store, path, args.study, seed, args.curve)
            keys = sorted(k for k, r in chain["runs"].items()
                          if r["curve"] == args.curve and int(k.rsplit("-", 1)[-1]) >= args.from_k)
            if not keys:
                raise SystemExit(f"{path}: no agent of {args.curve!r} from k = {args.from_k} at seed {seed}")
            needed = sorted({a for k in keys for a in _advisor_sets(chain, chain["runs"][k])["as stored"]})
            missing = [a for a in needed if a not in chain["checkpoints"] or not chain["checkpoints"][a].exists()]
            if missing:
                raise SystemExit(f"{path}: seed {seed}: {len(missing)} advisor checkpoints are missing "
                                 f"(first: {missing[0]}); agents are not committed with stores")
            from multiadvisor.learner.agent import load_agent

            tables = {a: load_agent(chain["checkpoints"][a]).advice_table() for a in needed}  # once for all variants
            stored = store.episode_table([int(chain["runs"][k]["id"]) for k in keys])
            print(f"seed {seed}: agents {keys[0].rsplit('-', 1)[-1]}-{keys[-1].rsplit('-', 1)[-1]}, trapped "
                  f"advisors: {', '.join(sorted(chain['trapped'])) or 'none'}", flush=True)
            for variant in VARIANTS:
                logs = _train(chain, keys, variant, tables)
                returns = np.stack([log["return"] for log in logs]).astype(np.float64)
                if variant == "as stored":
                    for field, column in stored.items():
                        again = np.stack([log[field] for log in logs])
                        if not np.array_equal(again.astype(column.dtype), column):
                            raise SystemExit(f"seed {seed}: trained again with all their advisors, the agents do "
                                             f"not give the store's {field!r} rows: this code or machine does not "
                                             "compute the stored runs")
                auc[variant].extend(returns.mean(axis=1))
                stuck[variant] += int(_reach_no_goal(returns, chain["family"].worst_return).sum())
    boot = dict(n_boot=args.n_boot, ci=0.95, seed=0)
    base = np.asarray(auc["as stored"])
    for variant in VARIANTS:
        values = np.asarray(auc[variant])
        mean, low, high = stats.bootstrap_ci(values, **boot)
        line = f"{variant}: {values.size} agents, AUC {mean:.1f} [{low:.1f}, {high:.1f}], {stuck[variant]} reach no goal"
        if variant != "as stored":
            diff, low, high = stats.paired_bootstrap_difference(values, base, **boot)
            line += f"; minus as stored (paired): {diff:.1f} [{low:.1f}, {high:.1f}]"
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
