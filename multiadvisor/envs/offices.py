"""Offices (the paper's motivating example, section 1): a wheelchair leaves one of many
differently furnished offices. The pure-JAX core, the furniture generator and the shortest paths.

Every office is the same 16 x 16 room with the start in the top-left corner and the exit door
in the middle of the bottom wall; members 0..999 differ only in where the furniture stands.
Member k's furniture is drawn by ``np.random.default_rng(k)`` (``furniture_mask``), its
layout becomes one NumPy transition table (``transition_table``), and the JAX ``params`` and
the Gymnasium class both carry that table, as in Five Rooms. Actions, the state pytree, the
dynamics and the shortest paths are the grid's (``grid``), rewards Five Rooms' own.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from multiadvisor.envs import grid
from multiadvisor.envs.five_rooms import STEP_REWARD
from multiadvisor.envs.five_rooms import GOAL_REWARD as EXIT_REWARD
from multiadvisor.envs.grid import (  # noqa: F401 (re-exported, as Five Rooms does)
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
from multiadvisor.envs.grid import read_only as _read_only

N_ROWS = N_COLS = 16
N_CELLS = N_ROWS * N_COLS  # 256
N_MEMBERS = 1000
# About ten times the 23 steps of the empty room: a detour round any furniture fits easily.
MAX_STEPS = 250

START = (0, 0)  # (y, x), the top-left corner
EXIT = (15, 8)  # the floor cell at the door in the middle of the bottom wall
START_CELL = START[0] * N_COLS + START[1]
EXIT_CELL = EXIT[0] * N_COLS + EXIT[1]

# (name, height, width) in placement order, largest first so the small pieces fill the gaps.
# Every non-square piece is turned a quarter with probability 1/2. No two pieces overlap,
# so every office has exactly FURNITURE_CELLS cells of furniture.
FURNITURE = (
    (("desk", 2, 3),) * 5
    + (("shelf", 1, 5),) * 4
    + (("table", 2, 2),) * 4
)
FURNITURE_CELLS = sum(h * w for _, h, w in FURNITURE)  # 66 of the 256 cells
# Positions drawn per piece before giving up: a bound so a bad layout fails loudly; members
# 0..999 never come near it.
MAX_ATTEMPTS = 1000

assert N_CELLS == 256 and FURNITURE_CELLS == 66


class EnvParams(NamedTuple):
    """One office; a pytree of the same shapes for every member, so offices stack and vmap."""

    member: jax.Array  # int32 scalar, 0..999
    transitions: jax.Array  # int32 (256, 4): next cell for (cell, action); furniture maps to itself


# ---------------------------------------------------------------------------------------------
# Validation (the thin shell's checks; the jitted functions below do none)


def validate_member(member: Any) -> int:
    """``member`` as a Python int in 0..999, or a ValueError naming 'member' and the range."""
    return grid.as_index(member, "member", N_MEMBERS)


# ---------------------------------------------------------------------------------------------
# The layout: furniture cells are the grid's blocked cells (never entered, mapped to themselves)


def _connected(furniture: np.ndarray) -> bool:
    """Every free cell (the start among them) can reach the exit."""
    reached = grid.distances(grid.transitions(furniture), EXIT_CELL) >= 0
    return bool(np.all(reached | furniture.reshape(-1)))


def _free_all_round(furniture: np.ndarray, y: int, x: int, h: int, w: int) -> bool:
    """No furniture on the ring of cells round the piece at (y, x) of h x w. Such a piece
    cannot cut a connected room: a path through it can go round it on the ring instead, and
    that ring is one connected loop (or, at the walls, one connected strip: no piece spans
    the room). Saves most of the breadth-first searches."""
    return not furniture[max(y - 1, 0) : y + h + 1, max(x - 1, 0) : x + w + 1].any()


def _place_furniture(member: int) -> np.ndarray:
    """Bool (16, 16) furniture of ``member``: each piece of FURNITURE in turn at a position
    drawn from ``np.random.default_rng(member)`` (orientation bit, then row, then column),
    redrawn while it overlaps a placed piece, covers the start or the exit, or cuts any free
    cell off from the exit. Deterministic: the draws depend on the member alone."""
    rng = np.random.default_rng(member)
    furniture = np.zeros((N_ROWS, N_COLS), dtype=bool)
    for name, height, width in FURNITURE:
        for _ in range(MAX_ATTEMPTS):
            h, w = (width, height) if rng.integers(2) else (height, width)
            y, x = int(rng.integers(N_ROWS - h + 1)), int(rng.integers(N_COLS - w + 1))
            if furniture[y : y + h, x : x + w].any():
                continue
            if y <= START[0] < y + h and x <= START[1] < x + w:
                continue
            if y <= EXIT[0] < y + h and x <= EXIT[1] < x + w:
                continue
            candidate = furniture.copy()
            candidate[y : y + h, x : x + w] = True
            if _free_all_round(furniture, y, x, h, w) or _connected(candidate):
                furniture = candidate
                break
        else:  # never met for members 0..999 (the tests build them all)
            raise RuntimeError(f"no place for the {name} of office {member} in {MAX_ATTEMPTS} attempts")
    return furniture


@functools.lru_cache(maxsize=None)
def _furniture_cached(member: int) -> np.ndarray:
    return _read_only(_place_furniture(member))


@functools.lru_cache(maxsize=None)
def _transition_table_cached(member: int) -> np.ndarray:
    return _read_only(grid.transitions(_furniture_cached(member)))


def furniture_mask(member: Any) -> np.ndarray:
    """Bool (16, 16), True where furniture stands (read-only, cached per member)."""
    return _furniture_cached(validate_member(member))


def transition_table(member: Any) -> np.ndarray:
    """Int32 (256, 4) next cell per (cell, action): THE table both the JAX core and the
    Gymnasium class step with (read-only, cached per member)."""
    return _transition_table_cached(validate_member(member))


def make_params(member: Any) -> EnvParams:
    """Validated ``EnvParams`` of one office, built from the NumPy table."""
    value = validate_member(member)
    return EnvParams(
        member=jnp.asarray(value, dtype=jnp.int32),
        transitions=jnp.asarray(_transition_table_cached(value)),
    )


# ---------------------------------------------------------------------------------------------
# Dynamics: pure, jittable, vmappable; no auto-reset (the caller decides, e.g. with jnp.where).


def reset(key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
    """Start an episode in the top-left corner. ``key`` is unused: the start is fixed."""
    del key, params
    return grid.start(START_CELL)


def step(
    key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams
) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, jax.Array]:
    """One move: (obs, state, reward, terminated, truncated).

    ``key`` is unused (the dynamics are deterministic). Reaching the exit terminates with
    +100, every other step is -1; truncation at MAX_STEPS is not termination. Stepping on from
    the exit is undefined: reset first.
    """
    del key
    return grid.move(state, action, params.transitions, EXIT_CELL, MAX_STEPS, EXIT_REWARD, STEP_REWARD)


# ---------------------------------------------------------------------------------------------
# Shortest paths (breadth-first search over the transition table)


@functools.lru_cache(maxsize=None)
def _distances(member: int) -> np.ndarray:
    distance = grid.distances(_transition_table_cached(member), EXIT_CELL)
    # The generator keeps the room connected, so exactly the furniture is out of reach.
    assert np.all((distance == -1) == _furniture_cached(member).reshape(-1))
    return _read_only(distance)


def distances_to_exit(member: Any) -> np.ndarray:
    """Int (256,): the fewest steps from each cell to the exit; -1 for furniture."""
    return _distances(validate_member(member))


def shortest_path_length(member: Any) -> int:
    """Steps on a shortest path from the start to the exit (23 in an empty room)."""
    return int(_distances(validate_member(member))[START_CELL])


def shortest_path(member: Any) -> list[int]:
    """One shortest path, start to exit inclusive, as cell indices (ties: the first action
    in the order up, down, left, right)."""
    value = validate_member(member)
    return grid.shortest_path(_transition_table_cached(value), _distances(value), START_CELL, EXIT_CELL)


def optimal_return(member: Any) -> float:
    """The undiscounted return of an optimal episode: -1 per step but +100 on the last,
    i.e. 101 - shortest_path_length (as Five Rooms' ``paths.optimal_return``)."""
    return float(EXIT_REWARD + STEP_REWARD * (shortest_path_length(member) - 1))


@functools.lru_cache(maxsize=None)
def _optimal_policy(member: int) -> np.ndarray:
    # Furniture (-1) and the exit (0) have no better move: uniform there.
    return _read_only(grid.optimal_policy(_transition_table_cached(member), _distances(member)))


def optimal_policy(member: Any) -> np.ndarray:
    """Float32 (256, 4): uniform over the actions that decrease the distance to the exit;
    uniform over all four on furniture and on the exit."""
    return _optimal_policy(validate_member(member))



# What this module offers, Five Rooms' action constants and state included.
__all__ = [
    "ACTION_NAMES", "DOWN", "EXIT", "EXIT_CELL", "EXIT_REWARD", "FURNITURE", "FURNITURE_CELLS", "LEFT",
    "MAX_STEPS", "N_ACTIONS", "N_CELLS", "N_COLS", "N_MEMBERS", "N_ROWS", "RIGHT", "START", "START_CELL",
    "STEP_REWARD", "UP", "EnvParams", "EnvState", "distances_to_exit", "furniture_mask", "make_params",
    "optimal_policy", "optimal_return", "reset", "shortest_path", "shortest_path_length", "step",
    "transition_table", "validate_action", "validate_member",
]


def jax_env():
    """This module's functional core as the fused loop's ``JaxEnv``."""
    from multiadvisor.envs.jax_env import JaxEnv

    like = EnvParams(jax.ShapeDtypeStruct((), jnp.int32), jax.ShapeDtypeStruct((N_CELLS, N_ACTIONS), jnp.int32))
    return JaxEnv(reset, step, N_CELLS, N_ACTIONS, MAX_STEPS, like)
