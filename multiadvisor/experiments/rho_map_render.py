"""Figures and markdown of a rho map (``rho_map.analyse``'s data): heatmaps over rho x
advisors of each cell metric with and without the correction, AUC against 1 - rho on a log
axis with bootstrap bands, every cell against no advice, and the claims over the map.
Formatting, and counting: every interval and p-value drawn or written is in the data, and the
counts of a set of comparisons (``as_a_family``) are made from them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from multiadvisor._paths import save_figure

from .claims import CONTRADICTED, HOLDS, NOT_RUN, curve_label
from .comparisons import fdr_kept
from .rho_map import CELL_METRICS, advisors_label, cell

TITLES = {
    "jumpstart": "jump-start (first 10 % of episodes)",
    "auc": "AUC (mean return over all episodes)",
    "long_run": "long run (last 10 % of episodes)",
    "never_reached": "share of runs that never reach the goal",
}
#: where rho = 1 (1 - rho = 0) sits on the log axis of 1 - rho
RHO_ONE_AT = 1e-5


def _subplots(*args, figsize: tuple[float, float], **kwargs):
    """A figure and its axes on the Agg canvas, without pyplot (no global figure to close)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(*args, **kwargs)


def halves(data: dict) -> tuple[bool, ...]:
    """The halves of the map that hold cells: with the correction (True), without it (False)."""
    return tuple(correction for correction in (True, False) if any(c["correction"] == correction for c in data["cells"]))


def draw(data: dict, out: Path) -> list[Path]:
    """Both figures of the map, under the names its data gives."""
    heatmaps, auc = data["figures"]
    return [draw_heatmaps(data, out / heatmaps), draw_auc(data, out / auc)]


def _grid(data: dict, metric: str, correction: bool) -> np.ndarray:
    grid = np.full((len(data["advisors"]), len(data["rhos"])), np.nan)
    for i, n in enumerate(data["advisors"]):
        for j, rho in enumerate(data["rhos"]):
            c = cell(data, n, rho, correction)
            if c is not None:
                grid[i, j] = c[metric]["value"]
    return grid


def draw_heatmaps(data: dict, path: Path) -> Path:
    shown = halves(data) or (True,)
    size = (2.0 + 0.85 * len(data["rhos"]) * len(shown), 2.6 * len(CELL_METRICS))
    fig, axes = _subplots(len(CELL_METRICS), len(shown), figsize=size, squeeze=False)
    for row, metric in enumerate(CELL_METRICS):
        grids = [_grid(data, metric, correction) for correction in shown]
        finite = np.concatenate([g[np.isfinite(g)] for g in grids]) if any(np.isfinite(g).any() for g in grids) else None
        low, high = (0.0, 1.0) if metric == "never_reached" or finite is None else (finite.min(), finite.max())
        cmap = "viridis_r" if metric == "never_reached" else "viridis"
        for col, (grid, correction) in enumerate(zip(grids, shown)):
            ax = axes[row, col]
            image = ax.imshow(grid, cmap=cmap, vmin=low, vmax=high, aspect="auto")
            for (i, j), value in np.ndenumerate(grid):
                if np.isfinite(value):
                    text = f"{value:.2f}" if metric == "never_reached" else f"{value:.0f}"
                    shade = (value - low) / (high - low) if high > low else 0.5
                    dark = shade < 0.5 if metric != "never_reached" else shade > 0.5
                    ax.text(j, i, text, ha="center", va="center", fontsize=7, color="white" if dark else "black")
            ax.set_xticks(range(len(data["rhos"])), [f"{r:g}" for r in data["rhos"]], fontsize=7)
            ax.set_yticks(range(len(data["advisors"])), [advisors_label(data, n) for n in data["advisors"]],
                          fontsize=7)
            ax.set_xlabel("rho")
            ax.set_ylabel("advisors")
            ax.set_title(f"{TITLES[metric]}\n{'with' if correction else 'without'} the correction", fontsize=8)
            fig.colorbar(image, ax=ax, fraction=0.04)
    fig.suptitle(f"{data['study']}: the rho map (no advice: AUC "
                 f"{data['no_advice']['auc']['value']:.0f})" if data.get("no_advice") else data["study"], fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def _x(rho: float) -> float:
    return 1.0 - rho if rho < 1.0 else RHO_ONE_AT


def draw_auc(data: dict, path: Path) -> Path:
    shown = halves(data) or (True,)
    fig, axes = _subplots(1, len(shown), figsize=(1.0 + 5.0 * len(shown), 4.2), sharey=True, squeeze=False)
    axes = axes[0]
    rhos = data["rhos"]
    xs = [_x(r) for r in rhos]
    for ax, correction in zip(axes, shown):
        for n in data["advisors"]:
            points = [(x, c["auc"]) for x, rho in zip(xs, rhos) if (c := cell(data, n, rho, correction)) is not None]
            if not points:
                continue
            x = [p[0] for p in points]
            line = ax.plot(x, [p[1]["value"] for p in points], marker="o", ms=3,
                           label=advisors_label(data, n, noun=True))
            ax.fill_between(x, [p[1]["low"] for p in points], [p[1]["high"] for p in points],
                            color=line[0].get_color(), alpha=0.15)
        base = data.get("no_advice")
        if base:
            ax.axhline(base["auc"]["value"], color="black", lw=1, ls="--", label="no advice")
            ax.axhspan(base["auc"]["low"], base["auc"]["high"], color="black", alpha=0.08)
        ax.set_xscale("log")
        ticks = sorted(set(xs))
        ax.set_xticks(ticks, ["0\n(rho=1)" if t == RHO_ONE_AT else f"{t:g}" for t in ticks], fontsize=7)
        ax.minorticks_off()
        ax.set_xlabel("1 - rho")
        ax.set_title(f"{'with' if correction else 'without'} the correction", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"AUC: mean return over all episodes ({_pct(data)} % band)")
    axes[-1].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"{data['study']}: sample efficiency against 1 - rho", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def _pct(data: dict) -> int:
    """The map's interval level in percent."""
    return round(100 * data["ci"])


def _fmt(interval: dict, digits: int = 1) -> str:
    return f"{interval['value']:.{digits}f} [{interval['low']:.{digits}f}, {interval['high']:.{digits}f}]"


def markdown(data: dict, safety: dict | None = None) -> list[str]:
    """The map's section of report.md; ``safety``: its study's safety comparisons (the report's
    ``safety`` of that study, keyed by curve), set out over the map."""
    lines = [f"## The rho map: {data['study']}", ""]
    lines += [f"![{name}]({name})" for name in data["figures"]] + [""]
    base = data.get("no_advice")
    if base:
        never = f", never reach the goal {_fmt(base['never_reached'], 2)}" if base["never_reached"] else ""
        lines += [f"No advice ({base['runs']} runs): jump-start {_fmt(base['jumpstart'])}, AUC {_fmt(base['auc'])}, "
                  f"long run {_fmt(base['long_run'])}{never}.", ""]
    for correction in halves(data):
        lines += [f"AUC {'with' if correction else 'without'} the correction (mean over runs, {_pct(data)} % interval):", ""]
        lines += _table_head(data)
        for n in data["advisors"]:
            row = [_fmt(c["auc"], 0) if (c := cell(data, n, rho, correction)) else "" for rho in data["rhos"]]
            lines.append(f"| {advisors_label(data, n)} | " + " | ".join(row) + " |")
        lines.append("")
        lines += [f"Share of runs that never reach the goal, {'with' if correction else 'without'} the correction:", ""]
        lines += _table_head(data)
        for n in data["advisors"]:
            row = [f"{c['never_reached']['value']:.2f}" if (c := cell(data, n, rho, correction))
                   and c["never_reached"] else "" for rho in data["rhos"]]
            lines.append(f"| {advisors_label(data, n)} | " + " | ".join(row) + " |")
        lines.append("")
    lines += _against_none_lines(data)
    lines += _bumps_lines(data, safety or {})
    read, kept = as_a_family([c for claim in data["claims"] for entry in claim["per_rho"]
                              for c in entry["comparisons"]], data["ci"], data["n_boot"])
    lines += ["### The claims over the map", "",
              "Each claim as a comparison at every rho of the map: the difference of means A - B with its "
              f"{_pct(data)} % bootstrap interval over the paired runs (run r of both curves: the same target, key and, "
              "for equal advisor counts, advisors); it holds where the interval lies above 0 and its bound "
              "clears 0 by its resampling error." + read, ""]
    for claim in data["claims"]:
        holds = ", ".join(f"{r:g}" for r in claim["holds_for"]) or "none"
        against = ", ".join(f"{r:g}" for r in claim["contradicted_for"]) or "none"
        not_run = ", ".join(f"{e['rho']:g}" for e in claim["per_rho"] if e["outcome"] == NOT_RUN)
        lines += [f"**Claim {claim['number']}** ({claim['text']}; {claim['metric']}): holds at rho in {{{holds}}}; "
                  f"contradicted at rho in {{{against}}}" + (f"; not run at rho in {{{not_run}}}" if not_run else "")
                  + ".", ""]
        if claim["per_rho"]:
            first = claim["per_rho"][0]
            heads = [f"{c['a']} - {c['b']}".replace(f"rho={first['rho']!r}", "rho") for c in first["comparisons"]]
            lines.append("| rho | outcome | " + " | ".join(heads) + " |")
            lines.append("|---|---|" + "---|" * len(claim["per_rho"][0]["comparisons"]))
            for entry in claim["per_rho"]:
                diffs = [_fmt(c["diff"]) + mark(c, kept) + ("" if c["paired"] else " (unpaired)")
                         if "diff" in c else c["outcome"] for c in entry["comparisons"]]
                lines.append(f"| {entry['rho']:g} | {entry['outcome']} | " + " | ".join(diffs) + " |")
        lines.append("")
    for number, why in data["not_in_map"].items():
        lines += [f"**Claim {number}**: not evaluated over the map ({why}).", ""]
    return lines


def _table_head(data: dict) -> list[str]:
    """The head of a table of the map: a row of advisors, a column of each rho."""
    return ["| advisors | " + " | ".join(f"rho {r:g}" for r in data["rhos"]) + " |",
            "|---" * (len(data["rhos"]) + 1) + "|"]


def _against_none_lines(data: dict) -> list[str]:
    """Every cell's AUC against no advice (``rho_map.analyse``'s ``against_none``): a table per
    half of the map, the paired difference in each cell and its outcome where it has one."""
    against = data.get("against_none")
    if not against or not against["per_rho"]:
        return []
    by_cell = {(c["a"], entry["rho"]): c for entry in against["per_rho"] for c in entry["comparisons"]}
    repeated = _repeated(data)
    counted = [c for c in by_cell.values() if "diff" in c and c["a"] not in repeated]
    holds = sum(c["outcome"] == HOLDS for c in counted)
    worse = sum(c["outcome"] == CONTRADICTED for c in counted)
    read, kept = as_a_family(counted, data["ci"], data["n_boot"])
    by_label = {label: c for (label, _), c in by_cell.items()}  # a cell's label names its rho too
    kept = _with_twins(kept, repeated, by_label.get)
    lines = ["### Advice against no advice", "",
             f"AUC of each cell minus that of no advice (paired difference, {_pct(data)} % interval): higher "
             f"at {holds} of the {len(counted)} cells, lower at {worse}, neither shown at the rest "
             "(the claims' test, below)" + _repeats_note(repeated) + "." + read, ""]
    for correction in (True, False):
        rows = []
        for n in data["advisors"]:
            entries = [by_cell.get((curve_label(n, rho, correction), rho)) for rho in data["rhos"]]
            if not any(e and "diff" in e for e in entries):
                continue
            row = [(_fmt(e["diff"], 0) + {HOLDS: " higher", CONTRADICTED: " lower"}.get(e["outcome"], "")
                    + mark(e, kept))
                   if e and "diff" in e else "" for e in entries]
            rows.append(f"| {advisors_label(data, n)} | " + " | ".join(row) + " |")
        if rows:
            lines += [f"{'With' if correction else 'Without'} the correction:", "",
                      *_table_head(data), *rows, ""]
    return lines


#: the safety comparisons over the map: their keys in a curve's ``safety`` and their names
BUMP_MEASURES = {"auc": "bumps per episode", "jumpstart": "bumps per episode, first 10 %", "per_step": "bumps per step"}


def _bumps_lines(data: dict, safety: dict) -> list[str]:
    """Every cell's wall bumps against no advice (the report's safety comparisons of the map's
    study, ``analysis._safety``): how many cells are safer and less safe per half of the map and
    measure, and the per-episode differences over the map."""
    by_cell = {(c["advisors"], c["rho"], c["correction"]): safety[c["curve"]] for c in data["cells"]
               if c.get("curve") in safety}
    if not by_cell:
        return []
    repeated = _repeated(data)
    counted = {key: v for key, v in by_cell.items()
               if curve_label(*key) not in repeated}  # a cell of the same runs as another, once
    read, kept = as_a_family([v[key] for v in counted.values() for key in BUMP_MEASURES], data["ci"],
                             data["n_boot"], ("safer", "less safe"))
    by_label = {curve_label(*key): v for key, v in by_cell.items()}
    kept = _with_twins(kept, repeated, lambda label: by_label.get(label, {}).get("auc"))  # the grid's measure
    lines = ["### Bumps against no advice", "",
             "Each cell's wall bumps against no advice: no advice less the cell, paired, "
             f"{_pct(data)} % interval (the safety section's comparisons); a cell is safer where it "
             "clears 0 from above, less safe from below" + _repeats_note(repeated) + "." + read, "",
             "| correction | measure | safer | less safe | neither shown |", "|---|---|---:|---:|---:|"]
    for correction in halves(data):
        shown = [v for (_, _, corr), v in counted.items() if corr == correction]
        for key, name in BUMP_MEASURES.items():
            outcomes = [v[key]["outcome"] for v in shown if "diff" in v[key]]
            safer, worse = outcomes.count(HOLDS), outcomes.count(CONTRADICTED)
            lines.append(f"| {'with' if correction else 'without'} | {name} | {safer} | {worse} | "
                         f"{len(outcomes) - safer - worse} |")
    lines.append("")
    for correction in halves(data):
        rows = []
        for n in data["advisors"]:
            entries = [by_cell.get((n, rho, correction), {}).get("auc") for rho in data["rhos"]]
            if any(e and "diff" in e for e in entries):
                rows.append(f"| {advisors_label(data, n)} | " + " | ".join(
                    _fmt(e["diff"]) + {HOLDS: " safer", CONTRADICTED: " less safe"}.get(e["outcome"], "")
                    + mark(e, kept) if e and "diff" in e else "" for e in entries) + " |")
        if rows:
            lines += [f"Fewer bumps an episode than no advice, {'with' if correction else 'without'} the correction:",
                      "", *_table_head(data), *rows, ""]
    return lines


def _repeated(data: dict) -> dict[str, str]:
    """The cells whose runs are another cell's, each label to that cell's: where a pool caps two
    advisor counts at its size (``advisors_run``), the second count's cell at each rho and half."""
    first: dict[tuple, str] = {}
    out = {}
    for c in data["cells"]:
        run = data.get("advisors_run", {}).get(str(c["advisors"]), c["advisors"])
        key = (run, c["rho"], c["correction"])
        if key in first:
            out[c["label"]] = first[key]
        first.setdefault(key, c["label"])
    return out


def _with_twins(kept: set[int], repeated: dict[str, str], comparison_of) -> set[int]:
    """``kept`` (ids of comparisons) with each repeated cell's comparison (``comparison_of(label)``)
    where the comparison of the cell whose runs it holds is kept: a twin takes its cell's mark."""
    twins = [(comparison_of(label), comparison_of(first)) for label, first in repeated.items()]
    return kept | {id(twin) for twin, first in twins if twin is not None and id(first) in kept}


def _repeats_note(repeated: dict[str, str]) -> str:
    return (f"; {len(repeated)} cells hold the runs of a cell in another row (advisor counts the pool caps "
            "alike) and are not counted again" if repeated else "")


#: marks a comparison that the false discovery rate's control keeps (``as_a_family``)
KEPT_MARK = "†"


def as_a_family(comparisons: list[dict], ci: float, n_boot: int, words: tuple[str, str] = ("higher", "lower")
                ) -> tuple[str, set[int]]:
    """Many comparisons (a map's, a safety table's) read as a set: how many would be shown
    either way with no effect anywhere (each interval misses 0 with probability 1 - ci), and
    how many of those shown the Benjamini-Hochberg procedure keeps at a false discovery rate
    of 1 - ci over the set, and the Benjamini-Yekutieli one, which holds it under any dependence
    (``comparisons.fdr_kept``); where ``n_boot`` resamples cannot give a p-value under the
    procedure's first line, it says so. The sentence, and the ids of the comparisons BH keeps."""
    compared = sum("diff" in c for c in comparisons)
    if not compared:
        return "", set()
    pct, q = round(100 * ci), 1 - ci

    def counts(flags):
        return [sum(flag and c["outcome"] == outcome for c, flag in zip(comparisons, flags))
                for outcome in (HOLDS, CONTRADICTED)]

    flags = fdr_kept(comparisons, q)
    (up, down), (up_any, down_any) = counts(flags), counts(fdr_kept(comparisons, q, any_dependence=True))
    floor = 2.0 / (n_boot + 1)  # the smallest p-value n_boot resamples give (``stats.bootstrap_p_value``)
    coarse = (f" With {n_boot} resamples no p-value is below {floor:.2g}, above the first line q / m = "
              f"{q / compared:.2g}: too few resamples for a set this large." if floor > q / compared else "")
    return (f" With no effect anywhere, about {q * compared:.1f} of these {compared} comparisons "
            f"would come out {words[0]} or {words[1]} by chance ({pct} % intervals). Holding the false "
            f"discovery rate over the {compared} at a nominal {100 - pct} % (the Benjamini-Hochberg procedure on "
            f"their bootstrap p-values) keeps {up} of those shown {words[0]} and {down} of those shown "
            f"{words[1]} (marked {KEPT_MARK}); under any dependence between them (the Benjamini-Yekutieli "
            f"procedure) {up_any} and {down_any}.{coarse}",
            {id(c) for c, flag in zip(comparisons, flags) if flag})


def mark(comparison: dict, kept: set[int]) -> str:
    return f" {KEPT_MARK}" if id(comparison) in kept else ""
