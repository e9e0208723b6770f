"""Five Rooms with moving doors as a task family: member k is the door configuration
``doors_from_id(k)`` = (k // 26, k % 26)."""

from __future__ import annotations

import numpy as np

from .base import TaskFamily, goal_step_success


class FiveRoomsFamily(TaskFamily):
    name = "five_rooms"

    def __init__(self) -> None:
        from multiadvisor.envs import five_rooms

        self.num_members = five_rooms.N_CONFIGURATIONS
        self.num_observations = five_rooms.N_CELLS
        self.num_actions = five_rooms.N_ACTIONS
        self.grid_shape = (five_rooms.N_ROWS, five_rooms.N_COLS)
        self.worst_return = five_rooms.STEP_REWARD * five_rooms.MAX_STEPS  # -500

    def doors(self, member: int) -> tuple[int, int]:
        from multiadvisor.envs.five_rooms import doors_from_id

        return doors_from_id(self.check_member(member))

    def member(self, doors) -> int:
        from multiadvisor.envs.five_rooms import door_id

        return door_id(doors)

    def describe(self, member: int) -> str:
        return f"doors {self.doors(member)}"

    def door_pair(self, member: int) -> tuple[int, int]:
        return self.doors(member)

    def member_from_doors(self, doors) -> int:
        return self.member(doors)

    def member_columns(self, member: int) -> tuple[int, int]:
        return self.doors(member)

    def member_from_columns(self, i: int, j: int) -> int:
        return self.member((int(i), int(j)))

    def make_env(self, member: int, render_mode: str | None = None):
        from multiadvisor.envs.five_rooms_gym import FiveRooms

        return FiveRooms(self.doors(member), render_mode=render_mode)

    def jax_env(self):
        from multiadvisor.envs import five_rooms

        return five_rooms.jax_env()

    def params(self, member: int):
        from multiadvisor.envs.five_rooms import make_params

        return make_params(self.doors(member))

    def episode_success(self, returns, lengths) -> np.ndarray:
        """Only the goal step pays +100 (every other step -1): exact from return and length."""
        from multiadvisor.envs.five_rooms import GOAL_REWARD, STEP_REWARD

        return goal_step_success(returns, lengths, GOAL_REWARD, STEP_REWARD)

    def optimal_return(self, member: int) -> float:
        from multiadvisor.envs.paths import optimal_return

        return float(optimal_return(self.doors(member)))

    def distance(self, a: int, b: int) -> float:
        """Paper 5.3: |i - i'| + |j - j'| in door index."""
        (i, j), (k, m) = self.doors(a), self.doors(b)
        return float(abs(i - k) + abs(j - m))

    def blocked_cells(self, member: int) -> np.ndarray:
        from multiadvisor.envs.five_rooms import wall_mask

        return np.asarray(wall_mask(self.doors(member)))

    def marked_cells(self, member: int) -> list[tuple[int, int]]:
        """The (row, col) cells of the member's two moving doors."""
        from multiadvisor.envs.five_rooms import DOOR_COLUMNS, WALL_ROWS

        return [(row, DOOR_COLUMNS[index]) for row, index in zip(WALL_ROWS, self.doors(member))]
