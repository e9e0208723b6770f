"""Five Rooms as a Gymnasium environment (registered as ``multiadvisor/FiveRooms-v0``).

A thin shell over the NumPy transition table that the JAX core also uses
(``five_rooms.transition_table``), so the two step identically by construction. The class
truncates itself after ``max_episode_steps`` (500 by default, docs/design.md section 2); the id is
registered without Gymnasium's own TimeLimit so there is only one limit. The stepping itself
is ``grid_gym.GridEnv``'s, shared with Offices.
"""

from __future__ import annotations

from typing import Any

from multiadvisor.envs import render as _render
from multiadvisor.envs.five_rooms import (
    GOAL_CELL,
    GOAL_REWARD,
    MAX_STEPS,
    ORIGINAL_DOORS,
    START_CELL,
    STEP_REWARD,
    door_id,
    transition_table,
    validate_doors,
)
from multiadvisor.envs.grid_gym import GridEnv


class FiveRooms(GridEnv):
    """Five Rooms with the moving doors at ``doors`` = (i, j), i, j in 0..25.

    Observation: the cell y * 28 + x (``Discrete(812)``). Actions: 0 up, 1 down, 2 left,
    3 right. Reward +100 on the step that reaches the goal, -1 otherwise. ``info`` carries
    ``doors`` and, after a step, ``bumped``: the move hit a wall or the edge and the agent
    stayed where it was.
    """

    task_family = "five_rooms"
    _start_cell, _goal_cell = START_CELL, GOAL_CELL
    _goal_reward, _step_reward = GOAL_REWARD, STEP_REWARD
    _pictures = _render

    def __init__(
        self,
        doors: Any = ORIGINAL_DOORS,
        render_mode: str | None = None,
        max_episode_steps: int = MAX_STEPS,
    ) -> None:
        self.doors = validate_doors(doors)  # checked first: a bad door pair is the error shown
        super().__init__("doors", self.doors, transition_table(self.doors), render_mode, max_episode_steps)

    @property
    def task_member(self) -> int:
        """The member of the five_rooms family: 26 i + j."""
        return door_id(self.doors)
