"""Pools of the `neural` profile's reduced network and of variants of it, side by side.

    MULTIADVISOR_AGENT_GROUP=8 .venv/bin/python scripts/neural_pool_sweep.py --out /tmp/sweep
    .venv/bin/python scripts/neural_pool_sweep.py --out /tmp/sweep --only base critics4

Each variant changes one or two fields of the profile's learner (docs/results/neural/README.md),
or its backend (only with ``--only``: ``tabular``, ``tabular-low``, the same settings with
tables; ``paper-tabular``, ``paper-tabular-low``, tables with the paper's settings, BDPIConfig's
defaults; ``paper-tabular-low-wide``, the latter with initial noise of +-0.1), and trains a pool of ``--size`` agents from scratch, ``--episodes`` episodes each, on
the members the seed draws (the same for every variant), into a store of its own,
``<out>/<variant>.sqlite``; a store that holds its pool already is only read. Then it prints,
per variant, how many agents hold the goal (the median return of their last 20 episodes is 30
or more, as in tests/test_neural_training.py), the share of episodes that reach it and the
median over agents of the last 20 episodes' median return. The last line printed is one JSON
object.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np

import multiadvisor

from multiadvisor.experiments.definitions import PROFILES  # light: no JAX
from multiadvisor.learner.config import BDPIConfig  # light: no JAX

PROFILE = dict(PROFILES["neural"].config_overrides)  # the `neural` profile's learner
PAPER_LOW = -1.0 / (1.0 - BDPIConfig().discount)  # the paper's step cost paid for ever: -1000
VARIANTS = {
    "base": {},
    "critics4": dict(num_critics=4),
    "iter2": dict(critic_iterations=2),
    "hidden128": dict(hidden_units=128),
    "steps4": dict(gradient_steps=4, adam_lr=5e-4),
    "batch128": dict(batch_size=128),
    "lambda01": dict(actor_lr=0.01),
    # no biases: with one-hot inputs b1 and b2 are shared by every state, so the fits on the
    # visited states move the values of the states never visited with them
    "no-biases": dict(network_biases=False),
    # the size variants again, without biases
    "no-biases-critics4": dict(network_biases=False, num_critics=4),
    "no-biases-iter2": dict(network_biases=False, critic_iterations=2),
    "no-biases-hidden128": dict(network_biases=False, hidden_units=128),
    # the same learner with tables: initial Q about 0 (above the values of the step costs),
    # and at -1 / (1 - discount), at or below every true value (docs/design.md section 5)
    "tabular": dict(backend="tabular"),
    "tabular-low": dict(backend="tabular", tabular_init_offset=-1.0 / (1.0 - PROFILE["discount"])),
}
#: variants of the paper's learner (BDPIConfig's defaults, discount 0.999), not the profile's
PAPER_VARIANTS = {
    "paper-tabular": dict(backend="tabular"),
    "paper-tabular-low": dict(backend="tabular", tabular_init_offset=PAPER_LOW),
    # the same start with noise of +-0.1: at -1000 float32's spacing (6.1e-5) leaves the
    # default +-1e-4 only a few values a cell, and ties go to action 0; +-0.1 leaves thousands
    "paper-tabular-low-wide": dict(backend="tabular", tabular_init_offset=PAPER_LOW, tabular_init_scale=0.1),
}
VARIANTS.update(PAPER_VARIANTS)
HOLD = 30.0  # the median return of the last 20 episodes that counts as holding the goal
NEAR = 71  # the longest shortest path along which holding the goal is possible (its return 101 - 71 = 30)


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--out", type=pathlib.Path, required=True, help="folder of the variants' stores")
    parser.add_argument("--only", nargs="+", choices=sorted(VARIANTS), help="these variants (default: every neural one)")
    parser.add_argument("--size", type=int, default=16, help="agents per pool")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per agent")
    parser.add_argument("--seed", type=int, default=0, help="the study seed: members and keys")
    args = parser.parse_args(argv)
    for name in ("size", "episodes"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be at least 1")
    return args


def summary(returns: list[np.ndarray], paths: list[int]) -> dict:
    """Holding agents, the share of episodes at the goal, the median last-20 median, and the
    near members (shortest path at most NEAR steps) and far ones that reach the goal at all;
    ``returns`` per agent, ``paths`` its member's shortest path."""
    last = [float(np.median(r[-20:])) for r in returns]
    near = [r for r, n in zip(returns, paths) if n <= NEAR]
    far = [r for r, n in zip(returns, paths) if n > NEAR]
    return {"agents": len(returns), "hold": int(sum(m >= HOLD for m in last)),
            "episodes_at_goal": float(np.mean(np.concatenate(returns) > -500)),
            "median_last20": float(np.median(last)),
            "near": len(near), "near_reaching": int(sum(np.any(r > -500) for r in near)),
            "far": len(far), "far_reaching": int(sum(np.any(r > -500) for r in far)),
            "far_episodes_at_goal": float(np.mean(np.concatenate(far) > -500)) if far else None}


def main(argv=None) -> None:
    args = parse_args(argv)
    multiadvisor.use_all_cores()
    from multiadvisor.experiments.runner import StudyRunner
    from multiadvisor.experiments.store import ResultsStore
    from multiadvisor.experiments.study_file import parse_study
    from multiadvisor.envs.paths import shortest_path_length

    results = {}
    for name in args.only or [v for v, change in VARIANTS.items() if "backend" not in change]:
        config = dict(VARIANTS[name]) if name in PAPER_VARIANTS else dict(PROFILE, **VARIANTS[name])
        backend = config.pop("backend", "neural")
        study = parse_study({"name": f"sweep-{name}", "backend": backend, "episodes": 60, "seed": args.seed,
                             "pool": {"size": args.size, "episodes": args.episodes}, "config": config,
                             "curve": [{"advisors": 0, "runs": 1}]}, f"variant {name}")
        db = args.out / f"{name}.sqlite"
        started = time.perf_counter()
        with StudyRunner(db, study.profile, study.seed, backend, progress=False) as runner:
            runner.run_pool(args.size, args.episodes)
        seconds = time.perf_counter() - started
        with ResultsStore.open_existing(db) as store:
            runs = store.runs(kind="pool")
            returns = [store.episodes(run["id"])["return"] for run in runs]
        paths = [shortest_path_length((run["member_i"], run["member_j"])) for run in runs]
        results[name] = {"changed": VARIANTS[name], "seconds": seconds, **summary(returns, paths)}
        r = results[name]
        print(f"{name:10s} hold {r['hold']:2d} of {r['agents']}  episodes at the goal {r['episodes_at_goal']:.3f}  "
              f"median of the last 20 {r['median_last20']:7.1f}  near members reaching the goal "
              f"{r['near_reaching']} of {r['near']}, far ones {r['far_reaching']} of {r['far']}  ({seconds:.0f} s)",
              flush=True)
    print(json.dumps({"size": args.size, "episodes": args.episodes, "seed": args.seed, "variants": results}))


if __name__ == "__main__":
    sys.exit(main())
