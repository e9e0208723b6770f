"""The tables of docs/results/neural-horizon: each `multiadvisor horizon` run's episodes in blocks.

    .venv/bin/python scripts/horizon_table.py --db docs/results/neural-horizon/neural-horizon.sqlite \
        --csv "seed 0, Intel Xeon=docs/results/neural-horizon/doors-12-12-seed0.intel.partial.csv"

Reads the same runs as ``horizon_plot.py`` (the store's recorded runs, then each ``LABEL=PATH``
partial CSV) and prints, for each, a summary line (episodes, environment steps, the episodes
that reach the goal, the first and the best) and a Markdown table of ``--block`` episodes a row
(how many reach the goal, the mean and best return), consecutive rows without the goal merged
into one. An episode reaches the goal when its return is above the step cost of all 500 steps
(Five Rooms' worst return, -500; a goal reached on the 500th step ends the episode at 500 steps
as the limit does).
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

from horizon_plot import load_curves

from multiadvisor.envs.five_rooms import MAX_STEPS, STEP_REWARD

WORST_RETURN = STEP_REWARD * MAX_STEPS  # every step taken, the goal never reached


def blocks(reached: np.ndarray, size: int) -> list[tuple[int, int]]:
    """(first, last) episode indices (0-based, inclusive) of the rows: ``size`` episodes each,
    consecutive rows in which no episode reaches the goal merged."""
    rows: list[list[int]] = []
    for start in range(0, len(reached), size):
        stop = min(start + size, len(reached))
        if rows and not reached[start:stop].any() and not reached[rows[-1][0]:rows[-1][1] + 1].any():
            rows[-1][1] = stop - 1
        else:
            rows.append([start, stop - 1])
    return [(a, b) for a, b in rows]


def _episodes(count: int) -> str:
    return f"{count} episode" + ("" if count == 1 else "s")


def describe(label: str, log: dict[str, np.ndarray], size: int) -> str:
    returns, lengths = log["return"], log["length"].astype(int)
    reached = returns > WORST_RETURN
    goal = np.flatnonzero(reached)
    lines = [f"{label}: {_episodes(len(returns))}, {int(log['env_steps'][-1])} environment steps"]
    if goal.size:
        best = int(np.argmax(returns))
        lines[0] += (f"; the goal in {_episodes(goal.size)}, the first {goal[0] + 1} ({returns[goal[0]]:.0f}), "
                     f"the best {best + 1} ({returns[best]:.0f}: {lengths[best]} steps)")
    else:
        lines[0] += "; the goal never reached"
    lines += ["", "| episodes | reach the goal | mean return | best |", "|---|---:|---:|---:|"]
    for first, last in blocks(reached, size):
        part = slice(first, last + 1)
        mean, top = float(np.mean(returns[part])), float(np.max(returns[part]))
        mean_text = f"{mean:.0f}" if mean == round(mean) else f"{mean:.1f}"
        lines.append(f"| {first + 1}-{last + 1} | {int(reached[part].sum())} of {last - first + 1} "
                     f"| {mean_text} | {top:.0f} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--db", type=pathlib.Path, action="append", default=[],
                        help="a results store of multiadvisor horizon (repeatable)")
    parser.add_argument("--csv", action="append", default=[], help="LABEL=PATH of a partial curve (repeatable)")
    parser.add_argument("--block", type=int, default=10, help="episodes a row")
    args = parser.parse_args(argv)
    if args.block < 1:
        parser.error(f"--block must be at least 1, got {args.block}")
    print("\n\n".join(describe(label, log, args.block) for label, log in load_curves(args.db, args.csv)))


if __name__ == "__main__":
    main()
