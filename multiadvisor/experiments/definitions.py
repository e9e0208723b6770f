"""The paper's experiments as data (docs/design.md section 10): curves, run counts, profiles.

A *profile* sets the scale: ``paper`` uses the paper's run counts and a pool of 100,
``quick`` is the README's main job (the whole pipeline in about 2-4 minutes on 2 cores: a
pool of 30, advisor counts capped at it), ``smoke`` is for the tests (a reduced learner, a
pool of 6). Episode counts are not given by the paper; they are chosen from where the
tabular learning curves flatten (the mean return of pool agents from scratch reaches its
plateau by episode 30, docs/experiments.md) and are the same for every curve of a figure.
"""

from __future__ import annotations

import dataclasses

from .claims import curve_label

STUDIES = ("fig3", "fig5", "fig7", "fig9", "growing")
STUDY_CHOICES = STUDIES + ("all",)


@dataclasses.dataclass(frozen=True)
class Curve:
    """One curve of a figure: n_advisors is 0 (no advice), a count, or 'best'."""

    n_advisors: int | str
    rho: float | None
    correction: bool = True
    paper_runs: int = 20

    @property
    def role(self) -> str:
        """The paper's label of this curve: the key the claims refer to."""
        return curve_label(self.n_advisors, self.rho, self.correction)


# Runs per curve as in the paper (the table of docs/design.md section 10).
FIGURES: dict[str, tuple[Curve, ...]] = {
    "fig3": (
        Curve(0, None, paper_runs=100),
        Curve(50, 1.0, paper_runs=25),
        Curve(50, 0.8, paper_runs=25),
        Curve(50, 0.7, paper_runs=25),
    ),
    "fig5": tuple(Curve(n, rho, paper_runs=20) for n in (100, 4, 1) for rho in (1.0, 0.8)),
    "fig7": tuple(Curve(n, rho, paper_runs=20) for n in (100, 4, "best") for rho in (1.0, 0.8)),
    "fig9": tuple(Curve(100, rho, correction, paper_runs=10) for rho in (1.0, 0.8) for correction in (True, False)),
}


@dataclasses.dataclass(frozen=True)
class Profile:
    name: str
    pool_size: int
    pool_episodes: int
    episodes: int
    """Episodes of every advised (and growing-pool) agent."""
    runs_per_curve: int | None
    """None: the paper's run counts; else this many runs for every curve."""
    growing_start: int
    """Growing pool: agents trained from scratch before the first advised one."""
    growing_total: int
    """Growing pool: agents in all, per chain."""
    growing_rhos: tuple[float, ...]
    batch_size: int
    """Agents vmapped in one compiled call."""
    cap_advisors: bool = False
    """Cap advisor counts at the pool size (quick and smoke: their pools are smaller than 100)."""
    config_overrides: tuple[tuple[str, object], ...] = ()
    """BDPIConfig fields changed from their defaults (docs/design.md section 3; smoke only)."""

    def runs(self, curve: Curve) -> int:
        return curve.paper_runs if self.runs_per_curve is None else self.runs_per_curve

    def advisors(self, curve: Curve) -> int | str:
        if curve.n_advisors in (0, "best") or not self.cap_advisors:
            return curve.n_advisors
        return min(int(curve.n_advisors), self.pool_size)


PROFILES: dict[str, Profile] = {
    "paper": Profile("paper", pool_size=100, pool_episodes=60, episodes=60, runs_per_curve=None,
                     growing_start=5, growing_total=30, growing_rhos=(1.0, 0.8), batch_size=64),
    "quick": Profile("quick", pool_size=30, pool_episodes=40, episodes=40, runs_per_curve=3,
                     growing_start=3, growing_total=8, growing_rhos=(1.0, 0.8), batch_size=64, cap_advisors=True),
    "smoke": Profile("smoke", pool_size=6, pool_episodes=4, episodes=4, runs_per_curve=2,
                     growing_start=2, growing_total=4, growing_rhos=(0.8,), batch_size=8, cap_advisors=True,
                     config_overrides=(("num_critics", 2), ("critic_iterations", 2), ("batch_size", 32),
                                       ("buffer_size", 2000))),
}


def get_profile(name: str) -> Profile:
    if name not in PROFILES:
        raise ValueError(f"unknown profile {name!r}; choose one of {', '.join(PROFILES)}")
    return PROFILES[name]


def expand_studies(name: str) -> tuple[str, ...]:
    if name == "all":
        return STUDIES
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}; choose one of {', '.join(STUDY_CHOICES)}")
    return (name,)


def required_pool_size(study: str, profile: Profile) -> int:
    """The most advisors any curve of the study needs from the pool."""
    if study == "growing":
        return 0
    counts = [profile.advisors(c) for c in FIGURES[study]]
    return max([c for c in counts if isinstance(c, int)] + [1])
