"""What ``learn`` and ``evaluate`` read of a Gymnasium environment: its actions, its
observations as the learner takes them, its step limit, and the environment itself when
given by id."""

from __future__ import annotations

import contextlib
import warnings
from typing import Any, Callable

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
        if space.shape[0] == 0:  # a network of no inputs: refused now, not once trained
            raise ValueError(f"{what} needs observations of at least one number; this environment's are {space}")
        return False, int(space.shape[0]), 0
    raise ValueError(f"{what} supports Discrete or 1-D Box observation spaces; this environment's is {space}")


def observation_reader(index_inputs: bool, size: int, offset: int) -> Callable:
    """raw observation -> what the learner takes: an int32 index from 0, or a float32 vector.
    ValueError for an index outside the Discrete space (its updates would be dropped, its
    action drawn from a clamped row) and for a vector that is not finite (NaN would reach
    every network)."""
    if index_inputs:
        def read_index(raw):
            value = np.asarray(raw)
            whole = value.shape == () and (value.dtype.kind in "iub" or (
                value.dtype.kind == "f" and bool(np.isfinite(value)) and float(value).is_integer()))
            if not whole:
                raise ValueError(f"the environment gave the observation {raw!r:.80}, not one whole number of its "
                                 f"observation space Discrete({size}, start={offset})")
            index = int(value) - offset
            if not 0 <= index < size:
                raise ValueError(f"the environment gave the observation {raw!r}, outside its observation space "
                                 f"Discrete({size}, start={offset})")
            return np.int32(index)

        return read_index

    def read_vector(raw):
        vector = np.asarray(raw, np.float32).reshape(size)
        if not np.isfinite(vector).all():
            raise ValueError(f"the environment gave an observation that is not finite: {vector!r:.120}")
        return vector

    return read_vector


#: a reward beyond this is inf in the critics' float32 (read once: ``step`` runs every environment step)
_FLOAT32_MAX = float(np.finfo(np.float32).max)


def reset(env: gymnasium.Env, seed: int | None) -> Any:
    """The first observation of ``env.reset(seed=seed)``; ValueError where the environment does not
    return Gymnasium's (observation, info) pair (an environment of the old gym API returns the
    observation alone)."""
    result = env.reset(seed=seed)
    if not (isinstance(result, tuple) and len(result) == 2):
        raise ValueError(f"the environment's reset returned {result!r:.80}, not Gymnasium's (observation, info)")
    return result[0]


def step(env: gymnasium.Env, action: int) -> tuple[Any, float, bool, bool]:
    """(observation, reward, terminated, truncated) of ``env.step(action)``; ValueError where the
    environment does not return Gymnasium's five values (the old gym API returns four), or its
    reward is not one real number finite in float32 (NaN or 1e39 would reach every critic)."""
    result = env.step(action)
    if not (isinstance(result, tuple) and len(result) == 5):
        raise ValueError(f"the environment's step returned {result!r:.80}, not Gymnasium's (observation, reward, "
                         "terminated, truncated, info)")
    raw, reward, terminated, truncated, _ = result
    value = np.asarray(reward)
    if value.shape != () or value.dtype.kind not in "iubf":
        raise ValueError(f"the environment gave the reward {reward!r:.80}, not one real number")
    if not (np.isfinite(value) and abs(float(value)) <= _FLOAT32_MAX):
        raise ValueError(f"the environment gave the reward {reward!r}, not finite in float32 (the critics learn in float32)")
    return raw, float(value), terminated, truncated


def task_of(env: gymnasium.Env) -> tuple[Any, str, int | None]:
    """(doors, family, member) of the task ``env`` says it is (``task_family``, ``task_member``,
    and ``doors`` in Five Rooms): an agent's metadata. An environment that does not say is
    named by its Gymnasium id (its class where it has none), with no doors and no member.
    ValueError for a ``task_family`` without a whole ``task_member``."""
    base = env.unwrapped
    family = getattr(base, "task_family", None)
    if isinstance(family, str):
        member = getattr(base, "task_member", None)
        if isinstance(member, bool) or not isinstance(member, (int, np.integer)):
            raise ValueError(f"the environment names its task family {family!r} but its task_member is {member!r}, "
                             "not a whole number")
        return getattr(base, "doors", None), family, int(member)
    return None, env.spec.id if env.spec is not None else type(base).__name__, None


def step_limit(env: gymnasium.Env) -> int | None:
    """The number of steps after which ``env`` cuts off an episode, where it says: a
    ``TimeLimit`` wrapper's (``gymnasium.make`` adds one for ids registered with
    ``max_episode_steps``), else a ``max_episode_steps`` attribute of the environment itself
    (the project's environments truncate themselves so); None when neither is there."""
    layer = env
    while isinstance(layer, gymnasium.Wrapper):
        if isinstance(layer, gymnasium.wrappers.TimeLimit):  # its count is private: the spec's as a fallback
            limit = getattr(layer, "_max_episode_steps", None) or getattr(layer.spec, "max_episode_steps", None)
            if limit is not None:
                return int(limit)
        layer = layer.env
    limit = getattr(env.unwrapped, "max_episode_steps", None)
    return None if limit is None else int(limit)


def warn_without_step_limit(env: gymnasium.Env, what: str) -> None:
    """A warning when ``env`` names no step limit (``step_limit``): ``what`` runs each episode
    until the environment ends it, and an episode it never ends (a policy that walks into a
    wall for ever) never returns."""
    if step_limit(env) is None:
        warnings.warn(f"{what}: this environment names no step limit (no TimeLimit wrapper, no max_episode_steps): "
                      "an episode it never ends never returns; wrap it in gymnasium.wrappers.TimeLimit(env, steps)",
                      UserWarning, stacklevel=3)


@contextlib.contextmanager
def opened(env: gymnasium.Env | str):
    """``env``, or ``gymnasium.make(env)`` for an id, closed at the end only when made here;
    TypeError for anything else."""
    if not isinstance(env, str):
        if not isinstance(env, gymnasium.Env):
            raise TypeError(f"env must be a Gymnasium environment or a registered id, got {type(env).__name__} {env!r:.60}")
        yield env
        return
    made = gymnasium.make(env)
    try:
        yield made
    finally:
        made.close()
