"""Offices as a Gymnasium environment (registered as ``multiadvisor/Offices-v0``).

A thin shell over the NumPy transition table that the JAX core also uses
(``offices.transition_table``), so the two step identically by construction. The class
truncates itself after ``max_episode_steps`` (250 by default); the id is registered without
Gymnasium's own TimeLimit so there is only one limit. The stepping itself is
``grid_gym.GridEnv``'s, shared with Five Rooms.
"""

from __future__ import annotations

from typing import Any

from multiadvisor.envs import offices_render as _render
from multiadvisor.envs.grid_gym import GridEnv
from multiadvisor.envs.offices import (
    EXIT_CELL,
    EXIT_REWARD,
    MAX_STEPS,
    START_CELL,
    STEP_REWARD,
    transition_table,
    validate_member,
)


class Offices(GridEnv):
    """The office ``member`` (0..999): a 16 x 16 room with furniture, the exit door in the
    middle of the bottom wall.

    Observation: the cell y * 16 + x (``Discrete(256)``). Actions: 0 up, 1 down, 2 left,
    3 right. Reward +100 on the step that reaches the exit, -1 otherwise. ``info`` carries
    ``member`` and, after a step, ``bumped``: the move hit furniture or a wall and the agent
    stayed where it was.
    """

    task_family = "offices"
    _start_cell, _goal_cell = START_CELL, EXIT_CELL
    _goal_reward, _step_reward = EXIT_REWARD, STEP_REWARD
    _pictures = _render

    def __init__(self, member: Any = 0, render_mode: str | None = None, max_episode_steps: int = MAX_STEPS) -> None:
        self.member = validate_member(member)  # checked first: a bad member is the error shown
        super().__init__("member", self.member, transition_table(self.member), render_mode, max_episode_steps)

    @property
    def task_member(self) -> int:
        return self.member
