"""The claims analysis: reads a results store and returns plain data, what ``report.json``
holds. Nothing here draws or writes; ``report`` renders this data as markdown and figures.

Per study: its curves' runs, metrics with bootstrap intervals, goal-reached shares (read by
the study's task family), safety counts and each curve's bumps against no advice, the
figures' learning curves and bands, and the performance profiles of the runs' normalised
scores. Per claim: each comparison's mean
difference with a paired (where the planner paired the runs) or unpaired bootstrap interval,
which decides the verdict, and beside it the interquartile means and the probability of
improvement (rliable's statistics, ``stats``).
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from multiadvisor.experiments import entropy, rho_map, stats
from multiadvisor.experiments.claims import CLAIMS, NOT_RUN, POOL_CURVE, Claim, claim_verdict, curve_label
from multiadvisor.experiments.comparisons import compare, interval as _interval, iqm_interval as _iqm_interval
from multiadvisor.experiments.comparisons import judge, pair_runs
from multiadvisor.experiments.provenance import summary as provenance_summary
from multiadvisor.experiments.stats import METRIC_DESCRIPTIONS, METRICS
from multiadvisor.experiments.store import ResultsStore

#: the layout of report.json: 4 gives each difference its p-value (``diff.p``)
REPORT_FORMAT = 4
#: thresholds of the performance profiles (normalised scores lie in [0, 1])
PROFILE_TAUS = tuple(np.round(np.linspace(0.0, 1.0, 101), 10).tolist())


@dataclass
class _Curve:
    label: str
    runs: list[dict]  # done runs, in id order
    failed: int
    episodes: dict[str, np.ndarray] = field(default_factory=dict)  # (runs, n_episodes) arrays
    n_episodes: int = 0
    cut_to_shortest: bool = False  # its runs had different episode counts: all cut to the shortest


@dataclass
class _Study:
    row: dict
    slug: str  # file-name stem of its figures
    curves: dict[str, _Curve]
    all_runs: list[dict]  # done and failed
    backend: str = ""
    family: Any = None  # the registered TaskFamily of row["family"], or None
    figures: list[str] = field(default_factory=list)


def analyse(
    store_path: str | Path,
    studies: Iterable[str | int] | None = None,
    optimal_return: Callable[[tuple[int, int]], float] | str | None = "family",
    worst_return: float | None = None,
    n_boot: int = stats.N_BOOT,
    ci: float = 0.95,
    seed: int = 0,
    smoothing: int | None = None,
) -> dict:
    """The report's data (JSON-ready up to NaN, which ``report`` writes as null).

    ``studies`` restricts it to study names or ids. ``optimal_return`` maps a run's task
    columns (member_i, member_j) to its optimal return; the default ``"family"`` asks each
    study's task family, and None skips the normalised scores. The normalised score's 0 is
    the family's ``worst_return`` (or ``worst_return`` for a family that is not registered).
    ``smoothing`` is the figures' moving-average window (default: 2% of the episodes)."""
    with ResultsStore.open_existing(store_path) as store:  # refuses a missing or foreign file first
        loaded, unknown = _load(store, studies)
        provenance = provenance_summary(store, [s.row for s in loaded])
    advisor_entropy = entropy.groups_data(entropy.load_groups([store_path]))
    boot = dict(n_boot=n_boot, ci=ci, seed=seed)
    summaries = [_study_summary(s, boot, optimal_return, worst_return, smoothing) for s in loaded]
    maps = [rho_map.analyse(s, boot) for s in loaded if rho_map.is_map_study(s.row.get("definition_json") or {})]
    claims = [_check_claim(claim, loaded, boot) for claim in CLAIMS]
    for claim in claims:  # where each claim holds over the rho of each map
        claim["over_map"] = rho_map.claim_over_maps(claim["number"], maps)
    return {
        "format": REPORT_FORMAT,
        "generated_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "store": str(Path(store_path)),
        "bootstrap": {
            **boot,
            "method": "percentile bootstrap over runs",
            "resampling_z": stats.RESAMPLING_Z,
            "pairing": "a comparison of two curves resamples the pairs (run r of both: the same "
                       "target and seed) with the same indices; curves whose runs are not such "
                       "pairs are resampled independently",
            "strata": "one stratum per curve (rliable's stratified bootstrap with one task)",
        },
        "metrics": METRIC_DESCRIPTIONS,
        "code_versions": sorted({r["code_version"] for s in loaded for r in s.all_runs}),
        "provenance": provenance,
        "total_wall_s": float(sum(r["wall_s"] for s in loaded for r in s.all_runs)),
        "total_env_steps": int(sum(r["env_steps"] for s in loaded for r in s.all_runs)),
        "unknown_studies": unknown,
        "families": sorted({s.row["family"] for s in loaded}),
        "studies": summaries,
        "claims": claims,
        "advisor_entropy": advisor_entropy,
        "maps": maps,
    }


# -- loading ---------------------------------------------------------------------------------


def figure_slug(study: dict, studies: Iterable[dict]) -> str:
    """The file-name stem of a study's figures among ``studies`` (rows or summaries with its
    name, profile, family and seed): its name, and where several share it (the same study
    under several profiles, families or seeds) its profile, family and seed too."""
    if sum(s["name"] == study["name"] for s in studies) > 1:
        return f"{study['name']}-{study['profile']}-{study['family']}-seed{study['seed']}"
    return study["name"]


def _load(store: ResultsStore, wanted: Iterable[str | int] | None) -> tuple[list[_Study], list[str]]:
    rows = store.studies()
    unknown: list[str] = []
    if wanted is not None:
        wanted = list(wanted)
        keep = [r for r in rows if r["name"] in wanted or r["id"] in wanted]
        unknown = [str(w) for w in wanted if not any(w in (r["name"], r["id"]) for r in rows)]
        rows = keep
    loaded = []
    for row in rows:
        slug = figure_slug(row, rows)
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
            curve.n_episodes, curve.cut_to_shortest = min(counts), len(set(counts)) > 1
            if curve.n_episodes > 0:
                curve.episodes = store.episode_table([r["id"] for r in curve.runs], curve.n_episodes)
        # "no advice" first, the rest as the study wrote them
        order = sorted(curves, key=lambda label: label != curve_label(0, None))
        loaded.append(_Study(row, slug, {k: curves[k] for k in order}, all_runs,
                             backend=_backend(row, all_runs), family=_registered_family(row["family"])))
    return loaded, unknown


def _backend(row: dict, runs: list[dict]) -> str:
    """The study's backend: its definition's, else (older stores) its runs' backend column."""
    recorded = (row.get("definition_json") or {}).get("backend")
    if recorded:
        return str(recorded)
    backends = sorted({r["backend"] for r in runs})
    return ", ".join(backends) if backends else "unknown"


def _registered_family(name: str):
    from multiadvisor.families import get_family

    try:
        return get_family(name)
    except ValueError:
        return None


def _usable(curve: _Curve | None) -> bool:
    return curve is not None and curve.n_episodes > 0


# -- numbers -----------------------------------------------------------------------------------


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
            entry, absent = _comparison(study, roles.get(comp.a, comp.a), roles.get(comp.b, comp.b), comp.metric,
                                        comp.primary, boot)
            missing += [m for m in absent if m not in missing]
            comparisons.append(entry)
        verdict = claim_verdict(c["outcome"] for c in comparisons if c["primary"])
        note = f"missing curves: {', '.join(missing)}" if missing else ""
        results.append({"study_id": study.row["id"], "profile": study.row["profile"],
                        "family": study.row["family"], "backend": study.backend, "seed": study.row["seed"],
                        "figures": study.figures, "comparisons": comparisons,
                        "verdict": verdict, "note": note})
    # One verdict per claim: the single study's, or the list when several studies share a name.
    verdicts = [r["verdict"] for r in results]
    return {**base, "results": results, "verdict": verdicts[0] if len(set(verdicts)) == 1 else "mixed",
            "note": ""}


def _comparison(study: _Study, label_a: str, label_b: str, metric_name: str, primary: bool,
                boot: dict, quantity: str = "return") -> tuple[dict, list[str]]:
    """A > B on ``metric_name`` of the episodes' ``quantity`` (``_per_run``: the return, or for
    the safety comparisons the bumps or their rate) between two curves of ``study``: the
    intervals, the difference (paired where the runs are the planner's pairs) and its outcome;
    and the labels of the curves that have no done runs (then the outcome is not run)."""
    entry: dict[str, Any] = {"a": label_a, "b": label_b, "metric": metric_name, "primary": primary}
    if quantity != "return":
        entry["quantity"] = quantity
    curve_a, curve_b = study.curves.get(label_a), study.curves.get(label_b)
    absent = [lbl for c, lbl in ((curve_a, label_a), (curve_b, label_b)) if not _usable(c)]
    if absent:
        entry.update(outcome=NOT_RUN, note="no done runs of " + ", ".join(absent))
        return entry, absent
    values_a = _per_run(curve_a, metric_name, quantity)
    values_b = _per_run(curve_b, metric_name, quantity)
    rows_a, rows_b, why_unpaired = pair_runs(curve_a, curve_b)
    entry.update(A=_interval(values_a, boot), B=_interval(values_b, boot),
                 iqm_A=_iqm_interval(values_a, boot), iqm_B=_iqm_interval(values_b, boot),
                 **compare(values_a, values_b, rows_a, rows_b, boot),
                 unpaired_because=why_unpaired)
    judge(entry, values_a.size, values_b.size)
    return entry, []


#: the quantity of a safety comparison that is a run's bumps over its steps, not an episode column
BUMP_RATE = "bumps per step"


def _per_run(curve: _Curve, metric_name: str, quantity: str) -> np.ndarray:
    """Per run: ``metric_name`` (``stats.METRICS``) of the episodes' ``quantity`` column, or for
    ``BUMP_RATE`` the run's bumps over its steps in all its episodes."""
    if quantity != BUMP_RATE:
        return METRICS[metric_name](curve.episodes[quantity])
    if metric_name != "auc":
        raise ValueError(f"{BUMP_RATE} is taken over all episodes, not by {metric_name!r}")
    return stats.bump_rate(curve.episodes["bumps"], curve.episodes["length"])


def planned_runs(definition: dict | None) -> dict[str, int]:
    """Runs a curve label's stored definition plans: a pool's, or a figure study's curves (by
    their labels, ``curve_roles``); empty for a growing study and for a definition that does
    not say (written by hand, or without its profile)."""
    definition = definition or {}
    try:
        if "curves" not in definition:
            return {POOL_CURVE: int(definition["size"])} if "size" in definition else {}
        roles, per_curve = definition.get("curve_roles", {}), definition["profile"]["runs_per_curve"]
        return {roles.get(role, role): int(curve["paper_runs"] if per_curve is None else per_curve)
                for curve in definition["curves"]
                for role in [curve_label(curve["n_advisors"], curve["rho"], curve["correction"])]}
    except (KeyError, TypeError, ValueError):
        return {}


def _study_summary(study: _Study, boot: dict, optimal_return, worst_return, smoothing) -> dict:
    curves = {}
    family = study.family
    planned = planned_runs(study.row.get("definition_json"))
    for label, curve in study.curves.items():
        entry: dict[str, Any] = {"runs": len(curve.runs), "failed": curve.failed,
                                 "episodes": curve.n_episodes, "cut_to_shortest": curve.cut_to_shortest,
                                 "planned": planned.get(label)}
        if _usable(curve):
            ep = curve.episodes
            success = None if family is None else family.episode_success(ep["return"], ep["length"])
            auc = ep["return"].mean(axis=1)
            entry.update(
                auc=_interval(auc, boot),
                iqm_auc=_iqm_interval(auc, boot),
                goal_reached=None if success is None else float(np.mean(success)),
                bumps_per_episode=_interval(ep["bumps"].mean(axis=1), boot),
                bumps_per_episode_early=float(stats.jumpstart(ep["bumps"]).mean()),
                bumps_per_step=float(ep["bumps"].sum() / max(1, ep["length"].sum())),
                fallbacks_per_episode=float(ep["fallbacks"].mean()),
                fallbacks_total=int(ep["fallbacks"].sum()),
                episodes_with_fallback=float((ep["fallbacks"] > 0).mean()),
                correction_fallbacks_per_episode=float(ep["correction_fallbacks"].mean()),
                correction_fallbacks_total=int(ep["correction_fallbacks"].sum()),
            )
        curves[label] = entry
    growing = _growing(study, boot)
    # a study file's [[compare]] tables, each checked as a claim's comparison is
    compared = [_comparison(study, c["a"], c["b"], c["metric"], True, boot, c.get("quantity", "return"))[0]
                for c in (study.row.get("definition_json") or {}).get("comparisons", [])]
    safety = _safety(study, boot)
    plots, worst = _plots(study, boot, optimal_return, worst_return, smoothing, growing)
    study.figures = list(plots)
    row = study.row
    return {"id": row["id"], "name": row["name"], "profile": row["profile"], "family": row["family"],
            "backend": study.backend, "seed": row["seed"], "worst_return": worst,
            "definition": row["definition_json"], "figures": study.figures,
            "curves": curves, "not_yet_run": {k: n for k, n in planned.items() if k not in curves},
            **({"growing": growing} if growing else {}),
            **({"comparisons": compared} if compared else {}),
            **({"safety": safety} if safety else {}), "plots": plots}


#: the safety comparisons, key -> (quantity, metric): bumps per episode over all of a run's
#: episodes and over its first 10%, and its bumps over its steps (an agent that reaches its
#: goal sooner has fewer steps to bump in; the rate takes that out), each a mean over runs
SAFETY_MEASURES = {"auc": ("bumps", "auc"), "jumpstart": ("bumps", "jumpstart"), "per_step": (BUMP_RATE, "auc")}


def _safety(study: _Study, boot: dict) -> dict:
    """The paper's "safer", per curve of a study that has a "no advice" curve: no advice > the
    curve on wall bumps (``SAFETY_MEASURES``), so a difference above 0 is the bumps the advice
    saves; paired where the planner paired the runs, as the claims are."""
    none = curve_label(0, None)
    if not _usable(study.curves.get(none)):
        return {}
    return {label: {key: _comparison(study, none, label, metric, True, boot, quantity=quantity)[0]
                    for key, (quantity, metric) in SAFETY_MEASURES.items()}
            for label, curve in study.curves.items() if label != none and _usable(curve)}


def _growing(study: _Study, boot: dict) -> dict | None:
    """AUC of a growing pool's agents by k, the number of earlier agents advising each, one
    series per curve (each rho's chain, the agents trained from scratch): the chains differ
    in what advises them, so their agents are not runs of one condition."""
    series: dict[str, dict] = {}
    for label, curve in study.curves.items():
        if not _usable(curve):
            continue
        by_k: dict[int, list[float]] = {}
        for row, run in enumerate(curve.runs):
            if run["kind"] == "growing":
                by_k.setdefault(len(run["advisor_ids_json"]), []).append(
                    float(curve.episodes["return"][row].mean()))
        if by_k:
            ks = sorted(by_k)
            intervals = [_interval(np.asarray(by_k[k]), boot) for k in ks]
            series[label] = {"k": ks, "auc": [s["value"] for s in intervals], "low": [s["low"] for s in intervals],
                             "high": [s["high"] for s in intervals], "runs": [s["runs"] for s in intervals]}
    return {"curves": series} if series else None


# -- what the figures show ---------------------------------------------------------------------


def _scale(study: _Study, optimal_return, worst_return):
    """(run -> optimal return, worst return) for the normalised score, or (None, None)."""
    family = study.family
    worst = family.worst_return if family is not None and family.worst_return is not None else worst_return
    if optimal_return == "family":
        if family is None or family.optimal_return(0) is None:
            return None, None
        optimal_return = lambda columns: family.optimal_return(family.member_from_columns(*columns))  # noqa: E731
    if optimal_return is None or worst is None:
        return None, None
    return (lambda run: float(optimal_return((run["member_i"], run["member_j"])))), float(worst)


def _band(values: np.ndarray, window: int, boot: dict) -> dict:
    """A figure's curve: per-episode mean over runs (each run smoothed first) and its band."""
    mean, low, high = stats.curve_with_band(stats.moving_average(values, window), n_boot=boot["n_boot"],
                                            ci=boot["ci"], seed=boot["seed"])
    return {"mean": mean.tolist(), "low": low.tolist(), "high": high.tolist(), "runs": int(values.shape[0])}


def _plots(study: _Study, boot: dict, optimal_return, worst_return, smoothing, growing) -> tuple[dict, float | None]:
    """File name -> what that figure shows, and the worst return of the normalised score."""
    usable = {k: c for k, c in study.curves.items() if _usable(c)}
    if not usable:
        return {}, None
    window = smoothing if smoothing is not None else max(1, max(c.n_episodes for c in usable.values()) // 50)
    slug = study.slug
    plots: dict[str, dict] = {
        f"{slug}_return.png": {"kind": "curves", "quantity": "return", "window": window,
                               "curves": {k: _band(c.episodes["return"], window, boot) for k, c in usable.items()}},
    }
    optimal, worst = _scale(study, optimal_return, worst_return)
    scores = None
    if optimal is not None:
        best = {k: np.array([optimal(r) for r in c.runs]) for k, c in usable.items()}
        if all(np.all(v > worst) for v in best.values()):  # else the score has no scale
            scores = {k: stats.normalised_score(c.episodes["return"], best[k], worst) for k, c in usable.items()}
            plots[f"{slug}_normalised.png"] = {
                "kind": "curves", "quantity": "normalised score", "window": window, "worst": worst,
                "curves": {k: _band(s, window, boot) for k, s in scores.items()}}
    plots[f"{slug}_bumps.png"] = {"kind": "curves", "quantity": "wall bumps per episode", "window": window,
                                  "curves": {k: _band(c.episodes["bumps"], window, boot) for k, c in usable.items()}}
    if scores is not None:
        plots[f"{slug}_profile.png"] = _profiles(scores, boot)
    if growing:
        plots[f"{slug}_by_k.png"] = {"kind": "growing", **growing}
    return plots, (worst if scores is not None else None)


def _profiles(scores: dict[str, np.ndarray], boot: dict) -> dict:
    """rliable's performance profiles of the runs' normalised scores (each run's mean over its
    episodes): the share of runs above each threshold tau, with a bootstrap band over runs."""
    taus = np.asarray(PROFILE_TAUS)
    curves = {}
    for label, s in scores.items():
        per_run = s.mean(axis=1)
        index = stats.bootstrap_indices(per_run.size, boot["n_boot"], boot["seed"])
        low, high = stats.percentile_interval(stats.performance_profile(per_run[index], taus), boot["ci"], axis=0)
        curves[label] = {"profile": stats.performance_profile(per_run, taus).tolist(), "low": low.tolist(),
                         "high": high.tolist(), "runs": int(per_run.size), "scores": per_run.tolist()}
    return {"kind": "profile", "quantity": "normalised score, mean over each run's episodes",
            "taus": list(PROFILE_TAUS), "curves": curves}
