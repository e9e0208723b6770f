"""Five Rooms with moving doors (docs/design.md section 2, paper section 5.1): the pure-JAX core.

The layout of a configuration (i, j) is one NumPy transition table, built in one place
(``transition_table``); the JAX ``params`` and the Gymnasium class both carry that table, so
they cannot disagree. ``step`` is then a single gather. The dynamics are gymnax-style pure
functions ``reset(key, params)`` and ``step(key, state, action, params)`` over an explicit
state pytree, with the configuration in ``params`` so all 676 can be vmapped in one batch.
The grid mechanics (the table of a wall mask, the step) are ``grid``'s, shared with Offices.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from multiadvisor.envs import grid
# The four moves, the action check and the state pytree are the grid's, shared with Offices.
from multiadvisor.envs.grid import (  # noqa: F401 (re-exported)
    ACTION_DELTAS,
    ACTION_NAMES,
    DOWN,
    LEFT,
    N_ACTIONS,
    RIGHT,
    UP,
    EnvState,
    validate_action,
)
from multiadvisor.envs.grid import as_int as _as_int
from multiadvisor.envs.grid import read_only as _read_only

N_ROWS = 29
N_COLS = 28
N_CELLS = N_ROWS * N_COLS  # 812
MAX_STEPS = 500

# The two horizontal walls and the two vertical walls of the middle band.
WALL_ROWS = (9, 19)
WALL_COLUMNS = (9, 18)
FIXED_DOOR_ROW = 14  # the door of both vertical walls
DOOR_COLUMNS: tuple[int, ...] = tuple(x for x in range(N_COLS) if x not in WALL_COLUMNS)
N_DOOR_POSITIONS = len(DOOR_COLUMNS)  # 26
N_CONFIGURATIONS = N_DOOR_POSITIONS**2  # 676
ORIGINAL_DOORS = (12, 12)  # both moving doors at x = 13

START = (0, 0)  # (y, x)
GOAL = (28, 27)
START_CELL = START[0] * N_COLS + START[1]
GOAL_CELL = GOAL[0] * N_COLS + GOAL[1]

GOAL_REWARD = 100.0
STEP_REWARD = -1.0

assert N_DOOR_POSITIONS == 26 and N_CONFIGURATIONS == 676 and N_CELLS == 812


class EnvParams(NamedTuple):
    """One door configuration; a pytree, so a stack of them vmaps over configurations."""

    doors: jax.Array  # int32 (2,): (i, j), indices into DOOR_COLUMNS
    transitions: jax.Array  # int32 (812, 4): next cell for (cell, action); walls map to themselves


# ---------------------------------------------------------------------------------------------
# Validation (the thin shell's checks; the jitted functions below do none)


def validate_doors(doors: Any) -> tuple[int, int]:
    """``doors`` as a pair (i, j) of Python ints in 0..25, or a ValueError that says why."""
    valid = f"0..{N_DOOR_POSITIONS - 1}"
    what = f"doors must be a pair (i, j) of integers, each in {valid} (the door's index among the 26 columns)"
    try:
        values = list(doors)
    except TypeError:
        raise ValueError(f"{what}; got {doors!r}") from None
    if isinstance(doors, (str, bytes)) or len(values) != 2:
        raise ValueError(f"{what}; got {doors!r}")
    pair = tuple(_as_int(v, "doors", valid) for v in values)
    if not all(0 <= v < N_DOOR_POSITIONS for v in pair):
        raise ValueError(f"{what}; got {pair!r}, out of range")
    return pair  # type: ignore[return-value]


def parse_doors(text: str) -> tuple[int, int]:
    """Parse a command-line door pair such as ``"12,12"``; ValueError naming 'doors'."""
    parts = str(text).split(",")
    try:
        pair = [int(p.strip()) for p in parts]
    except ValueError:
        raise ValueError(
            f"doors must be written 'i,j' with two integers, each in 0..{N_DOOR_POSITIONS - 1}; got {text!r}"
        ) from None
    return validate_doors(pair)


def door_id(doors: Any) -> int:
    """The configuration id 26 * i + j."""
    i, j = validate_doors(doors)
    return N_DOOR_POSITIONS * i + j


def doors_from_id(config_id: Any) -> tuple[int, int]:
    """The door pair (i, j) of configuration id 0..675."""
    return divmod(grid.as_index(config_id, "config_id", N_CONFIGURATIONS), N_DOOR_POSITIONS)


def door_configurations() -> list[tuple[int, int]]:
    """All 676 door pairs in id order."""
    return [divmod(c, N_DOOR_POSITIONS) for c in range(N_CONFIGURATIONS)]


# ---------------------------------------------------------------------------------------------
# The layout. Written once over an array module ``xp`` (NumPy or jax.numpy) so the validated
# NumPy path and the jittable path are the same expressions.


def _walls(top_x, bottom_x, xp):
    """Bool (29, 28) wall mask with the moving doors at columns ``top_x`` and ``bottom_x``."""
    y = xp.arange(N_ROWS)[:, None]
    x = xp.arange(N_COLS)[None, :]
    horizontal = ((y == WALL_ROWS[0]) & (x != top_x)) | ((y == WALL_ROWS[1]) & (x != bottom_x))
    in_band = (y > WALL_ROWS[0]) & (y < WALL_ROWS[1]) & (y != FIXED_DOOR_ROW)
    vertical = in_band & ((x == WALL_COLUMNS[0]) | (x == WALL_COLUMNS[1]))
    return horizontal | vertical


def _transitions(walls, xp):
    """Int32 (812, 4) next cell: a move off the grid or into a wall stays; walls stay put."""
    return grid.transitions(walls, xp)


@functools.lru_cache(maxsize=None)
def _wall_mask_cached(doors: tuple[int, int]) -> np.ndarray:
    return _read_only(_walls(DOOR_COLUMNS[doors[0]], DOOR_COLUMNS[doors[1]], np))


@functools.lru_cache(maxsize=None)
def _transition_table_cached(doors: tuple[int, int]) -> np.ndarray:
    return _read_only(_transitions(_wall_mask_cached(doors), np))


def wall_mask(doors: Any) -> np.ndarray:
    """Bool (29, 28), True where a wall is (read-only, cached per configuration)."""
    return _wall_mask_cached(validate_doors(doors))


def transition_table(doors: Any) -> np.ndarray:
    """Int32 (812, 4) next cell per (cell, action): THE table both the JAX core and the
    Gymnasium class step with (read-only, cached per configuration)."""
    return _transition_table_cached(validate_doors(doors))


def make_params(doors: Any) -> EnvParams:
    """Validated ``EnvParams`` of one configuration, built from the NumPy table."""
    pair = validate_doors(doors)
    return EnvParams(
        doors=jnp.asarray(pair, dtype=jnp.int32),
        transitions=jnp.asarray(_transition_table_cached(pair)),
    )


_DOOR_COLUMNS_J = np.asarray(DOOR_COLUMNS, dtype=np.int32)


def params_from_doors(doors: jax.Array) -> EnvParams:
    """Jittable, vmappable ``make_params`` (no validation: out-of-range indices are clamped)."""
    doors = jnp.asarray(doors, dtype=jnp.int32)
    columns = jnp.asarray(_DOOR_COLUMNS_J)
    walls = _walls(columns[doors[0]], columns[doors[1]], jnp)
    return EnvParams(doors=doors, transitions=_transitions(walls, jnp))


@functools.lru_cache(maxsize=1)
def all_params() -> EnvParams:
    """All 676 configurations stacked on a leading axis, in id order (about 2.2 MB)."""
    configurations = door_configurations()
    return EnvParams(
        doors=jnp.asarray(configurations, dtype=jnp.int32),
        transitions=jnp.asarray(np.stack([_transition_table_cached(d) for d in configurations])),
    )


# ---------------------------------------------------------------------------------------------
# Dynamics: pure, jittable, vmappable; no auto-reset (the caller decides, e.g. with jnp.where).


def reset(key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
    """Start an episode at the top-left cell. ``key`` is unused: the start is fixed."""
    del key, params
    return grid.start(START_CELL)


def step(
    key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams
) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, jax.Array]:
    """One move: (obs, state, reward, terminated, truncated).

    ``key`` is unused (the dynamics are deterministic) but kept for the gymnax-style interface.
    Truncation at MAX_STEPS is not termination, and a step that reaches the goal on step 500
    is terminated, not truncated. Stepping on from the goal is undefined: reset first.
    """
    del key
    return grid.move(state, action, params.transitions, GOAL_CELL, MAX_STEPS, GOAL_REWARD, STEP_REWARD)


def jax_env():
    """This module's functional core as the fused loop's ``JaxEnv``."""
    from multiadvisor.envs.jax_env import JaxEnv

    like = EnvParams(jax.ShapeDtypeStruct((2,), jnp.int32), jax.ShapeDtypeStruct((N_CELLS, N_ACTIONS), jnp.int32))
    return JaxEnv(reset, step, N_CELLS, N_ACTIONS, MAX_STEPS, like)
