"""Advisor entropy: how sure an advisor is, cell by cell, and how close it comes to forbidding actions.

Eq. 4 acts on pi_L(a|s) pi_E(a|s): an action the advice gives probability 0 is never taken.
Eq. 7 with rho < 1 mixes 1 - rho of uniform into every advisor, so no action falls below
(1 - rho) / A; with rho = 1 the advice is the advisors' mean, and an advisor's smallest
probabilities reach Eq. 4 as they are. This module measures them for any pool:

- ``advisor_entropy(table, cells)``: for one advice table (``Agent.advice_table()``), over the
  free cells of its task (``free_cells``), the quantiles ``QUANTILES`` of the smallest action
  probability and of the entropy (bits), and the shares of cells whose smallest probability is
  below each of ``THRESHOLDS``; plain data (``AdvisorEntropy``, a dict row of the store's
  ``advisor_entropy`` table with ``as_row``).
- ``measure``: one run's row, which the runner (for every pool and growing-pool agent) and
  ``multiadvisor horizon`` record with the run itself; ``record_entropy``: computes and stores
  the row of a run already recorded; ``backfill``: every agent of a store that has none yet,
  from its checkpoint.
- ``entropy_table`` (markdown) and ``plot_entropy_cdf`` (figure): advisors grouped by backend
  (and family), side by side, from one store or several; ``entropy_section`` for the report.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from typing import Iterable, Sequence

import numpy as np

from .store import ADVISOR_ENTROPY_COLUMNS, ResultsStore

QUANTILES = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)
THRESHOLDS = (1e-6, 1e-3)
#: run kinds whose agents advise others (the pool; each growing-pool agent advises the next)
ADVISOR_KINDS = ("pool", "growing")
#: the log axis of the figure starts here: float32's smallest subnormal, below which a probability is 0
FLOOR = 1e-45


def _q_name(q: float) -> str:
    return f"q{int(round(100 * q))}"


def _t_name(t: float) -> str:
    return f"share_below_1e_{-int(round(math.log10(t)))}"  # share_below_1e_6


@dataclasses.dataclass(frozen=True)
class AdvisorEntropy:
    """One advisor over the free cells of its task."""

    cells: int
    min_prob: tuple[float, ...]  # quantiles QUANTILES of min_a pi(a|s) over the cells
    entropy_bits: tuple[float, ...]  # quantiles QUANTILES of -sum_a pi log2 pi over the cells
    share_below: tuple[float, ...]  # per THRESHOLDS: share of cells whose smallest probability is below it

    def as_row(self) -> dict[str, float]:
        row: dict[str, float] = {"cells": self.cells}
        row.update({f"min_prob_{_q_name(q)}": v for q, v in zip(QUANTILES, self.min_prob)})
        row.update({f"entropy_{_q_name(q)}": v for q, v in zip(QUANTILES, self.entropy_bits)})
        row.update({f"min_prob_{_t_name(t)}": v for t, v in zip(THRESHOLDS, self.share_below)})
        return row

    @classmethod
    def from_row(cls, row) -> "AdvisorEntropy":
        return cls(int(row["cells"]), tuple(float(row[f"min_prob_{_q_name(q)}"]) for q in QUANTILES),
                   tuple(float(row[f"entropy_{_q_name(q)}"]) for q in QUANTILES),
                   tuple(float(row[f"min_prob_{_t_name(t)}"]) for t in THRESHOLDS))


assert set(AdvisorEntropy(0, (0,) * 7, (0,) * 7, (0,) * 2).as_row()) == set(ADVISOR_ENTROPY_COLUMNS)


def free_cells(family, member: int) -> np.ndarray:
    """Observation indices an agent can occupy on ``member``: the cells of a grid family that
    are not blocked (Five Rooms: not walls), or every observation of a family without a grid."""
    if family.grid_shape is None:
        return np.arange(family.num_observations)
    blocked = np.asarray(family.blocked_cells(member), bool).reshape(-1)
    if blocked.size != family.num_observations:
        raise ValueError(f"the {family.name} family's blocked cells ({blocked.size}) do not match its "
                         f"{family.num_observations} observations")
    return np.flatnonzero(~blocked)


def advisor_entropy(table: np.ndarray, cells: Sequence[int] | None = None) -> AdvisorEntropy:
    """The statistics of one advice table (observations, actions) over ``cells`` (default: all)."""
    table = np.asarray(table, np.float64)
    if table.ndim != 2 or table.shape[1] < 2:
        raise ValueError(f"an advice table is (observations, actions) with at least 2 actions; got shape {table.shape}")
    rows = table if cells is None else table[np.asarray(cells, int)]
    if rows.shape[0] == 0:
        raise ValueError("no cells to measure")
    if np.any(rows < 0) or not np.all(np.isfinite(rows)):
        raise ValueError("an advice table holds probabilities: finite and non-negative")
    smallest = rows.min(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(rows > 0, rows * np.log2(np.where(rows > 0, rows, 1.0)), 0.0)  # 0 log 0 = 0
    entropy = -terms.sum(axis=1)
    return AdvisorEntropy(
        cells=int(rows.shape[0]),
        min_prob=tuple(float(v) for v in np.quantile(smallest, QUANTILES)),
        entropy_bits=tuple(float(v) for v in np.quantile(entropy, QUANTILES)),
        share_below=tuple(float(np.mean(smallest < t)) for t in THRESHOLDS),
    )


def measure(family, member: int, table: np.ndarray) -> AdvisorEntropy:
    """One agent's advice table over the free cells of its task (``record_run``'s
    ``advisor_entropy`` takes its ``as_row()``, so a run and its row are written together)."""
    return advisor_entropy(table, free_cells(family, member))


def record_entropy(store: ResultsStore, run_id: int, family, member: int, table: np.ndarray) -> AdvisorEntropy:
    """Measure one agent's advice table on the free cells of its task and store the row."""
    stats = measure(family, member, table)
    store.record_advisor_entropy(run_id, stats.as_row())
    return stats


def pending(store: ResultsStore, force: bool = False) -> tuple[list[tuple[dict, pathlib.Path]], list[str]]:
    """The done pool and growing-pool runs that ``backfill`` would give a row (those with no
    row yet, or all with ``force``), as (run, checkpoint path) where the checkpoint is there,
    and the paths of the checkpoints not found. Reads only: a store opened read-only will do."""
    from .checkpoints import checkpoint_paths

    have = set() if force else {r["run_id"] for r in store.advisor_entropy()}
    runs = {r["id"]: r for r in store.runs(status="done")}
    todo, missing = [], []
    for run_id, path in checkpoint_paths(store).items():
        run = runs.get(run_id)
        if run is None or run["kind"] not in ADVISOR_KINDS or run["id"] in have:
            continue
        if path.is_file():
            todo.append((run, path))
        else:
            missing.append(str(path))
    return todo, missing


def backfill(store: ResultsStore, force: bool = False) -> tuple[int, list[str]]:
    """Rows for every done pool and growing-pool run with an agent checkpoint and no row yet
    (``force``: every such run again). Returns (rows written, checkpoint paths not found:
    agents are not committed with stores). A checkpoint that is not an agent of its run's
    family and member is a ValueError naming it and the run; that run gets no row."""
    from multiadvisor.families import get_family

    from .checkpoints import load_run_agent, run_member

    studies = {s["id"]: s for s in store.studies()}
    todo, missing = pending(store, force)
    for run, path in todo:
        family = get_family(studies[run["study_id"]]["family"])
        agent = load_run_agent(store, run, path, family)
        record_entropy(store, run["id"], family, run_member(run, family), agent.advice_table())
    return len(todo), missing


# -- rendering -------------------------------------------------------------------------------


@dataclasses.dataclass
class _Group:
    label: str
    advisors: list[AdvisorEntropy]


def load_groups(stores: Iterable[str | pathlib.Path]) -> list[_Group]:
    """Advisors of one or several stores grouped by (backend, family), tabular first."""
    groups: dict[tuple[str, str], list[AdvisorEntropy]] = {}
    for path in stores:
        with ResultsStore.open_existing(path) as store:
            studies = {s["id"]: s["family"] for s in store.studies()}
            runs = {r["id"]: r for r in store.runs(status="done")}
            for row in store.advisor_entropy():
                run = runs.get(row["run_id"])
                if run is not None:
                    key = (run["backend"], studies[run["study_id"]])
                    groups.setdefault(key, []).append(AdvisorEntropy.from_row(row))
    order = sorted(groups, key=lambda k: (k[0] != "tabular", k))
    families = {k[1] for k in order}
    return [_Group(b if len(families) == 1 else f"{b}, {f}", groups[(b, f)]) for b, f in order]


def _fmt(value: float, share: bool = False) -> str:
    if share:
        return f"{value:.2f}"
    if value == 0:
        return "0"
    return f"{value:.2g}" if 1e-3 <= abs(value) < 1e3 else f"{value:.1e}"


def _cell(values: list[float], share: bool = False) -> str:
    """Median over the advisors, and their range when they differ."""
    median = float(np.median(values))
    low, high = min(values), max(values)
    spread = "" if low == high else f" ({_fmt(low, share)} to {_fmt(high, share)})"
    return f"{_fmt(median, share)}{spread}"


def _count(group: _Group) -> str:
    return f"{len(group.advisors)} advisor{'s' if len(group.advisors) != 1 else ''}"


def entropy_table(groups: Sequence[_Group]) -> str:
    """Markdown: one column per group, one row per statistic; each entry the median over the
    group's advisors of that advisor's statistic, with the advisors' range."""
    if not groups:
        return ""
    head = "| per advisor, over its free cells | " + " | ".join(f"{g.label} ({_count(g)})" for g in groups) + " |"
    lines = [head, "|---|" + "---|" * len(groups)]
    for k, q in enumerate(QUANTILES):
        lines.append(f"| smallest action probability, quantile {q:g} | "
                     + " | ".join(_cell([a.min_prob[k] for a in g.advisors]) for g in groups) + " |")
    for k, t in enumerate(THRESHOLDS):
        lines.append(f"| share of cells with a smallest probability below {t:g} | "
                     + " | ".join(_cell([a.share_below[k] for a in g.advisors], share=True) for g in groups) + " |")
    for k, q in enumerate(QUANTILES):
        lines.append(f"| entropy (bits), quantile {q:g} | "
                     + " | ".join(_cell([a.entropy_bits[k] for a in g.advisors], share=True) for g in groups) + " |")
    return "\n".join(lines) + "\n"


def plot_entropy_cdf(groups: Sequence[_Group], path: str | pathlib.Path) -> pathlib.Path:
    """The distribution over free cells of the smallest action probability, one thin line per
    advisor (through its stored quantiles) and a thick one per group (the median advisor's
    quantiles), on a log axis; probabilities of 0 are drawn at ``FLOOR``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from multiadvisor._paths import save_figure

    path = pathlib.Path(path)
    fig = Figure(figsize=(6.4, 4.0))  # no pyplot: no global figure to close, whatever fails
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for index, group in enumerate(groups):
        color = f"C{index}"
        for advisor in group.advisors:
            ax.plot(np.maximum(advisor.min_prob, FLOOR), QUANTILES, color=color, alpha=0.25, lw=0.8)
        median = np.median([a.min_prob for a in group.advisors], axis=0)
        ax.plot(np.maximum(median, FLOOR), QUANTILES, color=color, lw=2.2, marker="o",
                label=f"{group.label} ({_count(group)})")
    for t in THRESHOLDS:
        ax.axvline(t, color="0.6", ls=":", lw=0.8)
    ax.set_xscale("log")
    lowest = min(min(a.min_prob) for g in groups for a in g.advisors)
    ax.set_xlim(max(lowest, FLOOR) / 10, 0.5)
    ax.set_xlabel("smallest action probability in a cell, min_a pi(a|s)")
    ax.set_ylabel("share of free cells (cumulative)")
    ax.set_title("How far advisors go toward forbidding actions")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)


def groups_data(groups: Sequence[_Group]) -> list[dict]:
    """The groups as plain data (the report's ``advisor_entropy``: each advisor's stored row)."""
    return [{"label": g.label, "advisors": [a.as_row() for a in g.advisors]} for g in groups]


def groups_from_data(data: Sequence[dict]) -> list[_Group]:
    return [_Group(g["label"], [AdvisorEntropy.from_row(row) for row in g["advisors"]]) for g in data]


def entropy_section(groups: Sequence[_Group], out: str | pathlib.Path) -> str:
    """The report's markdown section (and ``out/advisor_entropy.png``); "" without advisors."""
    if not groups:
        return ""
    figure = plot_entropy_cdf(groups, pathlib.Path(out) / "advisor_entropy.png")
    return "\n".join([
        "## Advisor entropy", "",
        "Per advisor, over the free cells of its task: the smallest action probability and the "
        "entropy of its actor (2 bits: uniform over 4 actions). With rho = 1, Eq. 7 passes these "
        "probabilities to Eq. 4 unchanged, and a probability near 0 forbids its action; rho = 1 - d "
        "adds d to every action before normalising. Median over advisors (their range).", "",
        entropy_table(groups), f"![advisor entropy]({figure.name})", "",
    ])


def summary(stats: AdvisorEntropy) -> str:
    """One line for a terminal."""
    median = stats.min_prob[QUANTILES.index(0.5)]
    return (f"{stats.cells} cells, median smallest probability {median:.2g}, "
            f"share below 1e-6 {stats.share_below[0]:.2f}, median entropy "
            f"{stats.entropy_bits[QUANTILES.index(0.5)]:.2f} bits")
