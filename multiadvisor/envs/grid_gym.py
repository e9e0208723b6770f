"""The Gymnasium shell that Five Rooms and Offices share: a walk through one NumPy transition
table (the one the JAX core also steps with), truncated by the class itself after
``max_episode_steps`` so a registered id needs no second TimeLimit.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from multiadvisor.envs.grid import N_ACTIONS, validate_action


class GridEnv(gymnasium.Env):
    """Observation: the cell y * cols + x. Actions: 0 up, 1 down, 2 left, 3 right. Reward
    ``_goal_reward`` on the step that reaches ``_goal_cell``, ``_step_reward`` otherwise.
    ``info`` carries the layout under its name and, after a step, ``bumped``: the move was
    blocked and the agent stayed where it was.

    A subclass sets the class attributes below and calls ``__init__`` with its validated
    layout; ``_pictures`` is the module whose ``rgb_array`` and ``ansi`` draw that layout.

    ``task_family`` and ``task_member`` name the task an agent trained here learned (its
    task family in ``multiadvisor.families``, and the member): ``learn`` records them.
    """

    task_family: str

    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 8}
    _start_cell: int
    _goal_cell: int
    _goal_reward: float
    _step_reward: float
    _pictures: ModuleType

    @property
    def task_member(self) -> int:
        raise NotImplementedError

    def __init__(
        self, name: str, layout: Any, table: np.ndarray, render_mode: str | None, max_episode_steps: int
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}; got {render_mode!r}")
        if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, (int, np.integer)) or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be a positive integer; got {max_episode_steps!r}")
        self._name, self._layout = name, layout
        self.render_mode = render_mode
        self.max_episode_steps = int(max_episode_steps)
        self.observation_space = spaces.Discrete(len(table))
        self.action_space = spaces.Discrete(N_ACTIONS)
        # Python lists: indexing them is several times cheaper than indexing a NumPy array.
        self._transitions = table.tolist()
        self._cell = self._start_cell
        self._time = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[int, dict]:
        super().reset(seed=seed)  # seeds self.np_random; the start itself is fixed
        self._cell = self._start_cell
        self._time = 0
        return self._cell, {self._name: self._layout}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict]:
        previous = self._cell
        self._cell = self._transitions[previous][validate_action(action)]
        self._time += 1
        terminated = self._cell == self._goal_cell
        truncated = self._time >= self.max_episode_steps and not terminated
        reward = self._goal_reward if terminated else self._step_reward
        return self._cell, reward, terminated, truncated, {self._name: self._layout, "bumped": self._cell == previous}

    def render(self) -> np.ndarray | str | None:
        if self.render_mode == "rgb_array":
            return self._pictures.rgb_array(self._layout, agent_cell=self._cell)
        if self.render_mode == "ansi":
            return self._pictures.ansi(self._layout, agent_cell=self._cell)
        return None
