"""Shortest paths in Five Rooms: breadth-first search over the NumPy transition table.

Moves on the grid are reversible (if a step leads from a to b, the opposite step leads back),
so a BFS *from* the goal gives every cell's distance *to* it (``grid.distances``).
Everything is cached per door configuration and returned read-only.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from multiadvisor.envs import grid
from multiadvisor.envs.five_rooms import (
    GOAL_CELL,
    START_CELL,
    GOAL_REWARD,
    STEP_REWARD,
    _read_only,
    _transition_table_cached,
    _wall_mask_cached,
    validate_doors,
)


@functools.lru_cache(maxsize=None)
def _distances(doors: tuple[int, int]) -> np.ndarray:
    distance = grid.distances(_transition_table_cached(doors), GOAL_CELL)
    # Walls are never reached (a floor cell's moves never enter one), so they keep -1.
    assert np.all((distance == -1) == _wall_mask_cached(doors).reshape(-1))
    return _read_only(distance)


def distances_to_goal(doors: Any) -> np.ndarray:
    """Int (812,): the fewest steps from each cell to the goal; -1 for walls."""
    return _distances(validate_doors(doors))


@functools.lru_cache(maxsize=None)
def _path(doors: tuple[int, int]) -> tuple[int, ...]:
    # A tuple, so the cached path cannot be changed; callers get list copies.
    return tuple(grid.shortest_path(_transition_table_cached(doors), _distances(doors), START_CELL, GOAL_CELL))


def shortest_path(doors: Any) -> list[int]:
    """One shortest path, start to goal inclusive, as cell indices (ties: first action in
    the order up, down, left, right)."""
    return list(_path(validate_doors(doors)))


def shortest_path_length(doors: Any) -> int:
    """Steps on a shortest path from start to goal (55 for the best configurations, 109 for
    the worst; 55 for the original (12, 12))."""
    return int(_distances(validate_doors(doors))[START_CELL])


def optimal_return(doors: Any) -> float:
    """The undiscounted return of an optimal episode: -1 per step but +100 on the last,
    i.e. 101 - shortest_path_length (46 at best, -8 at worst)."""
    return float(GOAL_REWARD + STEP_REWARD * (shortest_path_length(doors) - 1))


@functools.lru_cache(maxsize=None)
def _optimal_policy(doors: tuple[int, int]) -> np.ndarray:
    # Walls (-1) and the goal (0) have no better move: uniform there.
    return _read_only(grid.optimal_policy(_transition_table_cached(doors), _distances(doors)))


def optimal_policy(doors: Any) -> np.ndarray:
    """Float32 (812, 4): uniform over the actions that decrease the distance to the goal;
    uniform over all four on walls and on the goal."""
    return _optimal_policy(validate_doors(doors))

