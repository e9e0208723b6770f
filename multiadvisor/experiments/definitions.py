"""The built-in studies as data (docs/design.md section 10): the figures' curves with their
run counts (study files in ``studies/``), and the profiles that scale them.

A *profile* sets the scale: ``paper`` uses the paper's run counts and a pool of 100,
``quick`` is the README's main job (the whole pipeline in about 2-4 minutes on 2 cores: a
pool of 30, advisor counts capped at it), ``smoke`` is for the tests (a reduced learner, a
pool of 6). Episode counts are not given by the paper; they are chosen from where the
tabular learning curves flatten (the mean return of pool agents from scratch reaches its
plateau by episode 30, docs/experiments.md) and are the same for every curve of a figure.
"""

from __future__ import annotations

from .study_file import Curve, Profile, builtin_curves

#: the paper's studies, which 'all' runs
STUDIES = ("fig3", "fig5", "fig7", "fig9", "growing")
#: every built-in figure: the paper's and the rho map
FIGURE_STUDIES = ("fig3", "fig5", "fig7", "fig9", "rho-map")
STUDY_CHOICES = STUDIES + ("rho-map", "all")


# The paper's figures, read from the study files shipped in ``studies/`` (their run counts
# are the paper's, docs/design.md section 10); the rho map goes beyond the paper.
FIGURES: dict[str, tuple[Curve, ...]] = {name: builtin_curves(name) for name in FIGURE_STUDIES}
#: every built-in study: a figure's curves, or None for the growing pool
BUILTIN_STUDIES: dict[str, tuple[Curve, ...] | None] = {**FIGURES, "growing": None}


PROFILES: dict[str, Profile] = {
    "paper": Profile("paper", pool_size=100, pool_episodes=60, episodes=60, runs_per_curve=None,
                     growing_start=5, growing_total=30, growing_rhos=(1.0, 0.8), parallel_agents=64),
    "quick": Profile("quick", pool_size=30, pool_episodes=40, episodes=40, runs_per_curve=3,
                     growing_start=3, growing_total=8, growing_rhos=(1.0, 0.8), parallel_agents=64, cap_advisors=True),
    "smoke": Profile("smoke", pool_size=6, pool_episodes=4, episodes=4, runs_per_curve=2,
                     growing_start=2, growing_total=4, growing_rhos=(0.8,), parallel_agents=8, cap_advisors=True,
                     config_overrides=(("num_critics", 2), ("critic_iterations", 2), ("batch_size", 32),
                                       ("buffer_size", 2000))),
    # Neural advisors on 2 cores (docs/results/neural/): the reduced network that learns Five
    # Rooms in the suite (docs/learner.md), a pool of 30 trained for 100 episodes.
    "neural": Profile("neural", pool_size=30, pool_episodes=100, episodes=60, runs_per_curve=10,
                      growing_start=3, growing_total=8, growing_rhos=(1.0, 0.8), parallel_agents=64, cap_advisors=True,
                      config_overrides=(("num_critics", 2), ("critic_iterations", 1), ("gradient_steps", 2),
                                        ("hidden_units", 64), ("batch_size", 64), ("buffer_size", 5000),
                                        ("adam_lr", 1e-3), ("actor_lr", 0.02), ("discount", 0.98))),
}
#: the backend a profile is made for (the others run on either)
PROFILE_BACKENDS = {"neural": "neural"}


def profile_backend(profile: str, backend: str | None) -> str:
    """The backend a profile's runs use: ``backend``, else the one the profile is made for,
    else tabular; a ValueError where ``backend`` is not the one the profile is made for."""
    made_for = PROFILE_BACKENDS.get(profile)
    if made_for is not None and backend not in (None, made_for):
        raise ValueError(f"the {profile} profile is made for the {made_for} backend, not {backend}")
    return backend or made_for or "tabular"


def get_profile(name: str) -> Profile:
    if name not in PROFILES:
        raise ValueError(f"unknown profile {name!r}; choose one of {', '.join(PROFILES)}")
    return PROFILES[name]


def expand_studies(name: str, studies: dict | None = None) -> tuple[str, ...]:
    """The studies ``name`` stands for among ``studies`` (default: the built-in ones, where
    'all' means the paper's)."""
    studies = BUILTIN_STUDIES if studies is None else studies
    if name == "all" and studies is BUILTIN_STUDIES:
        return STUDIES
    if name not in studies:
        raise ValueError(f"unknown study {name!r}; choose one of {', '.join(studies)}"
                         + (", all" if studies is BUILTIN_STUDIES else ""))
    return (name,)


def required_pool_size(curves: tuple[Curve, ...] | None, profile: Profile) -> int:
    """The most advisors any of the curves needs from the pool (0 for the growing pool)."""
    if curves is None:
        return 0
    counts = [profile.advisors(c) for c in curves]
    return max([c for c in counts if isinstance(c, int)] + [1])
