"""Extrapolates the wall time of the whole ``paper`` profile on this machine (tabular): the
studies of ``multiadvisor study all --profile paper``, without the rho map.

Runs a fraction of the paper profile into a temporary results store: the first
``fraction`` of the pool (same configurations and episodes), then ``fraction`` of each
figure's runs per curve advised by that partial pool (advisor counts capped at its size),
and the first stages of the growing pool. Each part's measured wall time is scaled by the
number of runs (or stages) the paper profile has. Advice from a partial pool is a proxy:
how many agents get stuck at 500 steps an episode depends on the advice, so the estimate
is rough. The last line printed is a JSON summary with ``paper_profile_hours``.

    python benchmarks/study_cost.py --fraction 0.1
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pathlib
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import multiadvisor  # noqa: E402

multiadvisor.use_all_cores()  # the command line's XLA settings, before JAX starts

from _machine import machine  # noqa: E402
from multiadvisor.experiments import runner as study_runner  # noqa: E402
from multiadvisor.experiments.definitions import FIGURES as BUILTIN_FIGURES  # noqa: E402
from multiadvisor.experiments.definitions import PROFILES, STUDIES  # noqa: E402

#: the figures of ``study all`` (the rho map is a study of its own, with its own goal)
FIGURES = {name: curves for name, curves in BUILTIN_FIGURES.items() if name in STUDIES}


def main() -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--fraction", type=float, default=0.1, help="fraction of each part to run (0..1]")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if not 0.0 < args.fraction <= 1.0:
        parser.error("--fraction must lie in (0, 1]")
    paper = PROFILES["paper"]
    pool_runs = max(2, math.ceil(args.fraction * paper.pool_size))
    per_curve = {s: max(1, math.ceil(args.fraction * max(paper.runs(c) for c in FIGURES[s]))) for s in FIGURES}
    stages = max(2, math.ceil(args.fraction * (paper.growing_total - paper.growing_start)))
    parts: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as folder:
        db = pathlib.Path(folder) / "cost.sqlite"
        # the partial pool
        profile = dataclasses.replace(paper, name="cost-pool", pool_size=pool_runs, cap_advisors=True)
        with study_runner.StudyRunner(db, profile, args.seed, "tabular") as r:
            started = time.perf_counter()
            r.run_pool()
            parts["pool"] = _part(time.perf_counter() - started, pool_runs, paper.pool_size)
            for study in FIGURES:
                r.profile = dataclasses.replace(profile, runs_per_curve=per_curve[study])
                started = time.perf_counter()
                r.run(study)
                ran = sum(r.profile.runs(c) for c in FIGURES[study])
                parts[study] = _part(time.perf_counter() - started, ran, sum(paper.runs(c) for c in FIGURES[study]))
            r.profile = dataclasses.replace(profile, growing_total=paper.growing_start + stages)
            started = time.perf_counter()
            r.run("growing")
            parts["growing"] = _part(time.perf_counter() - started, paper.growing_start + stages, paper.growing_total)
    total_s = sum(p["extrapolated_s"] for p in parts.values())
    for name, p in parts.items():
        print(f"{name:8s} ran {p['ran']:4d} of {p['paper']:4d}: {p['measured_s']:7.1f} s -> {p['extrapolated_s'] / 60:6.1f} min")
    print(f"paper profile, extrapolated: {total_s / 3600:.2f} h on this machine")
    print(json.dumps({"paper_profile_hours": round(total_s / 3600, 3), "fraction": args.fraction,
                      "parts": parts, "machine": machine()}))
    return 0


def _part(measured: float, ran: int, paper: int) -> dict:
    return {"measured_s": round(measured, 1), "ran": ran, "paper": paper,
            "extrapolated_s": round(measured * paper / ran, 1)}


if __name__ == "__main__":
    sys.exit(main())
