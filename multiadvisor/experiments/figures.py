"""Figures of a study: learning curves with bootstrap bands, performance profiles,
advice-entropy maps, growing pools.

The curves, bands and profiles arrive computed (``analysis``: what report.json holds); these
functions only draw them. Built on ``matplotlib.figure.Figure`` (Agg canvas) rather than
pyplot, so plotting needs no display and keeps no global state of ours. Every function writes
one PNG and returns its path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from multiadvisor._paths import save_figure

_DPI = 130
#: curves a figure labels and bands; past it (a rho map's 91) the lines alone are drawn, with
#: no legend: it would not fit beside the axes, and the map's own figures tell the curves apart
MAX_LABELLED = 20


def _save(fig: Figure, out_png: str | Path) -> Path:
    return save_figure(fig, out_png, dpi=_DPI)


def plot_curves(
    curves: Mapping[str, Mapping[str, Sequence[float]]],
    out_png: str | Path,
    title: str,
    ylabel: str = "return",
    smoothing: int = 1,
    ci: float = 0.95,
) -> Path:
    """One line per curve label: ``curves[label]`` holds ``mean``, ``low`` and ``high`` (one
    value per episode: the mean over runs and its ``ci`` bootstrap band) and ``runs``.
    ``smoothing`` is the moving-average window the runs were smoothed with (for the subtitle).
    The legend (label and run count) sits outside the axes so it never hides a curve; past
    ``MAX_LABELLED`` curves only their means are drawn, unlabelled."""
    fig = Figure(figsize=(10, 5.2), layout="constrained")
    ax = fig.add_subplot()
    colours = _colours(len(curves))
    labelled = len(curves) <= MAX_LABELLED
    for colour, (label, band) in zip(colours, curves.items()):
        mean = np.asarray(band["mean"], dtype=np.float64)
        x = np.arange(1, mean.size + 1)
        ax.plot(x, mean, color=colour, lw=1.6 if labelled else 0.8, label=f"{label} (n={band['runs']})")
        if labelled:
            ax.fill_between(x, np.asarray(band["low"], dtype=np.float64), np.asarray(band["high"], dtype=np.float64),
                            color=colour, alpha=0.22, lw=0)
    ax.set_xlabel("episode")
    ax.set_ylabel(ylabel)
    subtitle = (f"mean over runs, {round(100 * ci)}% bootstrap band" if labelled
                else f"{len(curves)} curves, the mean over each one's runs (too many to label)")
    if smoothing > 1:
        subtitle += f", moving average over {smoothing} episodes"
    ax.set_title(f"{title}\n{subtitle}", fontsize=11)
    ax.grid(alpha=0.3)
    ax.margins(x=0.01)
    if curves and labelled:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, frameon=False)
    return _save(fig, out_png)


def plot_profiles(
    taus: Sequence[float],
    curves: Mapping[str, Mapping[str, Sequence[float]]],
    out_png: str | Path,
    title: str,
    xlabel: str = "normalised score (tau)",
    ci: float = 0.95,
) -> Path:
    """Performance profiles (rliable's ``plot_performance_profiles`` on our axes):
    ``curves[label]`` holds ``profile``, ``low`` and ``high`` over ``taus``, and ``runs``;
    past ``MAX_LABELLED`` curves unlabelled, without bands (as ``plot_curves``)."""
    from rliable.plot_utils import plot_performance_profiles

    fig = Figure(figsize=(10, 5.2), layout="constrained")
    ax = fig.add_subplot()
    labels = {label: f"{label} (n={c['runs']})" for label, c in curves.items()}
    profiles = {labels[k]: np.asarray(c["profile"]) for k, c in curves.items()}
    labelled = len(curves) <= MAX_LABELLED
    bands = {labels[k]: (np.asarray(c["low"]), np.asarray(c["high"])) for k, c in curves.items()} if labelled else None
    plot_performance_profiles(profiles, np.asarray(taus), performance_profile_cis=bands, ax=ax,
                              colors=dict(zip(profiles, _colours(len(profiles)))), xlabel=xlabel,
                              ylabel="share of runs with a score above tau", labelsize="medium",
                              ticklabelsize="medium", alpha=0.2)
    for line in ax.lines:  # rliable applies a given linewidth to its first curve only
        line.set_linewidth(1.6 if labelled else 0.8)
    what = (f"{round(100 * ci)}% bootstrap band" if labelled
            else f"{len(curves)} curves (too many to label)")
    ax.set_title(f"{title}\nshare of runs above each threshold, {what}", fontsize=11)
    if curves and labelled:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, frameon=False)
    return _save(fig, out_png)


def _colours(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(k % cmap.N) for k in range(n)]


def advice_entropy(advice_table: np.ndarray) -> np.ndarray:
    """Entropy in bits (0..2) of each state's advice distribution, rows renormalised first."""
    p = np.asarray(advice_table, dtype=np.float64)
    p = p / np.clip(p.sum(axis=1, keepdims=True), 1e-300, None)
    logs = np.log2(np.where(p > 0, p, 1.0))  # 0 log 0 = 0
    return -(p * logs).sum(axis=1)


def plot_advice_map(
    advice_table: np.ndarray,
    walls: np.ndarray,
    out_png: str | Path,
    title: str,
    target_cells: Sequence[tuple[int, int]] = (),
    advisor_cells: Sequence[tuple[int, int]] = (),
    n_advisors: int = 0,
    arrows: bool = True,
) -> Path:
    """Entropy of the advice in every cell of a grid family (observation = y * cols + x),
    ``walls`` (rows, cols) masked. ``target_cells`` (y, x) are outlined (the family's
    ``marked_cells`` of the target: in Five Rooms its two moving doors); ``advisor_cells``
    are dots whose size grows with how often a cell is listed (the advisors' marked cells). With ``arrows``, each free cell also
    shows the advice's mean move (right minus left, down minus up), which makes a pull
    toward one side of a wall visible. Actions: 0 up, 1 down, 2 left, 3 right."""
    walls = np.asarray(walls, dtype=bool)
    if walls.ndim != 2:
        raise ValueError(f"walls must be a (rows, cols) mask, got shape {walls.shape}")
    rows, cols = walls.shape
    table = np.asarray(advice_table, dtype=np.float64)
    if table.shape != (rows * cols, 4):
        raise ValueError(f"advice table must be ({rows * cols}, 4), got {table.shape}")
    entropy = np.ma.masked_array(advice_entropy(table).reshape(rows, cols), mask=walls)

    fig = Figure(figsize=(8.2, 8.0), layout="constrained")
    ax = fig.add_subplot()
    from matplotlib import colormaps

    cmap = colormaps["viridis"].with_extremes(bad="#3a3a3a")
    image = ax.imshow(entropy, cmap=cmap, vmin=0.0, vmax=2.0, origin="upper", interpolation="nearest")
    fig.colorbar(image, ax=ax, shrink=0.8, label="advice entropy (bits)")

    if arrows:
        p = table / np.clip(table.sum(axis=1, keepdims=True), 1e-300, None)
        u = (p[:, 3] - p[:, 2]).reshape(rows, cols)
        v = (p[:, 1] - p[:, 0]).reshape(rows, cols)
        ys, xs = np.nonzero(~walls)
        # angles/scale in data units: with the y axis pointing down, v > 0 points down the grid.
        ax.quiver(xs, ys, u[ys, xs], v[ys, xs], angles="xy", scale_units="xy", scale=2.2,
                  color="white", alpha=0.75, width=0.0025, headwidth=3.5)

    shared: dict[tuple[int, int], int] = {}
    for cell in advisor_cells:
        shared[tuple(cell)] = shared.get(tuple(cell), 0) + 1
    if shared:
        cells = np.array(list(shared))
        counts = np.array(list(shared.values()), dtype=float)
        ax.scatter(cells[:, 1], cells[:, 0], s=12 + 40 * np.sqrt(counts / counts.max()),
                   color="#ff8c00", edgecolor="black", lw=0.5, zorder=3,
                   label=f"advisors' doors ({n_advisors} advisors)")
    for k, (y, x) in enumerate(target_cells):
        ax.add_patch(_cell_outline(x, y, label="target's doors" if k == 0 else None))
    step = max(1, max(rows, cols) // 9)
    ax.set_xticks(range(0, cols, step))
    ax.set_yticks(range(0, rows, step))
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(title, fontsize=11)
    if shared or target_cells:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.07), ncol=2, fontsize=9, frameon=False)
    return _save(fig, out_png)


def _cell_outline(x: int, y: int, label: str | None):
    from matplotlib.patches import Rectangle

    return Rectangle((x - 0.5, y - 0.5), 1, 1, fill=False, edgecolor="#ff2d2d", lw=2.2, zorder=4, label=label)


def plot_growing(
    curves: Mapping[str, Mapping[str, Sequence[float]]],
    out_png: str | Path,
    title: str = "growing pool",
    ylabel: str = "area under the curve (mean return)",
    xlabel: str = "k: earlier agents advising the new one",
    ci: float = 0.95,
) -> Path:
    """Performance of a growing pool's agents against k, the number of earlier agents that
    advised each (0 for those trained from scratch): one line per curve, ``curves[label]``
    holding ``k``, ``auc``, ``low``, ``high`` and ``runs`` per k. An interval is drawn where a
    k has two runs or more (one run has none)."""
    fig = Figure(figsize=(10, 4.8), layout="constrained")
    ax = fig.add_subplot()
    for colour, (label, c) in zip(_colours(len(curves)), curves.items()):
        k, runs = np.asarray(c["k"]), np.asarray(c["runs"])
        values, low, high = (np.asarray(c[name], dtype=np.float64) for name in ("auc", "low", "high"))
        ax.plot(k, values, "o-", color=colour, ms=3, lw=1.4, label=f"{label} (runs per k: {runs.max()})")
        several = runs >= 2
        if several.any():
            ax.errorbar(k[several], values[several], yerr=[values[several] - low[several], high[several] - values[several]],
                        fmt="none", ecolor=colour, capsize=3, lw=1.0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(f"{title}\nmean over the runs of each k, {round(100 * ci)}% bootstrap interval where a k has several",
                 fontsize=11)
    ax.grid(alpha=0.3)
    if curves:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, frameon=False)
    return _save(fig, out_png)
