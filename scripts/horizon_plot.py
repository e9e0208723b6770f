"""Learning curves of `multiadvisor horizon` runs: the return of every episode and its running median.

    .venv/bin/python scripts/horizon_plot.py --db docs/results/neural-horizon/neural-horizon.sqlite \
        --csv "seed 0, Intel Xeon=docs/results/neural-horizon/doors-12-12-seed0.intel.partial.csv" --out curves.png

Draws each recorded run of the stores' ``neural-horizon`` studies (labelled by run key, and
the profile where it is not ``paper``) and each ``LABEL=PATH`` CSV of the partial format the
command writes (episode, return, ...), one line per run: the episodes' returns faintly, the
running median of ``--window`` episodes over them. -500 is a random walk's return (the
episode's 500 steps, never the goal); the optimum on (12, 12) is 46.
"""

from __future__ import annotations

import argparse
import csv
import pathlib

import numpy as np


def _store_curves(db: pathlib.Path) -> list[tuple[str, dict[str, np.ndarray]]]:
    from multiadvisor.experiments.horizon import STUDY
    from multiadvisor.experiments.store import ResultsStore

    curves = []
    with ResultsStore.open_existing(db) as store:
        for study in store.studies():
            if study["name"] != STUDY:
                continue
            for run in store.runs(study_id=study["id"]):
                label = run["run_key"] + ("" if study["profile"] == "paper" else f" ({study['profile']})")
                log = store.episodes(run["id"])
                curves.append((label, {k: np.asarray(log[k], float) for k in ("return", "length", "env_steps")}))
    return curves


def _csv_curve(spec: str) -> tuple[str, dict[str, np.ndarray]]:
    label, sep, path = spec.partition("=")
    if not sep:
        raise SystemExit(f"--csv wants LABEL=PATH, got {spec!r}")
    fields = ("return", "length", "env_steps")
    try:
        with open(path, newline="") as handle:
            reader = csv.DictReader(handle)
            rows = list(reader)
        missing = [k for k in fields if k not in (reader.fieldnames or ())]
        if missing:
            raise SystemExit(f"--csv {path}: no column {', '.join(missing)}: not an episode log of multiadvisor horizon")
        return label, {k: np.asarray([float(r[k]) for r in rows]) for k in fields}
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise SystemExit(f"--csv {path}: cannot be read as an episode log ({error})") from None


def load_curves(dbs: list[pathlib.Path], specs: list[str]) -> list[tuple[str, dict[str, np.ndarray]]]:
    """(label, episode log: return, length and env_steps arrays) of each recorded run of the
    horizon studies of each store in ``dbs``, then of each ``LABEL=PATH`` partial CSV."""
    curves = [curve for db in dbs for curve in _store_curves(db)] + [_csv_curve(spec) for spec in specs]
    if not curves:
        raise SystemExit("nothing to read: give --db with recorded runs, or --csv")
    return curves


def running_median(values: np.ndarray, window: int) -> np.ndarray:
    """The median of each episode's last ``window`` returns (fewer at the start)."""
    return np.asarray([np.median(values[max(0, k - window + 1):k + 1]) for k in range(len(values))])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--db", type=pathlib.Path, action="append", default=[],
                        help="a results store of multiadvisor horizon (repeatable)")
    parser.add_argument("--csv", action="append", default=[], help="LABEL=PATH of a partial curve (repeatable)")
    parser.add_argument("--window", type=int, default=10, help="episodes of the running median")
    parser.add_argument("--out", type=pathlib.Path, required=True, help="the PNG to write")
    args = parser.parse_args(argv)
    if args.window < 1:
        parser.error(f"--window must be at least 1, got {args.window}")
    curves = load_curves(args.db, args.csv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for k, (label, log) in enumerate(curves):
        returns = log["return"]
        color = f"C{k % 10}"
        episodes = np.arange(1, len(returns) + 1)
        ax.plot(episodes, returns, color=color, alpha=0.25, linewidth=0.8)
        ax.plot(episodes, running_median(returns, args.window), color=color, linewidth=2,
                label=f"{label} ({len(returns)} episodes)")
    ax.set_xlabel("episode")
    ax.set_ylabel(f"return (thick: running median of {args.window})")
    ax.set_ylim(-520, 60)
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(f"{args.out}: {len(curves)} curves")


if __name__ == "__main__":
    main()
