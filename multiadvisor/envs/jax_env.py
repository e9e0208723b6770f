"""The functional environment protocol that the fused training loop runs (gymnax style)."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp


@dataclasses.dataclass(frozen=True)
class JaxEnv:
    """A functional environment the fused loop (``multiadvisor.learner.train``) can run.

    ``reset(key, params) -> (obs, state)`` and ``step(key, state, action, params) -> (obs,
    state, reward, terminated, truncated)``, both pure and traceable; observations are
    indices in ``range(num_observations)``. A move that leaves the observation unchanged
    (and does not terminate) counts as a bump into a wall. A task family's ``jax_env()``
    returns one (``multiadvisor.families``).

    ``params_like`` (optional): one member's ``params`` as a pytree of
    ``jax.ShapeDtypeStruct``, against which ``check_params`` holds the parameters a trainer is
    given: another environment's parameters would otherwise run, their indices clamped.
    """

    reset: Callable
    step: Callable
    num_observations: int
    num_actions: int
    max_episode_steps: int
    params_like: Any = None

    def check_params(self, params) -> None:
        """ValueError unless ``params`` (one member's) have the structure, shapes and dtypes of
        ``params_like``; nothing is checked without it."""
        if self.params_like is not None and _layout(params) != _layout(self.params_like):
            raise ValueError(f"env_params are not this environment's: {_show(params)}; it takes "
                             f"{_show(self.params_like)} (one member's parameters)")


def _layout(tree) -> tuple:
    """Structure, shapes and kinds of number (integer or float: int64 where JAX_ENABLE_X64 keeps it
    is the same parameter as int32)."""
    leaves, structure = jax.tree_util.tree_flatten(tree)
    return structure, [(tuple(jnp.shape(x)), jnp.result_type(x).kind) for x in leaves]


def _show(tree) -> str:
    """A pytree's type and its leaves' dtypes and shapes: ``EnvParams(.doors int32[2], ...)``."""
    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    fields = ", ".join(f"{jax.tree_util.keystr(path)} {jnp.result_type(x)}{list(jnp.shape(x))}"
                       for path, x in leaves)
    return f"{type(tree).__name__}({fields})"
