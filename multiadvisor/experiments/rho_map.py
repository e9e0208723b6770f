"""The rho map's analysis: every (advisors, rho, correction) cell of a map study summarised
as plain data, and the paper's claims evaluated at every rho of the map.

A *map study* is a figure whose advised curves form a grid of advisor counts x rho values,
with and without the correction, beside one curve without advice (the built-in ``rho-map``,
or any study file of that shape). Everything here reads the store and returns numbers; the
figures and the markdown are drawn from those numbers by ``rho_map_render``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from .claims import CONTRADICTED, HOLDS, NOT_RUN, NOT_SHOWN, claim_verdict, comparison_outcome, curve_label
from .stats import METRICS, bootstrap_ci, bootstrap_difference

#: cell metrics: the report's learning-curve metrics and the share of runs that never reach the goal
CELL_METRICS = ("jumpstart", "auc", "long_run", "never_reached")
NO_ADVICE = curve_label(0, None)
MIN_RUNS = 2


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
    MapClaim(5, "learning with the correction beats learning without it (100 advisors)", "auc",
             ((_advised(100), _advised(100, False)),)),
)
#: the paper's claim 4 compares with the single best advisor, which the map does not run
NOT_IN_MAP = {4: "the map has no 'best advisor' curve"}


def is_map_study(definition: dict) -> bool:
    """True for a figure whose advised curves cover several rho values and advisor counts."""
    curves = definition.get("curves") or []
    advised = [c for c in curves if c.get("n_advisors") not in (0, None)]
    return len({c["rho"] for c in advised}) > 2 and len({c["n_advisors"] for c in advised}) > 1


def analyse(store, study: dict, success: Callable[[np.ndarray, np.ndarray], np.ndarray], boot: dict) -> dict:
    """The map of one stored study: its rho values, advisor counts, every cell's metrics with
    intervals, and the map's claims. ``success(returns, lengths)`` says which episodes reached
    the goal (the family's rule); ``boot`` holds n_boot, ci and seed."""
    definition = study.get("definition_json") or {}
    roles = definition.get("curve_roles", {})
    runs = store.runs(study_id=study["id"])
    by_label: dict[str, list[dict]] = {}
    for run in runs:
        by_label.setdefault(run["curve"], []).append(run)

    def curve_runs(role: str) -> dict | None:
        rows = by_label.get(roles.get(role, role), [])
        if not rows:
            return None
        n = min(int(r["episodes"]) for r in rows)
        table = store.episode_table([r["id"] for r in rows], n)
        reached = success(table["return"], table["length"])
        return {"returns": table["return"], "never": ~reached.any(axis=1),
                "keys": [r["run_key"] for r in rows]}

    curves = {}
    for c in definition.get("curves", []):
        role = curve_label(c["n_advisors"], c["rho"], c["correction"])
        data = curve_runs(role)
        if data is not None:
            curves[role] = data
    advised = [c for c in definition.get("curves", []) if c["n_advisors"] != 0]
    rhos = sorted({float(c["rho"]) for c in advised}, reverse=True)
    counts = sorted({c["n_advisors"] for c in advised}, key=lambda n: (isinstance(n, str), n))
    cells = []
    for c in advised:
        role = curve_label(c["n_advisors"], c["rho"], c["correction"])
        if role in curves:
            cells.append({"advisors": c["n_advisors"], "rho": float(c["rho"]), "correction": bool(c["correction"]),
                          "label": role, **_cell(curves[role], boot)})
    data: dict[str, Any] = {
        "study": study["name"], "study_id": study["id"], "rhos": rhos, "advisors": counts,
        "no_advice": _cell(curves[NO_ADVICE], boot) if NO_ADVICE in curves else None,
        "cells": cells,
        "claims": [_map_claim(claim, rhos, curves, boot) for claim in MAP_CLAIMS],
        "not_in_map": NOT_IN_MAP,
    }
    return data


def _interval(values: np.ndarray, boot: dict) -> dict:
    point, low, high = bootstrap_ci(values, **boot)
    return {"value": point, "low": low, "high": high}


def _cell(curve: dict, boot: dict) -> dict:
    out = {"runs": int(curve["returns"].shape[0])}
    for name in ("jumpstart", "auc", "long_run"):
        out[name] = _interval(METRICS[name](curve["returns"]), boot)
    out["never_reached"] = _interval(curve["never"].astype(np.float64), boot)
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
                va = METRICS[claim.metric](curves[a]["returns"])
                vb = METRICS[claim.metric](curves[b]["returns"])
                diff, low, high = bootstrap_difference(va, vb, **boot)
                entry["diff"] = {"value": diff, "low": low, "high": high}
                entry["outcome"] = NOT_SHOWN if min(va.size, vb.size) < MIN_RUNS else comparison_outcome(low, high)
            comparisons.append(entry)
        outcome = claim_verdict(c["outcome"] for c in comparisons)
        per_rho.append({"rho": rho, "outcome": outcome, "comparisons": comparisons})
    return {"number": claim.number, "text": claim.text, "metric": claim.metric, "per_rho": per_rho,
            "holds_for": [p["rho"] for p in per_rho if p["outcome"] == HOLDS],
            "contradicted_for": [p["rho"] for p in per_rho if p["outcome"] == CONTRADICTED]}


def cell(data: dict, advisors, rho: float, correction: bool) -> dict | None:
    """The cell of ``data`` at (advisors, rho, correction), or None."""
    for c in data["cells"]:
        if c["advisors"] == advisors and c["rho"] == rho and c["correction"] == correction:
            return c
    return None
