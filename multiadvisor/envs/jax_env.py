"""The functional environment protocol that the fused training loop runs (gymnax style)."""

from __future__ import annotations

import dataclasses
from typing import Callable


@dataclasses.dataclass(frozen=True)
class JaxEnv:
    """A functional environment the fused loop (``multiadvisor.learner.train``) can run.

    ``reset(key, params) -> (obs, state)`` and ``step(key, state, action, params) -> (obs,
    state, reward, terminated, truncated)``, both pure and traceable; observations are
    indices in ``range(num_observations)``. A move that leaves the observation unchanged
    (and does not terminate) counts as a bump into a wall. A task family's ``jax_env()``
    returns one (``multiadvisor.families``).
    """

    reset: Callable
    step: Callable
    num_observations: int
    num_actions: int
    max_episode_steps: int
