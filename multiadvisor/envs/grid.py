"""What Five Rooms and Offices have in common: a grid of rows x cols cells (observation
y * cols + x), four moves, and cells that cannot be entered.

A layout is a bool ``blocked`` mask; it becomes one (cells, 4) transition table
(``transitions``), which the pure-JAX dynamics (``start``, ``move``), the breadth-first search
(``distances``) and the Gymnasium shell (``grid_gym.GridEnv``) all read. Each world keeps its
own validation, constants and caches and calls these with them.
"""

from __future__ import annotations

import operator
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3
N_ACTIONS = 4
ACTION_NAMES = ("up", "down", "left", "right")
# (dy, dx) per action, y growing downwards.
ACTION_DELTAS = ((-1, 0), (1, 0), (0, -1), (0, 1))


class EnvState(NamedTuple):
    cell: jax.Array  # int32 scalar, y * cols + x
    time: jax.Array  # int32 scalar, steps taken in this episode


# ---------------------------------------------------------------------------------------------
# Validation


def as_int(value: Any, name: str, valid: str) -> int:
    """``value`` as a Python int; bools, floats and strings are refused (``operator.index``
    accepts exactly Python and NumPy integers and integer 0-d arrays)."""
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be an integer in {valid}; got the bool {value!r}")
    try:
        return operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be an integer in {valid}; got {value!r}") from None


def as_index(value: Any, name: str, n: int, valid: str | None = None) -> int:
    """``value`` as a Python int in 0..n-1, or a ValueError naming ``name`` and ``valid``
    (the range, unless told)."""
    valid = valid or f"0..{n - 1}"
    index = as_int(value, name, valid)
    if not 0 <= index < n:
        raise ValueError(f"{name} must be an integer in {valid}; got {index}")
    return index


def validate_action(action: Any) -> int:
    """``action`` as a Python int in 0..3, or a ValueError naming 'action' and the range."""
    return as_index(action, "action", N_ACTIONS, f"0..{N_ACTIONS - 1} (0 up, 1 down, 2 left, 3 right)")


def read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False  # cached: a caller's write would corrupt every later call
    return array


# ---------------------------------------------------------------------------------------------
# The layout, written over an array module ``xp`` (NumPy or jax.numpy) so that a jitted
# layout builds the very table the validated NumPy path does.


def transitions(blocked, xp=np):
    """Int32 (rows * cols, 4) next cell of a bool (rows, cols) ``blocked`` mask: a move off
    the grid or into a blocked cell stays; blocked cells map to themselves."""
    rows, cols = blocked.shape  # static under jit
    cells = xp.arange(rows * cols)
    y, x = cells // cols, cells % cols
    flat = blocked.reshape(-1)
    columns = []
    for dy, dx in ACTION_DELTAS:
        ny, nx = y + dy, x + dx
        inside = (ny >= 0) & (ny < rows) & (nx >= 0) & (nx < cols)
        target = xp.clip(ny, 0, rows - 1) * cols + xp.clip(nx, 0, cols - 1)
        columns.append(xp.where(~inside | flat[target] | flat, cells, target))
    return xp.stack(columns, axis=1).astype(xp.int32)


# ---------------------------------------------------------------------------------------------
# Dynamics: pure, jittable, vmappable; no auto-reset (the caller decides, e.g. with jnp.where).


def start(start_cell: int) -> tuple[jax.Array, EnvState]:
    """(obs, state) of an episode that starts at ``start_cell``."""
    state = EnvState(cell=jnp.asarray(start_cell, jnp.int32), time=jnp.asarray(0, jnp.int32))
    return state.cell, state


def move(
    state: EnvState,
    action: jax.Array,
    table: jax.Array,
    goal_cell: int,
    max_steps: int,
    goal_reward: float,
    step_reward: float,
) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, jax.Array]:
    """One gather from ``table``: (obs, state, reward, terminated, truncated). Reaching
    ``goal_cell`` terminates, even on the last step; ``max_steps`` only truncates."""
    cell = table[state.cell, action]
    time = state.time + 1
    terminated = cell == goal_cell
    truncated = (time >= max_steps) & ~terminated
    reward = jnp.where(terminated, jnp.float32(goal_reward), jnp.float32(step_reward))
    return cell, EnvState(cell=cell, time=time), reward, terminated, truncated


# ---------------------------------------------------------------------------------------------
# Shortest paths over a NumPy table


def distances(table: np.ndarray, target: int) -> np.ndarray:
    """Int64 (cells,): fewest steps from each cell to ``target``; -1 where it cannot be reached.

    Moves are reversible (a step from a to b has an opposite step from b to a), so a search
    *from* the target gives the distances *to* it."""
    distance = np.full(len(table), -1, dtype=np.int64)
    distance[target] = 0
    frontier = np.array([target])
    level = 0
    while frontier.size:  # level-synchronous: one vectorised expansion per distance
        level += 1
        neighbours = np.unique(table[frontier].reshape(-1))
        frontier = neighbours[distance[neighbours] == -1]
        distance[frontier] = level
    return distance


def shortest_path(table: np.ndarray, distance: np.ndarray, start_cell: int, target: int) -> list[int]:
    """One shortest path, ``start_cell`` to ``target`` inclusive, down ``distance`` (ties: the
    first action in the order up, down, left, right)."""
    cells = [start_cell]
    while cells[-1] != target:
        here = cells[-1]
        cells.append(next(int(c) for c in table[here] if distance[c] == distance[here] - 1))
    return cells


def optimal_policy(table: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Float32 (cells, 4): uniform over the actions that get one step closer; uniform over
    all four where no move does (unreachable cells, -1, and the target, 0)."""
    closer = distance[table] == (distance[:, None] - 1)
    closer[distance <= 0] = True
    return (closer / closer.sum(axis=1, keepdims=True)).astype(np.float32)
