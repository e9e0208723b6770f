"""The claims report: reads a results store, checks the paper's five claims with bootstrap
intervals, draws each study's figures and writes ``report.md`` and ``report.json``.

The report only reads the store. Every number in ``report.md`` is also in ``report.json``,
so a test (or a reader) can recompute it from the store's rows.
"""

from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from multiadvisor.experiments import figures
from multiadvisor.experiments.claims import (
    CLAIMS,
    NOT_RUN,
    NOT_SHOWN,
    Claim,
    claim_verdict,
    comparison_outcome,
    curve_label,
)
from multiadvisor.experiments.stats import (
    METRIC_DESCRIPTIONS,
    METRICS,
    WORST_RETURN,
    bootstrap_ci,
    bootstrap_difference,
    jumpstart,
)
from multiadvisor.experiments.store import ResultsStore

#: fewer runs than this in a curve and its interval says nothing: the comparison is 'not shown'
MIN_RUNS = 2
REPORT_FORMAT = 1


@dataclass
class _Curve:
    label: str
    runs: list[dict]  # done runs, in id order
    failed: int
    episodes: dict[str, np.ndarray] = field(default_factory=dict)  # (runs, n_episodes) arrays
    n_episodes: int = 0
    truncated: bool = False  # runs had different episode counts: cut to the shortest


@dataclass
class _Study:
    row: dict
    slug: str  # file-name stem of its figures
    curves: dict[str, _Curve]
    all_runs: list[dict]  # done and failed
    figures: list[str] = field(default_factory=list)


def write_report(
    store_path: str | Path,
    out_dir: str | Path,
    studies: Iterable[str | int] | None = None,
    optimal_return: Callable[[tuple[int, int]], float] | str | None = "family",
    n_boot: int = 2000,
    ci: float = 0.95,
    seed: int = 0,
    smoothing: int | None = None,
) -> Path:
    """Write ``out_dir/report.md``, ``out_dir/report.json`` and the figures; return the
    report.md path. ``studies`` restricts the report to study names or ids. ``optimal_return``
    maps a run's task columns (doors_i, doors_j) to its optimal return; the default
    ``"family"`` asks each study's task family (``multiadvisor.families``), and None, or a
    family that is not registered or knows no optimal return, skips the normalised-score
    figures. ``smoothing`` is the figures' moving-average window (default: 2% of
    the episodes)."""
    with ResultsStore.open_existing(store_path) as store:  # refuses a missing or foreign file first
        loaded, unknown = _load(store, studies)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    boot = dict(n_boot=n_boot, ci=ci, seed=seed)

    for study in loaded:
        study.figures = _draw(study, out, optimal_return, smoothing, boot)
    claim_results = [_check_claim(claim, loaded, boot) for claim in CLAIMS]
    data = {
        "format": REPORT_FORMAT,
        "generated_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "store": str(Path(store_path)),
        "bootstrap": {**boot, "method": "percentile bootstrap over runs"},
        "metrics": METRIC_DESCRIPTIONS,
        "code_versions": sorted({r["code_version"] for s in loaded for r in s.all_runs}),
        "total_wall_s": float(sum(r["wall_s"] for s in loaded for r in s.all_runs)),
        "total_env_steps": int(sum(r["env_steps"] for s in loaded for r in s.all_runs)),
        "unknown_studies": unknown,
        "families": sorted({s.row["family"] for s in loaded}),
        "studies": [_study_summary(s, boot) for s in loaded],
        "claims": claim_results,
    }
    (out / "report.json").write_text(json.dumps(_finite(data), indent=2) + "\n")
    path = out / "report.md"
    from .entropy import entropy_section

    path.write_text(_markdown(data, out) + entropy_section([store_path], out))
    return path


# -- loading ---------------------------------------------------------------------------------


def _load(store: ResultsStore, wanted: Iterable[str | int] | None) -> tuple[list[_Study], list[str]]:
    rows = store.studies()
    unknown: list[str] = []
    if wanted is not None:
        wanted = list(wanted)
        keep = [r for r in rows if r["name"] in wanted or r["id"] in wanted]
        unknown = [str(w) for w in wanted if not any(w in (r["name"], r["id"]) for r in rows)]
        rows = keep
    names = [r["name"] for r in rows]
    loaded = []
    for row in rows:
        slug = row["name"]
        if names.count(slug) > 1:  # the same study under several profiles/families/seeds
            slug = f"{row['name']}-{row['profile']}-{row['family']}-seed{row['seed']}"
        all_runs = store.runs(study_id=row["id"], status=None)
        curves: dict[str, _Curve] = {}
        for run in all_runs:
            curve = curves.setdefault(run["curve"], _Curve(run["curve"], [], 0))
            if run["status"] == "done":
                curve.runs.append(run)
            else:
                curve.failed += 1
        for curve in curves.values():
            if not curve.runs:
                continue
            counts = [int(r["episodes"]) for r in curve.runs]
            curve.n_episodes, curve.truncated = min(counts), len(set(counts)) > 1
            if curve.n_episodes > 0:
                curve.episodes = store.episode_table([r["id"] for r in curve.runs], curve.n_episodes)
        # "no advice" first, the rest as the study wrote them
        order = sorted(curves, key=lambda label: label != curve_label(0, None))
        loaded.append(_Study(row, slug, {k: curves[k] for k in order}, all_runs))
    return loaded, unknown


def _usable(curve: _Curve | None) -> bool:
    return curve is not None and curve.n_episodes > 0


# -- numbers -----------------------------------------------------------------------------------


def _interval(values: np.ndarray, boot: dict) -> dict:
    point, low, high = bootstrap_ci(values, **boot)
    return {"value": point, "low": low, "high": high, "runs": int(np.size(values))}


def _check_claim(claim: Claim, loaded: list[_Study], boot: dict) -> dict:
    """The claim's comparisons and verdict, once per stored study of the claim's name."""
    base = {"number": claim.number, "text": claim.text, "study": claim.study, "metric": claim.metric}
    matches = [s for s in loaded if s.row["name"] == claim.study]
    if not matches:
        return {**base, "results": [], "verdict": NOT_RUN,
                "note": f"study {claim.study!r} is not in this results store"}
    results = []
    for study in matches:
        comparisons, missing = [], []
        # A profile that caps advisor counts (smoke) runs the paper's curves under other
        # labels; the study's definition maps each paper label to the label it ran under.
        roles = (study.row.get("definition_json") or {}).get("curve_roles", {})
        for comp in claim.comparisons:
            label_a, label_b = roles.get(comp.a, comp.a), roles.get(comp.b, comp.b)
            entry: dict[str, Any] = {"a": label_a, "b": label_b, "metric": comp.metric, "primary": comp.primary}
            curve_a, curve_b = study.curves.get(label_a), study.curves.get(label_b)
            absent = [lbl for c, lbl in ((curve_a, label_a), (curve_b, label_b)) if not _usable(c)]
            if absent:
                missing += [m for m in absent if m not in missing]
                entry.update(outcome=NOT_RUN, note="no done runs of " + ", ".join(absent))
                comparisons.append(entry)
                continue
            metric = METRICS[comp.metric]
            values_a = metric(curve_a.episodes["return"])
            values_b = metric(curve_b.episodes["return"])
            diff, low, high = bootstrap_difference(values_a, values_b, **boot)
            entry.update(A=_interval(values_a, boot), B=_interval(values_b, boot),
                         diff={"value": diff, "low": low, "high": high})
            if min(values_a.size, values_b.size) < MIN_RUNS:
                entry.update(outcome=NOT_SHOWN, note=f"fewer than {MIN_RUNS} runs in a curve")
            else:
                entry["outcome"] = comparison_outcome(low, high)
            comparisons.append(entry)
        verdict = claim_verdict(c["outcome"] for c in comparisons if c["primary"])
        note = f"missing curves: {', '.join(missing)}" if missing else ""
        results.append({"study_id": study.row["id"], "profile": study.row["profile"],
                        "family": study.row["family"], "seed": study.row["seed"],
                        "figures": study.figures, "comparisons": comparisons,
                        "verdict": verdict, "note": note})
    # One verdict per claim: the single study's, or the list when several studies share a name.
    verdicts = [r["verdict"] for r in results]
    return {**base, "results": results, "verdict": verdicts[0] if len(set(verdicts)) == 1 else "mixed",
            "note": ""}


def _study_summary(study: _Study, boot: dict) -> dict:
    curves = {}
    for label, curve in study.curves.items():
        entry: dict[str, Any] = {"runs": len(curve.runs), "failed": curve.failed,
                                 "episodes": curve.n_episodes, "truncated": curve.truncated}
        if _usable(curve):
            ep = curve.episodes
            reached = ep["return"] > -ep["length"] + 0.5  # SPEC 1: only the goal step pays +100
            entry.update(
                auc=_interval(ep["return"].mean(axis=1), boot),
                goal_reached=float(reached.mean()),
                bumps_per_episode=_interval(ep["bumps"].mean(axis=1), boot),
                bumps_per_episode_early=float(jumpstart(ep["bumps"]).mean()),
                bumps_per_step=float(ep["bumps"].sum() / max(1, ep["length"].sum())),
                fallbacks_per_episode=float(ep["fallbacks"].mean()),
                fallbacks_total=int(ep["fallbacks"].sum()),
                episodes_with_fallback=float((ep["fallbacks"] > 0).mean()),
                correction_fallbacks_per_episode=float(ep["correction_fallbacks"].mean()),
                correction_fallbacks_total=int(ep["correction_fallbacks"].sum()),
            )
        curves[label] = entry
    growing = _growing(study, boot)
    return {"id": study.row["id"], "name": study.row["name"], "profile": study.row["profile"],
            "family": study.row["family"], "seed": study.row["seed"],
            "definition": study.row["definition_json"], "figures": study.figures,
            "curves": curves, **({"growing": growing} if growing else {})}


def _growing(study: _Study, boot: dict) -> dict | None:
    """AUC of a growing pool's agents grouped by k, the number of earlier agents advising each."""
    by_k: dict[int, list[float]] = {}
    for curve in study.curves.values():
        for row, run in enumerate(curve.runs):
            if run["kind"] == "growing" and _usable(curve):
                by_k.setdefault(len(run["advisor_ids_json"]), []).append(
                    float(curve.episodes["return"][row].mean()))
    if not by_k:
        return None
    ks = sorted(by_k)
    stats = [_interval(np.asarray(by_k[k]), boot) for k in ks]
    return {"k": ks, "auc": [s["value"] for s in stats], "low": [s["low"] for s in stats],
            "high": [s["high"] for s in stats], "runs": [s["runs"] for s in stats]}


# -- figures -----------------------------------------------------------------------------------


def _draw(study: _Study, out: Path, optimal_return, smoothing: int | None, boot: dict) -> list[str]:
    usable = {k: c for k, c in study.curves.items() if _usable(c)}
    if not usable:
        return []
    n_episodes = max(c.n_episodes for c in usable.values())
    window = smoothing if smoothing is not None else max(1, n_episodes // 50)
    row = study.row
    title = f"{row['name']} ({row['family']}, profile {row['profile']}, seed {row['seed']})"
    fig_boot = {"n_boot": boot["n_boot"], "seed": boot["seed"]}
    names = []
    figures.plot_curves({k: c.episodes["return"] for k, c in usable.items()},
                        out / f"{study.slug}_return.png", title, smoothing=window, **fig_boot)
    names.append(f"{study.slug}_return.png")
    worst = WORST_RETURN
    if optimal_return == "family":
        optimal_return, worst = _family_scale(row["family"])
    if optimal_return is not None:
        optimal = {k: np.array([optimal_return((r["doors_i"], r["doors_j"])) for r in c.runs])
                   for k, c in usable.items()}
        if all(np.all(v > worst) for v in optimal.values()):  # else the score has no scale
            figures.plot_normalised({k: c.episodes["return"] for k, c in usable.items()}, optimal,
                                    out / f"{study.slug}_normalised.png", f"{title}: normalised score",
                                    smoothing=window, worst=worst, **fig_boot)
            names.append(f"{study.slug}_normalised.png")
    figures.plot_curves({k: c.episodes["bumps"] for k, c in usable.items()},
                        out / f"{study.slug}_bumps.png", f"{title}: moves into a wall",
                        ylabel="wall bumps per episode", smoothing=window, **fig_boot)
    names.append(f"{study.slug}_bumps.png")
    growing = _growing(study, boot)
    if growing:
        figures.plot_growing(growing["k"], growing["auc"], growing["low"], growing["high"],
                             out / f"{study.slug}_by_k.png", title=f"{title}: growing pool")
        names.append(f"{study.slug}_by_k.png")
    return names


def _family_scale(name: str):
    """((doors_i, doors_j) -> optimal return, worst return) of a registered family that knows
    both, else (None, None): the normalised score is then not drawn."""
    from multiadvisor.families import get_family

    try:
        family = get_family(name)
    except ValueError:
        return None, None
    if family.worst_return is None or family.optimal_return(0) is None:
        return None, None
    return (lambda columns: float(family.optimal_return(family.member_from_columns(*columns)))), family.worst_return


# -- writing -----------------------------------------------------------------------------------


def _finite(value: Any) -> Any:
    """JSON has no NaN/inf: write them as null."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def _fmt(x: float | None, digits: int = 1) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _fmt_interval(entry: dict | None, digits: int = 1) -> str:
    if not entry:
        return "n/a"
    return f"{_fmt(entry['value'], digits)} [{_fmt(entry['low'], digits)}, {_fmt(entry['high'], digits)}]"


def _embed(names: Iterable[str], out: Path) -> list[str]:
    return [f"![{n}]({n})" for n in names if (out / n).exists()]


def _markdown(data: dict, out: Path) -> str:
    boot = data["bootstrap"]
    pct = int(round(100 * boot["ci"]))
    lines = [
        f"# Advised BDPI on {', '.join(data['families']) or 'no task'}: claims report",
        "",
        f"Generated {data['generated_at']} from `{data['store']}`.",
        "",
        f"- Code version(s): {', '.join(f'`{v}`' for v in data['code_versions']) or 'none'}",
        f"- Total wall time (all runs, done and failed): {data['total_wall_s'] / 3600:.2f} h "
        f"({data['total_wall_s']:.0f} s); total environment steps: {data['total_env_steps']:,}",
        f"- Statistics: {boot['method']}, {boot['n_boot']} resamples, {pct}% intervals, seed {boot['seed']}. "
        "A comparison A > B *holds* when the interval of A - B is above 0 and is *contradicted* "
        "when it is below 0; a claim holds when all its primary comparisons hold.",
        "- Metrics (per run, then averaged over runs): "
        + "; ".join(data["metrics"].values()) + ".",
        "- Normalised score, where drawn: (return - worst) / (optimal return - worst) per run, worst "
        "being the return of an episode that never reaches the goal (-500 in Five Rooms): 0 for "
        "such an episode, 1 for an optimal one (the plain ratio return / optimal is undefined "
        "where the optimal return is 0 and flips sign below it).",
        "",
    ]
    if data["unknown_studies"]:
        lines += [f"Requested but not in the store: {', '.join(data['unknown_studies'])}.", ""]
    lines += ["## Runs per curve", ""]
    if not data["studies"]:
        lines += ["The store holds no studies.", ""]
    for study in data["studies"]:
        lines += [
            f"**{study['name']}** (id {study['id']}, profile `{study['profile']}`, family "
            f"`{study['family']}`, seed {study['seed']})",
            "",
            "| curve | runs done | failed | episodes | mean return over all episodes [CI] | goal reached |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for label, c in study["curves"].items():
            episodes = f"{c['episodes']}" + (" (cut to shortest)" if c["truncated"] else "")
            reached = f"{100 * c['goal_reached']:.1f}%" if "goal_reached" in c else "n/a"
            lines.append(f"| {label} | {c['runs']} | {c['failed']} | {episodes} | "
                         f"{_fmt_interval(c.get('auc'))} | {reached} |")
        lines.append("")

    embedded: set[str] = set()  # a study's figures are shown under its first claim only
    for claim in data["claims"]:
        lines += [f"## Claim {claim['number']}", "", f"> {claim['text']}", "",
                  f"Study `{claim['study']}`, metric: {claim['metric']}.", ""]
        if not claim["results"]:
            lines += [f"**Not run**: {claim['note']}.", ""]
            continue
        for result in claim["results"]:
            if len(claim["results"]) > 1:
                lines += [f"### {claim['study']}: profile `{result['profile']}`, family "
                          f"`{result['family']}`, seed {result['seed']}", ""]
            lines += [
                f"| comparison (A > B) | metric | A [{pct}% CI] (runs) | B [{pct}% CI] (runs) | "
                f"A - B [{pct}% CI] | outcome |",
                "|---|---|---:|---:|---:|---|",
            ]
            for comp in result["comparisons"]:
                name = f"{comp['a']} > {comp['b']}" + ("" if comp["primary"] else " (secondary)")
                if comp["outcome"] == NOT_RUN:
                    lines.append(f"| {name} | {comp['metric']} | | | | not run ({comp['note']}) |")
                    continue
                outcome = comp["outcome"] + (f" ({comp['note']})" if comp.get("note") else "")
                lines.append(
                    f"| {name} | {comp['metric']} | {_fmt_interval(comp['A'])} ({comp['A']['runs']}) | "
                    f"{_fmt_interval(comp['B'])} ({comp['B']['runs']}) | {_fmt_interval(comp['diff'])} | {outcome} |"
                )
            lines += ["", f"Verdict: **{result['verdict']}**" + (f" ({result['note']})" if result["note"] else ""), ""]
            figs = _embed([f for f in result["figures"] if f not in embedded], out)
            embedded.update(result["figures"])
            if figs:
                lines += figs + [""]
            elif result["figures"]:
                lines += ["Figures: see the first claim on this study.", ""]

    lines += _safety_section(data)
    lines += _other_sections(data, out)
    return "\n".join(lines) + "\n"


def _safety_section(data: dict) -> list[str]:
    lines = [
        "## Safety: wall bumps, and the zero fallback",
        "",
        "The paper says advice makes the new agent safer. A bump is a move into a wall or the "
        "grid's edge (the agent stays in place). The zero fallbacks of SPEC 3: an acting "
        "fallback is a step acted on the advice alone because the Eq.-4 product of actor and "
        "advice vanished; a correction fallback is an actor update whose Eq.-6 weight fell back. "
        "Many fallbacks mean the advice forbids what the actor wants.",
        "",
    ]
    stuck = []
    for study in data["studies"]:
        usable = {k: c for k, c in study["curves"].items() if "goal_reached" in c}
        if not usable:
            continue
        lines += [
            f"**{study['name']}** (profile `{study['profile']}`, family `{study['family']}`, seed {study['seed']})",
            "",
            "| curve | bumps / episode [CI] | bumps / episode, first 10% | bumps / step | "
            "acting fallbacks / episode | episodes with an acting fallback | acting fallbacks in all | "
            "correction fallbacks / episode | correction fallbacks in all |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for label, c in usable.items():
            lines.append(
                f"| {label} | {_fmt_interval(c['bumps_per_episode'])} | {_fmt(c['bumps_per_episode_early'])} | "
                f"{_fmt(c['bumps_per_step'], 3)} | {_fmt(c['fallbacks_per_episode'], 2)} | "
                f"{100 * c['episodes_with_fallback']:.1f}% | {c['fallbacks_total']:,} | "
                f"{_fmt(c['correction_fallbacks_per_episode'], 2)} | {c['correction_fallbacks_total']:,} |"
            )
            if c["goal_reached"] == 0.0:
                stuck.append((study, label, c))
        lines.append("")
    if stuck:
        lines += [
            "Curves whose agents never reached the goal in any episode: "
            + "; ".join(f"{s['name']} ({s['family']}): {label} ({c['fallbacks_per_episode']:.2f} "
                        "acting fallbacks per episode)" for s, label, c in stuck) + ".",
            "",
        ]
        if any(s["family"] == "tabular" for s, _, _ in stuck):
            lines += [
                "SPEC.md section 4 describes a known mechanism for this with tabular advisors at "
                "rho = 1.0: their probabilities are exactly 0 for most actions, so the combined "
                "advice forbids actions that, never tried, keep their initial Q-values and stay "
                "greedy; the actor chases an action it can never execute, and the agent is held "
                "against a wall far from its door. The fallback counts above show how often the "
                "zero fallback fired while it happened.",
                "",
            ]
    return lines


def _other_sections(data: dict, out: Path) -> list[str]:
    claimed = {c["study"] for c in data["claims"]}
    lines: list[str] = []
    for study in data["studies"]:
        if study["name"] in claimed:
            continue
        lines += [f"## Study {study['name']} (profile `{study['profile']}`, family `{study['family']}`, "
                  f"seed {study['seed']})", "", "No claim is checked on this study; its figures:", ""]
        if "growing" in study:
            g = study["growing"]
            lines += [f"Growing pool: k from {g['k'][0]} to {g['k'][-1]}; mean return over all "
                      f"episodes {_fmt(g['auc'][0])} at k = {g['k'][0]}, {_fmt(g['auc'][-1])} at k = {g['k'][-1]}.", ""]
        lines += _embed(study["figures"], out) + [""]
    maps = sorted(p.name for p in out.glob("*advice*map*.png"))
    if maps:
        lines += ["## Advice maps", "", "Entropy of the combined advice per cell (0: one action, "
                  "2 bits: uniform), furniture and walls dark; on Five Rooms the target's doors "
                  "outlined and the advisors' doors as dots.", ""]
        lines += _embed(maps, out) + [""]
    return lines

