"""What a table lookup costs on this CPU: row gathers of 1, 2, 4 and 8 floats and row
scatter-adds, at the tabular fused loop's sizes (the 8 critics' stacked tables of Five Rooms,
batches of 2 048 lookups), on one XLA device.

    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/gather_cost.py --repeats 7

The tabular learning step is made of such lookups (docs/performance.md, "What each step is
made of"); this says whether their cost follows the number of rows (slices) or of floats.
The last line printed is one JSON object (``gather_ns_per_row_w1`` ... ``scatter_ns_per_row_w4``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_experimental_ynn_fusion_type= --xla_force_host_platform_device_count=1")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from _machine import machine  # noqa: E402

ROWS = 8 * 812  # the 8 critics' tables of Five Rooms' 812 observations, stacked
LOOKUPS = 2048  # 8 critics x a batch of 256
BATCHES = 64  # lookups per timed call: a scan over this many index batches


def _gather(width: int):
    @jax.jit
    def run(table, index):
        def body(total, rows):
            return total + table[rows].sum(), None
        return jax.lax.scan(body, jnp.float32(0), index)[0]
    return run


def _scatter(width: int):
    @jax.jit
    def run(table, index):
        def body(table, rows):
            return table.at[rows].add(jnp.ones((LOOKUPS, width), jnp.float32), mode="drop"), None
        return jax.lax.scan(body, table, index)[0]
    return run


def _time(function, args, repeats: int) -> float:
    """Median seconds of one call, after a compiling call."""
    jax.block_until_ready(function(*args))
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(function(*args))
        seconds.append(time.perf_counter() - start)
    return statistics.median(seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--repeats", type=int, default=7, help="timed calls per figure (the median is printed)")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    key = jax.random.key(0)
    index = jax.random.randint(key, (BATCHES, LOOKUPS), 0, ROWS)
    summary: dict = {"rows": ROWS, "lookups": LOOKUPS, "repeats": args.repeats}
    for kind, make, widths in (("gather", _gather, (1, 2, 4, 8)), ("scatter", _scatter, (1, 4))):
        for width in widths:
            table = jax.random.normal(key, (ROWS, width), jnp.float32)
            per_row = _time(make(width), (table, index), args.repeats) / (BATCHES * LOOKUPS) * 1e9
            summary[f"{kind}_ns_per_row_w{width}"] = per_row
            print(f"{kind} of rows of {width} float(s): {per_row:.2f} ns a row, {per_row / width:.2f} ns a float")
    summary["machine"] = machine()
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
