"""What capping oneDNN at AVX2 costs: the neural figures with the package's cap and without it.

    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/onednn_level.py
    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/onednn_level.py --pairs 5 --levels AVX2,ALL

oneDNN reads its cap (``ONEDNN_MAX_CPU_ISA``) once a process, so each figure is measured in
a child process, the levels in turn, ``--pairs`` times: ``bdpi.learn_step`` at the paper's
configuration (one agent, seconds a step, as in ``learner_throughput.py``) and the reduced
configurations of ``neural_small.py`` through ``train_batch`` at K = 8 (agent-steps/s).
Prints each level's medians over the pairs and their ratio to the first level (the
package's AVX2: above 1 is faster than it), and the level of oneDNN's float kernels each cap
reached (``provenance.onednn_isa``); the last line printed is one JSON object. On a
CPU without AVX-512 the levels run the same kernels and the ratios are noise.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--pairs", type=int, default=3, help="rounds of one child process per level")
    parser.add_argument("--levels", default="AVX2,ALL", help="ONEDNN_MAX_CPU_ISA values, comma-separated; "
                                                            "ratios are to the first")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    args.levels = [level.strip().upper() for level in args.levels.split(",") if level.strip()]
    if args.pairs < 1 or len(args.levels) < 2:
        parser.error("--pairs must be at least 1 and --levels name two levels or more")
    return args


def child() -> None:
    """One process's figures at the level in its environment, as one JSON line."""
    import multiadvisor

    multiadvisor.use_all_cores()  # keeps the level set in the environment
    sys.path.insert(0, HERE)
    import learner_throughput
    import neural_small

    from multiadvisor.experiments.provenance import onednn_isa

    step_s, _ = learner_throughput.neural_learn_step(10, 5)
    figures = {"learn_step_seconds": step_s}
    for name in neural_small.CONFIGS:
        figures[f"{name}_agent_steps_per_s"] = neural_small.measure(name, 8, 2, 3)["agent_steps_per_s"]
    import jax

    print(json.dumps({"figures": figures, "onednn_isa": onednn_isa(), "jax_device_count": jax.device_count()}))


def main(args) -> None:
    runs: dict[str, list[dict]] = {level: [] for level in args.levels}
    reached: dict[str, str] = {}  # the level of oneDNN's float kernels each cap reached
    devices: set[int] = set()  # the children's JAX devices (use_all_cores: one a core)
    for pair in range(args.pairs):
        for level in args.levels:
            env = {**os.environ, "ONEDNN_MAX_CPU_ISA": level}
            env.pop("DNNL_MAX_CPU_ISA", None)
            done = subprocess.run([sys.executable, os.path.abspath(__file__), "--child"], env=env,
                                  capture_output=True, text=True, check=False)
            if done.returncode:
                raise SystemExit(f"the child at {level} failed:\n{done.stderr[-2000:]}")
            child_out = json.loads(done.stdout.strip().splitlines()[-1])
            figures = child_out["figures"]
            reached[level] = child_out["onednn_isa"]
            devices.add(child_out["jax_device_count"])
            runs[level].append(figures)
            print(f"pair {pair + 1}, {level} (kernels at {reached[level]}): "
                  + ", ".join(f"{k} {v:.4g}" for k, v in figures.items()), flush=True)
    names = list(runs[args.levels[0]][0])
    medians = {level: {n: statistics.median(r[n] for r in runs[level]) for n in names} for level in args.levels}
    base = medians[args.levels[0]]
    ratios = {}
    for level in args.levels[1:]:
        # speed against the first level: time ratios inverted, so above 1 is faster
        ratios[level] = {n: (base[n] / medians[level][n] if n.endswith("_seconds") else medians[level][n] / base[n])
                         for n in names}
        print(f"{level} against {args.levels[0]} (speed, medians of {args.pairs}): "
              + ", ".join(f"{n} {r:.3f}x" for n, r in ratios[level].items()))
    sys.path.insert(0, HERE)  # the machine as this parent sees it, uncapped: the children's levels are "kernels"
    from _machine import machine

    where = {**machine(), "jax_device_count": devices.pop() if len(devices) == 1 else sorted(devices)}
    print(json.dumps({"pairs": args.pairs, "levels": args.levels, "kernels": reached, "medians": medians,
                      "speed_ratios": ratios, "runs": runs, "machine": where}))


if __name__ == "__main__":
    arguments = parse_args()
    child() if arguments.child else main(arguments)
