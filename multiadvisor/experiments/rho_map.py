"""The rho map's analysis: every (advisors, rho, correction) cell of a map study summarised
as plain data, and the paper's claims evaluated at every rho of the map.

A *map study* is a figure whose advised curves form a grid of advisor counts x rho values,
with and without the correction, beside one curve without advice (the built-in ``rho-map``,
or any study file of that shape). It works on the studies ``analysis`` loaded from the store
and returns plain data (``report.json``'s ``maps``); the figures and the markdown are drawn
from it by ``rho_map_render``. Comparisons are paired as the claims' are (``comparisons``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from .claims import CONTRADICTED, HOLDS, NOT_RUN, claim_verdict, curve_label
from .comparisons import compare, interval, judge, pair_runs
from .stats import METRICS

#: cell metrics: the report's learning-curve metrics and the share of runs that never reach the goal
CELL_METRICS = ("jumpstart", "auc", "long_run", "never_reached")
NO_ADVICE = curve_label(0, None)


@dataclass(frozen=True)
class MapClaim:
    """A claim of the paper as a comparison at every rho of the map: curve a(rho) > b(rho)."""

    number: int
    text: str
    metric: str
    pairs: tuple[tuple[Callable[[float], str], Callable[[float], str]], ...]
    skip_rho: tuple[float, ...] = ()


def _advised(n, correction=True):
    return lambda rho: curve_label(n, rho, correction)


MAP_CLAIMS: tuple[MapClaim, ...] = (
    MapClaim(1, "50 advisors beat no advice early in learning", "jumpstart",
             ((_advised(50), lambda rho: NO_ADVICE),)),
    MapClaim(2, "rho = 0.7 ends higher than this rho in the long run (50 advisors)", "long_run",
             ((lambda rho: curve_label(50, 0.7), _advised(50)),), skip_rho=(0.7,)),
    MapClaim(3, "more advisors is better: 100 > 4 > 1 in sample efficiency", "auc",
             ((_advised(100), _advised(4)), (_advised(4), _advised(1)))),
    MapClaim(4, "four random advisors beat the single best advisor in the long run", "long_run",
             ((_advised(4), _advised("best")),)),
    MapClaim(5, "learning with the correction beats learning without it (100 advisors)", "auc",
             ((_advised(100), _advised(100, False)),)),
)


def is_map_study(definition: dict) -> bool:
    """True for a figure whose advised curves cover several rho values and advisor counts."""
    curves = definition.get("curves") or []
    advised = [c for c in curves if c.get("n_advisors") not in (0, None)]
    return len({c["rho"] for c in advised}) > 2 and len({c["n_advisors"] for c in advised}) > 1


def analyse(study, boot: dict) -> dict:
    """The map of one loaded study (``analysis``'s: its curves' runs and episode tables, its
    family): its rho values, advisor counts, every cell's metrics with intervals, and the
    claims at every rho. ``boot`` holds n_boot, ci and seed."""
    definition = study.row.get("definition_json") or {}
    roles = definition.get("curve_roles", {})
    success = getattr(study.family, "episode_success", None)
    curves = {}
    for c in definition.get("curves", []):
        role = curve_label(c["n_advisors"], c["rho"], c["correction"])
        curve = study.curves.get(roles.get(role, role))
        if curve is not None and curve.n_episodes > 0:
            curves[role] = curve
    advised = [c for c in definition.get("curves", []) if c["n_advisors"] != 0]
    rhos = sorted({float(c["rho"]) for c in advised}, reverse=True)
    counts = sorted({c["n_advisors"] for c in advised}, key=lambda n: (isinstance(n, str), n))
    claims = [(claim, _map_claim(claim, rhos, curves, boot)) for claim in MAP_CLAIMS]
    cells = []
    run_with: dict[str, int] = {}  # a count capped at the pool: the advisors its runs had
    for c in advised:
        role = curve_label(c["n_advisors"], c["rho"], c["correction"])
        if role in curves:
            if isinstance(c["n_advisors"], int) and curves[role].runs:
                run_with.setdefault(str(c["n_advisors"]), len(curves[role].runs[0]["advisor_ids_json"]))
            cells.append({"advisors": c["n_advisors"], "rho": float(c["rho"]), "correction": bool(c["correction"]),
                          "label": role, "curve": roles.get(role, role), **_cell(curves[role], success, boot)})
    return {
        "study": study.row["name"], "study_id": study.row["id"], "rhos": rhos, "advisors": counts, "ci": boot["ci"],
        "n_boot": boot["n_boot"],
        "advisors_run": {n: m for n, m in run_with.items() if m != int(n)},
        "figures": [f"{study.slug}_map_heatmaps.png", f"{study.slug}_map_auc.png"],
        "no_advice": _cell(curves[NO_ADVICE], success, boot) if NO_ADVICE in curves else None,
        "cells": cells,
        "claims": [data for _, data in claims if not _none_run(data)],
        # a claim none of whose comparisons the map runs: which of its curves the map lacks
        "not_in_map": {str(claim.number): _lacking(claim, rhos, curves) for claim, data in claims if _none_run(data)},
        "against_none": _map_claim(_against_none(counts), rhos, curves, boot) if NO_ADVICE in curves else None,
    }


def _none_run(claim: dict) -> bool:
    return all(c["outcome"] == NOT_RUN for entry in claim["per_rho"] for c in entry["comparisons"])


def _lacking(claim: MapClaim, rhos: list[float], curves: dict) -> str:
    """Why a claim is not evaluated over a map: the curves it compares that the map does not
    run, named without their rho ("the map has no 'best advisor' curve")."""
    missing: list[str] = []
    for rho in (r for r in rhos if r not in claim.skip_rho):
        for make_a, make_b in claim.pairs:
            for make in (make_a, make_b):
                label = make(rho)
                # a curve at this rho named without it; one at a fixed rho (claim 2's 0.7) with it
                name = label if all(make(r) == label for r in rhos) else re.sub(r", rho=[^,]*", "", label)
                if label not in curves and name not in missing:
                    missing.append(name)
    if not missing:  # every rho of the map is one the claim skips
        return "the map has no rho it compares at"
    return "the map has no " + " or ".join(f"'{name}'" for name in missing) + " curve"


def _against_none(counts: list) -> MapClaim:
    """Every advised cell against no advice in sample efficiency: whether the advice helps at
    all, the question a transfer method answers first (not one of the paper's five claims)."""
    pairs = tuple((_advised(n, correction), lambda rho: NO_ADVICE) for correction in (True, False) for n in counts)
    return MapClaim(0, "advice beats no advice in sample efficiency", "auc", pairs)


def _cell(curve, success, boot: dict) -> dict:
    returns = curve.episodes["return"]
    out: dict[str, Any] = {"runs": int(returns.shape[0])}
    for name in ("jumpstart", "auc", "long_run"):
        out[name] = interval(METRICS[name](returns), boot)
    reached = None if success is None else success(returns, curve.episodes["length"])
    out["never_reached"] = None if reached is None else interval((~np.asarray(reached).any(axis=1)).astype(float), boot)
    return out


def _map_claim(claim: MapClaim, rhos: list[float], curves: dict, boot: dict) -> dict:
    per_rho = []
    for rho in rhos:
        if rho in claim.skip_rho:
            continue
        comparisons = []
        for make_a, make_b in claim.pairs:
            a, b = make_a(rho), make_b(rho)
            entry: dict[str, Any] = {"a": a, "b": b}
            if a not in curves or b not in curves:
                entry["outcome"] = NOT_RUN
            else:
                va = METRICS[claim.metric](curves[a].episodes["return"])
                vb = METRICS[claim.metric](curves[b].episodes["return"])
                rows_a, rows_b, why = pair_runs(curves[a], curves[b])
                entry.update(compare(va, vb, rows_a, rows_b, boot), unpaired_because=why)
                judge(entry, va.size, vb.size)
            comparisons.append(entry)
        per_rho.append({"rho": rho, "outcome": claim_verdict(c["outcome"] for c in comparisons),
                        "comparisons": comparisons})
    return {"number": claim.number, "text": claim.text, "metric": claim.metric, "per_rho": per_rho,
            "holds_for": [p["rho"] for p in per_rho if p["outcome"] == HOLDS],
            "contradicted_for": [p["rho"] for p in per_rho if p["outcome"] == CONTRADICTED]}


def claim_over_maps(number: int, maps: list[dict]) -> list[dict]:
    """Where claim ``number`` holds over each map: the rho values, or why it is not evaluated."""
    out = []
    for data in maps:
        if str(number) in data["not_in_map"]:  # keyed by the claim's number as text, as in report.json
            out.append({"study": data["study"], "note": data["not_in_map"][str(number)]})
            continue
        for claim in data["claims"]:
            if claim["number"] == number:
                out.append({"study": data["study"], "text": claim["text"], "holds_for": claim["holds_for"],
                            "contradicted_for": claim["contradicted_for"],
                            "not_shown_for": [p["rho"] for p in claim["per_rho"] if p["outcome"] not in
                                              (HOLDS, CONTRADICTED, NOT_RUN)],
                            "not_run_for": [p["rho"] for p in claim["per_rho"] if p["outcome"] == NOT_RUN]})
    return out


def advisors_label(data: dict, n, noun: bool = False) -> str:
    """A row of the map: its advisor count (``noun``: "100 advisors"), and the count its runs had
    where the profile capped it at the pool ("100 (30 run)")."""
    head = f"{n} advisor{'s' if n not in (1, 'best') else ''}" if noun else f"{n}"
    used = data.get("advisors_run", {}).get(str(n))
    return head if used is None else f"{head} ({used} run)"


def cell(data: dict, advisors, rho: float, correction: bool) -> dict | None:
    """The cell of ``data`` at (advisors, rho, correction), or None."""
    for c in data["cells"]:
        if c["advisors"] == advisors and c["rho"] == rho and c["correction"] == correction:
            return c
    return None
