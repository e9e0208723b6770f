"""Gymnasium's FrozenLake as a task family: member k is the map
``generate_random_map(size, p, seed=k)``. There is no JAX core, so the studies step these
members through Gymnasium in ``learn``'s generic loop.

Observations are FrozenLake's cells row * size + col and its actions its own
(0 left, 1 down, 2 right, 3 up, not Five Rooms' order). Holes end an episode with reward 0,
the goal with reward 1; they are terminal cells, not walls.
"""

from __future__ import annotations

import collections
import numbers

import numpy as np

from .base import TaskFamily


def _positive_int(value, name: str, minimum: int = 1) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


class FrozenLakeFamily(TaskFamily):
    """``num_members`` random FrozenLake maps of ``size`` x ``size`` cells, each cell frozen
    with probability ``p``; ``slippery`` as Gymnasium's ``is_slippery``."""

    def __init__(self, size: int = 4, num_members: int = 1000, p: float = 0.8, slippery: bool = False,
                 max_episode_steps: int = 100) -> None:
        # size 1 would put the goal on the start, and generate_random_map would never return.
        self.size = _positive_int(size, "size", minimum=2)
        self.num_members = _positive_int(num_members, "num_members")
        if isinstance(p, (bool, np.bool_)) or not isinstance(p, numbers.Real) or not 0.0 < p <= 1.0:
            raise ValueError(f"p (the probability that a cell is frozen) must be a number in (0, 1]; got {p!r}")
        self.p = float(p)
        if not isinstance(slippery, (bool, np.bool_)):
            raise ValueError(f"slippery must be True or False; got {slippery!r}")
        self.slippery = bool(slippery)
        self.max_episode_steps = _positive_int(max_episode_steps, "max_episode_steps")
        # The name identifies the tasks (the results store keys runs by it), so every argument
        # that changes a member's map or dynamics shows in it; the defaults give "frozen_lake".
        self.name = "frozen_lake" + (str(self.size) if self.size != 4 else "")
        if self.p != 0.8:
            self.name += "_p" + f"{self.p:g}".replace(".", "")  # 0.9 -> _p09, 1.0 -> _p1
        if self.slippery:
            self.name += "_slippery"
        self.num_observations = self.size * self.size
        self.num_actions = 4
        self.grid_shape = (self.size, self.size)
        self.worst_return = 0.0  # no reward without reaching the goal
        self._maps: dict[int, tuple[str, ...]] = {}

    # -- maps ----------------------------------------------------------------------------
    def map(self, member: int) -> tuple[str, ...]:
        """Member's map rows ('S' start, 'F' frozen, 'H' hole, 'G' goal), cached."""
        member = self.check_member(member)
        if member not in self._maps:
            from gymnasium.envs.toy_text.frozen_lake import generate_random_map

            self._maps[member] = tuple(generate_random_map(size=self.size, p=self.p, seed=member))
        return self._maps[member]

    def hole_mask(self, member: int) -> np.ndarray:
        """Bool ``(size, size)``, True on the holes."""
        return np.array([[ch == "H" for ch in row] for row in self.map(member)])

    def shortest_path_length(self, member: int) -> int | None:
        """Fewest moves from start to goal around the holes (the non-slippery dynamics);
        None if there is no such path (generate_random_map guarantees one)."""
        holes, n = self.hole_mask(member), self.size
        seen = {(0, 0): 0}
        queue = collections.deque([(0, 0)])
        while queue:
            y, x = queue.popleft()
            if (y, x) == (n - 1, n - 1):
                return seen[(y, x)]
            for ny, nx in ((y - 1, x), (y + 1, x), (y, x - 1), (y, x + 1)):
                if 0 <= ny < n and 0 <= nx < n and not holes[ny, nx] and (ny, nx) not in seen:
                    seen[(ny, nx)] = seen[(y, x)] + 1
                    queue.append((ny, nx))
        return None

    def describe(self, member: int) -> str:
        return "/".join(self.map(member))

    # -- environments --------------------------------------------------------------------
    def make_env(self, member: int, render_mode: str | None = None):
        import gymnasium

        # TaskFamily labels the environment with this family and member (``learn``'s metadata)
        return gymnasium.make("FrozenLake-v1", desc=list(self.map(member)), is_slippery=self.slippery,
                              max_episode_steps=self.max_episode_steps, render_mode=render_mode)

    # -- knowledge -----------------------------------------------------------------------
    def episode_success(self, returns, lengths) -> np.ndarray:
        """Only the goal pays (1; holes and the step limit 0), so success is a return above 0.5."""
        returns, lengths = np.asarray(returns, dtype=np.float64), np.asarray(lengths)
        if returns.shape != lengths.shape:
            raise ValueError(f"returns {returns.shape} and lengths {lengths.shape} must have the same shape")
        return returns > 0.5

    def optimal_return(self, member: int) -> float | None:
        """1.0 without slipping when the goal is reachable within the step limit (0.0 when
        not); None when slippery, where the best success rate has no closed form here."""
        if self.slippery:
            return None
        length = self.shortest_path_length(member)
        return 1.0 if length is not None and length <= self.max_episode_steps else 0.0

    def distance(self, a: int, b: int) -> float:
        """The number of cells that are a hole in one map and not in the other."""
        return float(np.count_nonzero(self.hole_mask(a) != self.hole_mask(b)))

    def blocked_cells(self, member: int) -> np.ndarray:
        self.check_member(member)
        return np.zeros(self.grid_shape, bool)  # holes end episodes; nothing blocks a move
