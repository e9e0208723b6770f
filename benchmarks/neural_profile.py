"""Where the paper configuration's neural learning step spends its time, by kind of XLA operation.

    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/neural_profile.py
    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/neural_profile.py --calls 3 --top 20

Times ``--calls`` jitted calls of ``--steps`` ``bdpi.learn_step``s of one agent on a full
buffer (``against_original.project_step``: the step the speedup is quoted for), then traces
as many with ``jax.profiler`` and sums the durations of the
compiled program's operations by kind: the name of each fusion or operation without its
trailing number (``multiply_add_fusion.63`` counts as ``multiply_add_fusion``). Loops
(``while``), which hold other operations, and the Python and runtime frames are left out.
The times are thread times: on two cores two operations can run at once, so their sum per
step can exceed the step's wall time. Prints the wall time a step, the thread time a step,
and each kind's thread time a step with its share; the last line is one JSON object.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import re
import statistics
import sys
import tempfile
import time

import multiadvisor

NESTED = ("while",)  # loops: their bodies' operations are counted on their own


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--steps", type=int, default=3, help="learning steps per traced call")
    parser.add_argument("--calls", type=int, default=2, help="traced calls")
    parser.add_argument("--top", type=int, default=16, help="kinds of operation printed")
    args = parser.parse_args(argv)
    for name in ("steps", "calls", "top"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be at least 1")
    return args


def kind_of(name: str) -> str | None:
    """The kind an event of the trace counts under, or None for what is not an operation."""
    if name.startswith(("$", "ThunkExecutor", "PjitFunction", "end:")):
        return None
    kind = re.sub(r"\.\d+$", "", name)
    return None if kind in NESTED else kind


def main(args) -> None:
    multiadvisor.use_all_cores()  # the command line's XLA settings, before JAX starts
    import jax

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _machine import machine
    from against_original import project_step
    from multiadvisor.learner.config import BDPIConfig

    call = project_step(BDPIConfig(backend="neural"), args.steps)
    call()  # compiles
    timed = []
    for _ in range(args.calls):  # the step's wall time without the profiler
        started = time.perf_counter()
        call()
        timed.append((time.perf_counter() - started) / args.steps)
    wall = statistics.median(timed)
    with tempfile.TemporaryDirectory() as folder:
        with jax.profiler.trace(folder, create_perfetto_trace=True):
            for _ in range(args.calls):
                call()
        trace = glob.glob(os.path.join(folder, "**", "*.json.gz"), recursive=True)
        if not trace:
            raise SystemExit("jax.profiler wrote no trace")
        with gzip.open(trace[0]) as handle:
            events = json.load(handle)
    events = events["traceEvents"] if isinstance(events, dict) else events
    per_kind: collections.Counter = collections.Counter()
    for event in events:
        if event.get("ph") == "X" and "dur" in event and (kind := kind_of(event.get("name", ""))):
            per_kind[kind] += event["dur"] / 1e3  # microseconds -> ms
    steps = args.calls * args.steps
    total = sum(per_kind.values()) / steps
    print(f"learn_step: {wall:.4f} s a step (wall, median of {args.calls} calls untraced); operations' thread time "
          f"{total:.1f} ms a step (traced)")
    kinds = {kind: ms / steps for kind, ms in per_kind.most_common()}
    for kind, ms in list(kinds.items())[:args.top]:
        print(f"{ms:8.2f} ms  {100 * ms / total:5.1f} %  {kind}")
    print(json.dumps({"steps": args.steps, "calls": args.calls, "wall_s_per_step": wall,
                      "thread_ms_per_step": total, "ms_per_step_by_kind": kinds, "machine": machine()}))


if __name__ == "__main__":
    main(parse_args())
