"""Which of the committed neural stores this process computes: a check of a CPU's numerics.

    JAX_PLATFORMS=cpu .venv/bin/python scripts/cpu_check.py                        # the package's cap
    ONEDNN_MAX_CPU_ISA=ALL JAX_PLATFORMS=cpu .venv/bin/python scripts/cpu_check.py  # oneDNN's own level

Retrains the `neural` profile's pool runs `pool-000` to `pool-015` for `--episodes` episodes
through `executors.execute_batch`, at the stores' shape (2 devices x width 8), and compares
their return, length and bump count with the first episodes of the same runs in
`docs/results/neural/` (the Intel Xeon: oneDNN's AVX-512 kernels) and
`docs/results/neural-zen2/` (the AMD EPYC Zen 2: its AVX2 kernels). Prints, for each store,
how many leading episodes of each run are equal, and the level of oneDNN's kernels here.
About a minute on 2 cores (docs/results-store.md, "Numbers across CPUs").
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import pathlib
import sqlite3

ROOT = pathlib.Path(__file__).resolve().parent.parent
STORES = {"docs/results/neural/ (Intel Xeon, AVX-512)": ROOT / "docs/results/neural/neural.sqlite",
          "docs/results/neural-zen2/ (AMD EPYC Zen 2, AVX2)": ROOT / "docs/results/neural-zen2/neural.sqlite"}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--episodes", type=int, default=20, help="episodes of each run (at most 100)")
    args = parser.parse_args(argv)
    if not 1 <= args.episodes <= 100:
        parser.error("--episodes must lie in 1..100 (the pool's runs have 100)")
    os.environ.update(MULTIADVISOR_DEVICES="2", MULTIADVISOR_AGENT_GROUP="8")  # the stores' shape, 2x8
    if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
    import multiadvisor

    multiadvisor.use_all_cores()
    import numpy as np

    from multiadvisor.experiments import executors, provenance, runner
    from multiadvisor.families import get_family
    from multiadvisor.learner.train import uniform_advice

    profile = runner.resolve_profile("neural")
    family = get_family(runner.DEFAULT_FAMILY)
    specs = [dataclasses.replace(s, episodes=args.episodes) for s in runner.plan_pool(profile, 0)[:16]]
    advice = [np.asarray(uniform_advice(family.num_observations, family.num_actions))] * len(specs)
    _, logs = executors.execute_batch(family, runner.bdpi_config(profile, "neural"), specs, advice, 8)
    here = {s.run_key: list(zip(log["return"].tolist(), log["length"].tolist(), log["bumps"].tolist()))
            for s, log in zip(specs, logs)}
    print(f"{provenance.cpu_family_model()}: oneDNN's kernels at {provenance.onednn_isa()}")
    for label, path in STORES.items():
        conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        equal = []
        for spec in specs:
            ref = conn.execute('SELECT e."return", e.length, e.bumps FROM episodes e JOIN runs r ON r.id = e.run_id '
                               "WHERE r.kind = 'pool' AND r.run_key = ? AND r.seed = ? AND e.idx < ? ORDER BY e.idx",
                               (spec.run_key, spec.seed, args.episodes)).fetchall()
            mine = here[spec.run_key]
            equal.append(next((i for i, (x, y) in enumerate(zip(mine, ref)) if x != tuple(y)), min(len(mine), len(ref))))
        conn.close()
        same = sum(e == args.episodes for e in equal)
        print(f"{label}: {same} of {len(specs)} runs equal in all {args.episodes} episodes; "
              f"leading equal episodes {equal}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
