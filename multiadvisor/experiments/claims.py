"""The paper's five claims as data, the curve labels they refer to, and the rule that turns
bootstrap intervals into a verdict.

Curve labels are the join key between a study's runs (``runs.curve`` in the results store)
and the claims, so every label is made by ``curve_label`` and nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

from multiadvisor.learner.config import check_rho

#: verdicts, for a comparison and for a claim
HOLDS, CONTRADICTED, NOT_SHOWN, NOT_RUN = "holds", "contradicted", "not shown", "not run"


POOL_CURVE = "pool (no advice)"  # the label of the advisors' pool's runs


def curve_label(n_advisors: int | str, rho: float | None, correction: bool = True) -> str:
    """The label of a curve: "no advice", "1 advisor, rho=0.8", "50 advisors, rho=1.0",
    "best advisor, rho=1.0", "100 advisors, rho=1.0, no correction".

    ``n_advisors`` is 0 (no advice; then rho must be None), a positive int, or 'best' (the
    pool member nearest the target's doors). rho is printed with ``repr`` so that
    distinct values never share a label (0.75 stays 0.75)."""
    if n_advisors == 0 and not isinstance(n_advisors, bool):
        if rho is not None:
            raise ValueError(f"no advice has no rho, got rho={rho}")
        return "no advice"
    if n_advisors == "best":
        head = "best advisor"
    elif isinstance(n_advisors, int) and not isinstance(n_advisors, bool) and n_advisors > 0:
        head = f"{n_advisors} advisor" + ("s" if n_advisors > 1 else "")
    else:
        raise ValueError(f"n_advisors must be 0, a positive int or 'best', got {n_advisors!r}")
    if rho is None:
        raise ValueError(f"{head}: advice needs a rho in [0, 1]")
    rho = check_rho(rho)
    return f"{head}, rho={rho!r}" + ("" if correction else ", no correction")


@dataclass(frozen=True)
class Comparison:
    """Expected: curve ``a`` > curve ``b`` on ``metric`` (a key of ``stats.METRICS``) of the
    episodes' ``quantity``: their return (the claims'), "bumps" or "bumps per step" (a study
    file's [[compare]] table on wall bumps: a > b where a bumps more). A secondary comparison is
    reported beside the claim but does not decide its verdict."""

    a: str
    b: str
    metric: str
    primary: bool = True
    quantity: str = "return"


@dataclass(frozen=True)
class Claim:
    number: int
    text: str
    study: str
    comparisons: tuple[Comparison, ...]

    @property
    def metric(self) -> str:
        """The metric(s) the claim's primary comparisons use, e.g. 'long_run, jumpstart'."""
        names = dict.fromkeys(c.metric for c in self.comparisons if c.primary)
        return ", ".join(names)


_NO_ADVICE = curve_label(0, None)

CLAIMS: tuple[Claim, ...] = (
    Claim(
        1,
        "Advice from 50 advisors beats no advice early in learning (rho = 1.0 the most).",
        "fig3",
        (
            Comparison(curve_label(50, 1.0), _NO_ADVICE, "jumpstart"),
            Comparison(curve_label(50, 0.8), _NO_ADVICE, "jumpstart", primary=False),
            Comparison(curve_label(50, 0.7), _NO_ADVICE, "jumpstart", primary=False),
            # "rho = 1.0 the most"
            Comparison(curve_label(50, 1.0), curve_label(50, 0.8), "jumpstart", primary=False),
            Comparison(curve_label(50, 1.0), curve_label(50, 0.7), "jumpstart", primary=False),
        ),
    ),
    Claim(
        2,
        "rho = 0.7 ends higher than rho = 1.0 in the long run; rho = 1.0 starts higher.",
        "fig3",
        (
            Comparison(curve_label(50, 0.7), curve_label(50, 1.0), "long_run"),
            Comparison(curve_label(50, 1.0), curve_label(50, 0.7), "jumpstart"),
        ),
    ),
    Claim(
        3,
        "With rho = 1.0, more advisors is better: 100 > 4 > 1 in sample efficiency.",
        "fig5",
        (
            Comparison(curve_label(100, 1.0), curve_label(4, 1.0), "auc"),
            Comparison(curve_label(4, 1.0), curve_label(1, 1.0), "auc"),
        ),
    ),
    Claim(
        4,
        "Four random advisors beat the single best advisor in the long run, for rho = 0.8 and 1.0.",
        "fig7",
        (
            Comparison(curve_label(4, 0.8), curve_label("best", 0.8), "long_run"),
            Comparison(curve_label(4, 1.0), curve_label("best", 1.0), "long_run"),
        ),
    ),
    Claim(
        5,
        "With rho = 1.0, learning with the correction beats learning without it.",
        "fig9",
        (Comparison(curve_label(100, 1.0), curve_label(100, 1.0, correction=False), "auc"),),
    ),
)


def comparison_outcome(diff: dict) -> str:
    """A difference (A - B), ``compare``'s ``diff``: its interval entirely above 0 holds, entirely
    below 0 contradicts, each only when the bound clears 0 by its resampling error too
    (``low_limit`` > 0, ``high_limit`` < 0): then, with the confidence of 3 standard errors,
    infinitely many resamples would put the bound on the same side of 0. A bound near the
    limit can still move between holds and not shown with the seed, never to contradicted."""
    if diff["low"] > 0 and diff["low_limit"] > 0:
        return HOLDS
    if diff["high"] < 0 and diff["high_limit"] < 0:
        return CONTRADICTED
    return NOT_SHOWN


def within_resampling_error(diff: dict) -> bool:
    """Whether an interval excludes 0 but its bound does not clear 0 by its resampling error
    (``comparison_outcome`` then says not shown)."""
    return (diff["low"] > 0 >= diff["low_limit"]) or (diff["high"] < 0 <= diff["high_limit"])


def claim_verdict(outcomes: Iterable[str]) -> str:
    """The verdict of a claim from the outcomes of its primary comparisons: contradicted if any
    is, else not run if any lacks data, else holds if all hold, else not shown."""
    outcomes = list(outcomes)
    if CONTRADICTED in outcomes:
        return CONTRADICTED
    if not outcomes or NOT_RUN in outcomes:
        return NOT_RUN
    if all(o == HOLDS for o in outcomes):
        return HOLDS
    return NOT_SHOWN
