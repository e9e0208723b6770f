"""What ``learn`` and ``evaluate`` read of a Gymnasium environment: its actions, its
observations as the learner takes them, and the environment itself when given by id."""

from __future__ import annotations

import contextlib
from typing import Callable

import gymnasium
import numpy as np
from gymnasium import spaces


def action_layout(space, what: str) -> tuple[int, int]:
    """(number of actions, first action) of a Discrete space; ValueError naming ``what`` otherwise."""
    if not isinstance(space, spaces.Discrete):
        raise ValueError(f"{what} needs a Discrete action space; this environment's is {space}")
    return int(space.n), int(space.start)


def observation_layout(space, what: str) -> tuple[bool, int, int]:
    """(index_inputs, num_observations or vector length, index offset) of a Discrete or 1-D
    Box space; ValueError naming ``what`` otherwise."""
    if isinstance(space, spaces.Discrete):
        return True, int(space.n), int(space.start)
    if isinstance(space, spaces.Box) and len(space.shape) == 1:
        return False, int(space.shape[0]), 0
    raise ValueError(f"{what} supports Discrete or 1-D Box observation spaces; this environment's is {space}")


def observation_reader(index_inputs: bool, size: int, offset: int) -> Callable:
    """raw observation -> what the learner takes: an int32 index from 0, or a float32 vector."""
    if index_inputs:
        return lambda raw: np.int32(int(raw) - offset)
    return lambda raw: np.asarray(raw, np.float32).reshape(size)


@contextlib.contextmanager
def opened(env: gymnasium.Env | str):
    """``env``, or ``gymnasium.make(env)`` for an id, closed at the end only when made here."""
    if not isinstance(env, str):
        yield env
        return
    made = gymnasium.make(env)
    try:
        yield made
    finally:
        made.close()
