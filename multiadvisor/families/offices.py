"""Offices as a task family (the paper's motivating example): member k is the office whose
furniture ``np.random.default_rng(k)`` placed (``multiadvisor.envs.offices``)."""

from __future__ import annotations

import numpy as np

from .base import TaskFamily, goal_step_success


class OfficesFamily(TaskFamily):
    name = "offices"

    def __init__(self) -> None:
        from multiadvisor.envs import offices

        self.num_members = offices.N_MEMBERS
        self.num_observations = offices.N_CELLS
        self.num_actions = offices.N_ACTIONS
        self.grid_shape = (offices.N_ROWS, offices.N_COLS)
        self.worst_return = offices.STEP_REWARD * offices.MAX_STEPS  # -250

    def describe(self, member: int) -> str:
        from multiadvisor.envs.offices import shortest_path_length

        member = self.check_member(member)
        return f"office {member} (shortest path {shortest_path_length(member)} steps)"

    def make_env(self, member: int, render_mode: str | None = None):
        from multiadvisor.envs.offices_gym import Offices

        return Offices(self.check_member(member), render_mode=render_mode)

    def jax_env(self):
        from multiadvisor.envs import offices

        return offices.jax_env()

    def params(self, member: int):
        from multiadvisor.envs.offices import make_params

        return make_params(self.check_member(member))

    def episode_success(self, returns, lengths) -> np.ndarray:
        """Only the exit step pays +100 (every other step -1): exact from return and length."""
        from multiadvisor.envs.offices import EXIT_REWARD, STEP_REWARD

        return goal_step_success(returns, lengths, EXIT_REWARD, STEP_REWARD)

    def optimal_return(self, member: int) -> float:
        from multiadvisor.envs.offices import optimal_return

        return optimal_return(self.check_member(member))

    def distance(self, a: int, b: int) -> float:
        """The number of cells where one office has furniture and the other has not."""
        return float(np.count_nonzero(self.blocked_cells(a) != self.blocked_cells(b)))

    def blocked_cells(self, member: int) -> np.ndarray:
        from multiadvisor.envs.offices import furniture_mask

        return furniture_mask(self.check_member(member))
