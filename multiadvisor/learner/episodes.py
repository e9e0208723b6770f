"""The episode schema: what training records of each episode, and how a step is counted.

``EpisodeLog`` is the one definition of an episode's fields (the fused loop fills it);
``ROW_NAMES`` gives each field its name in an episode row, the name under which ``learn``
returns it, the results store keeps it and the CSV files write it. ``step_counts`` is the
one rule for a step's bumps and fallbacks, in the fused loop and in ``learn``.

Importing this module does not start JAX (the results store reads the schema from here).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np


class EpisodeLog(NamedTuple):
    """Per-episode records, one entry per episode (arrays of length num_episodes)."""

    returns: Any  # float32: undiscounted return
    lengths: Any  # int32: steps in the episode
    env_steps: Any  # int32: environment steps of the run at the episode's end
    bumps: Any  # int32: moves that hit a wall or the grid's edge (``step_counts``)
    fallbacks: Any  # int32: steps acted on the advice alone (Eq. 4 product was 0)
    correction_fallbacks: Any  # int32: actor rows where Eq. 6 fell back to Gamma(Q)


#: each EpisodeLog field's name in an episode row (``learn``'s log, the store, the CSV files)
ROW_NAMES = {
    "returns": "return",
    "lengths": "length",
    "env_steps": "env_steps",
    "bumps": "bumps",
    "fallbacks": "fallbacks",
    "correction_fallbacks": "correction_fallbacks",
}
assert tuple(ROW_NAMES) == EpisodeLog._fields, "one row name per EpisodeLog field, in order"

#: the row names, in EpisodeLog's order
EPISODE_FIELDS = tuple(ROW_NAMES.values())
#: each row field's dtype: the return is a float, the counts are integers
DTYPES = {name: np.float32 if name == "return" else np.int32 for name in EPISODE_FIELDS}
#: the per-episode CSV's header (``multiadvisor train --log``, the horizon's partial logs)
CSV_COLUMNS = ("episode", *EPISODE_FIELDS)


def empty_log(num_episodes: int, xp: Any = np) -> EpisodeLog:
    """An EpisodeLog of zeros, as arrays of ``xp`` (NumPy, or ``jax.numpy`` in the fused loop)."""
    return EpisodeLog(*(xp.zeros(num_episodes, DTYPES[name]) for name in EPISODE_FIELDS))


def as_rows(log: EpisodeLog, episodes: int | None = None) -> dict[str, np.ndarray]:
    """An EpisodeLog as episode rows: row name -> NumPy array (the first ``episodes`` entries)."""
    return {ROW_NAMES[field]: np.asarray(value)[:episodes] for field, value in zip(EpisodeLog._fields, log)}


def empty_rows(num_episodes: int = 0) -> dict[str, np.ndarray]:
    """Episode rows of zeros (a failed run records none)."""
    return as_rows(empty_log(num_episodes))


def csv_row(episode: int, rows: dict[str, np.ndarray], k: int) -> list:
    """Line ``k`` of the per-episode CSV: its episode number, the return as ``%g``, the counts as integers."""
    return [episode, *(f"{float(rows[n][k]):g}" if DTYPES[n] is np.float32 else int(rows[n][k]) for n in EPISODE_FIELDS)]


class StepCounts(NamedTuple):
    bumps: Any  # int32: 1 where the move left the observation unchanged and did not terminate
    fallbacks: Any  # int32: 1 where Eq. 4's product was 0 and the agent acted on the advice alone


def step_counts(obs: Any, next_obs: Any, terminated: Any, fell_back: Any, xp: Any = None) -> StepCounts:
    """A step's bump (the observation did not change and the episode did not terminate: a
    wall or the grid's edge) and fallback (``equations.shape_policy_safe``'s flag), as int32.
    Traceable with ``xp`` = ``jax.numpy`` (the default); NumPy for a step on the host (no JAX
    call). ``obs`` is an index or a vector."""
    if xp is None:
        import jax.numpy as xp

    bump = xp.all(xp.asarray(next_obs) == xp.asarray(obs)) & ~xp.asarray(terminated)
    return StepCounts(bump.astype(xp.int32), xp.asarray(fell_back).astype(xp.int32))
