"""The task family: many tasks that share a state and action space and differ in their
dynamics (paper section 1: a wheelchair leaving every office of a floor).

A family is an object with a name, a number of members (each an integer 0..n-1) and, for
each member, a Gymnasium environment. Where the family also has a functional JAX core
(``jax_env`` and ``params``), the studies train its members in the fused, vmapped loop;
otherwise they step its Gymnasium environments in ``learn``'s generic loop. The pool, the
studies and the advice maps take any family; ``docs/task-families.md`` shows how to write one.

Families are registered by name (``register_family``) so that a study, its results store and
the command line can refer to them (``--family offices``).
"""

from __future__ import annotations

import abc
import functools
import inspect
import numbers
import operator
from typing import Any, Callable

import numpy as np


class TaskFamily(abc.ABC):
    """A family of tasks with Discrete observations and actions shared by every member.

    Subclasses set the four attributes and implement ``make_env``; the rest is optional:

    - ``jax_env()`` and ``params(member)``: the functional core, for the fused loop;
    - ``episode_success(returns, lengths)``: which episodes reached the goal, read from the
      stored returns and lengths (the report's goal-reached share; ``goal_reached`` reads an
      executed log with it);
    - ``optimal_return(member)`` and ``worst_return``: the best return of a member and the
      return of an episode that fails (normalised scores);
    - ``distance(a, b)``: how far apart two members' dynamics are (the "best advisor" curve);
    - ``grid_shape``, ``blocked_cells(member)`` and ``marked_cells(member)``: observations as
      cells of a grid, for the advice-entropy maps;
    - ``door_pair(member)`` and ``member_from_doors(doors)``: members that are door
      configurations (Five Rooms: ``--doors i,j``, the checkpoints' ``doors``);
    - ``describe(member)``: a short human label.
    """

    name: str
    num_members: int
    num_observations: int
    num_actions: int
    #: (rows, cols) when observation k is the grid cell (k // cols, k % cols); None otherwise
    grid_shape: tuple[int, int] | None = None
    #: the return of an episode that never reaches the goal (the 0 of the normalised score)
    worst_return: float | None = None

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "make_env" in cls.__dict__ and not getattr(cls.make_env, "__isabstractmethod__", False):
            cls.make_env = _labelling(cls.make_env)

    # -- members -------------------------------------------------------------------------
    def check_member(self, member: Any) -> int:
        """``member`` as a Python int in 0..num_members-1, or a ValueError naming the range."""
        valid = f"0..{self.num_members - 1}"
        if isinstance(member, (bool, np.bool_)):
            raise ValueError(f"a member of the {self.name} family must be an integer in {valid}; got {member!r}")
        try:
            value = operator.index(member)
        except TypeError:
            raise ValueError(f"a member of the {self.name} family must be an integer in {valid}; got {member!r}") from None
        if not 0 <= value < self.num_members:
            raise ValueError(f"a member of the {self.name} family must be an integer in {valid}; got {value}")
        return value

    def describe(self, member: int) -> str:
        return f"{self.name} member {self.check_member(member)}"

    # The results store keeps a run's task in two integer columns (member_i, member_j): Five
    # Rooms stores its door pair, every other family (member, 0).
    def member_columns(self, member: int) -> tuple[int, int]:
        return self.check_member(member), 0

    def member_from_columns(self, i: int, j: int) -> int:
        return self.check_member(int(i))

    # -- environments --------------------------------------------------------------------
    @abc.abstractmethod
    def make_env(self, member: int, render_mode: str | None = None):
        """A new Gymnasium environment of ``member`` (Discrete observations and actions)."""

    def jax_env(self):
        """The functional core as a ``multiadvisor.envs.jax_env.JaxEnv``, or None."""
        return None

    def params(self, member: int):
        """The ``env_params`` pytree of ``member`` for ``jax_env()`` (same structure and
        shapes for every member, so members stack and vmap)."""
        raise NotImplementedError(f"the {self.name} family has no JAX core")

    @property
    def has_jax_core(self) -> bool:
        return self.jax_env() is not None

    # -- optional knowledge --------------------------------------------------------------
    def episode_success(self, returns, lengths) -> np.ndarray | None:
        """Bool array of the shape of ``returns``: True where the episode reached the goal.
        ``returns`` and ``lengths`` are the stored per-episode fields (any equal shapes). None
        when the family cannot tell from them (the report then shows no goal-reached share)."""
        return None

    def goal_reached(self, log) -> np.ndarray:
        """Bool array: which episodes of an executed ``log`` (``evaluate``'s fields) reached the
        goal, by ``episode_success``; where the family cannot tell, those the environment ended."""
        success = self.episode_success(log["return"], log["length"])
        return np.asarray(log["terminated"] if success is None else success, bool)

    def optimal_return(self, member: int) -> float | None:
        return None

    def distance(self, a: int, b: int) -> float:
        """Dissimilarity of two members' dynamics (0: the same task)."""
        raise NotImplementedError(f"the {self.name} family defines no distance between members")

    def blocked_cells(self, member: int) -> np.ndarray:
        """Bool ``grid_shape`` mask of cells the agent can never occupy (walls, furniture)."""
        if self.grid_shape is None:
            raise NotImplementedError(f"the {self.name} family has no grid")
        return np.zeros(self.grid_shape, bool)

    def marked_cells(self, member: int) -> list[tuple[int, int]]:
        """(row, col) cells that tell this member apart from the others, marked on the advice
        maps (outlined for the target, dots for its advisors); none by default."""
        self.check_member(member)
        return []

    def door_pair(self, member: int) -> tuple[int, int] | None:
        """The member as a door configuration (i, j) where members are doors (Five Rooms);
        None otherwise."""
        self.check_member(member)
        return None

    def member_from_doors(self, doors) -> int:
        """The member of door configuration ``doors``; NotImplementedError where members are not doors."""
        raise NotImplementedError(f"the {self.name} family has no door configurations")

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r}: {self.num_members} members>"


def _labelling(make_env: Callable) -> Callable:
    """``make_env`` checked and labelled: the member is checked first, the environment's spaces
    must be the family's (``Discrete(num_observations)``, ``Discrete(num_actions)``), and an
    environment that names no family (``task_family``) is given this family's name and the
    member (``task_member``), so an agent ``learn`` trains on it is one of this family's
    (``Agent.family``, ``Agent.member``) whatever the family's author wrote. An environment
    that names a family keeps it."""
    if getattr(make_env, "_labels_task", False):
        return make_env

    @functools.wraps(make_env)
    def labelled(self, member, *args, **kwargs):
        member = self.check_member(member)
        env = make_env(self, member, *args, **kwargs)
        _check_spaces(self, member, env)
        base = getattr(env, "unwrapped", None)
        if base is not None and getattr(base, "task_family", None) is None:
            base.task_family, base.task_member = self.name, member
        return env

    labelled._labels_task = True
    return labelled


def _check_spaces(family: TaskFamily, member: int, env) -> None:
    """ValueError unless ``env``'s spaces are the Discrete ones ``family`` declares."""
    from gymnasium import spaces

    observations, actions = getattr(env, "observation_space", None), getattr(env, "action_space", None)

    def fits(space, n):
        return isinstance(space, spaces.Discrete) and int(space.n) == n

    if not (fits(observations, family.num_observations) and fits(actions, family.num_actions)):
        raise ValueError(f"the {family.name} family declares Discrete({family.num_observations}) observations and "
                         f"Discrete({family.num_actions}) actions; its make_env({member}) gives {observations} and "
                         f"{actions}")


def goal_step_success(returns, lengths, goal_reward: float, step_reward: float) -> np.ndarray:
    """Success of episodes whose every step pays ``step_reward`` except the goal step, which
    pays ``goal_reward`` and ends the episode: an episode of L steps returns
    ``goal_reward + step_reward * (L - 1)`` when it reaches the goal and ``step_reward * L``
    when not. The two differ by ``goal_reward - step_reward`` whatever L is, so the threshold
    halfway between them separates them exactly (the stored returns are sums of these rewards)."""
    returns, lengths = np.asarray(returns, dtype=np.float64), np.asarray(lengths, dtype=np.float64)
    if returns.shape != lengths.shape:
        raise ValueError(f"returns {returns.shape} and lengths {lengths.shape} must have the same shape")
    return returns > step_reward * lengths + 0.5 * (goal_reward - step_reward)


def best_member(family: TaskFamily, target: int, candidates: list[int]) -> int:
    """Index into ``candidates`` of the member nearest ``target`` by ``family.distance``;
    ties go to the lower index (paper 5.3's best advisor, for any family)."""
    if not candidates:
        raise ValueError("best_member needs at least one candidate (an empty advisor list was given)")
    distances = [family.distance(target, c) for c in candidates]
    return int(np.argmin(distances))


# -- the registry ------------------------------------------------------------------------

_FACTORIES: dict[str, Callable[[], TaskFamily]] = {}
_INSTANCES: dict[str, TaskFamily] = {}


def check_declaration(family: TaskFamily) -> TaskFamily:
    """``family`` when its declared counts are positive integers, else a ValueError naming the count."""
    for count in ("num_members", "num_observations", "num_actions"):
        value = getattr(family, count, None)
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
            raise ValueError(f"the task family {getattr(family, 'name', type(family).__name__)!r} declares "
                             f"{count} = {value!r}; it must be a positive integer")
    return family


def register_family(family: TaskFamily | Callable[[], TaskFamily], name: str | None = None,
                    replace: bool = False) -> None:
    """Make a family known by name: an instance, or a factory called on first use."""
    if isinstance(family, TaskFamily):
        check_declaration(family)
        if name is None and not isinstance(getattr(family, "name", None), str):
            raise ValueError(f"the task family {type(family).__name__} declares no name (a class attribute "
                             "`name`); give one, or register_family(family, name=...)")
        name = name or family.name
        factory: Callable[[], TaskFamily] = lambda: family  # noqa: E731
    else:
        if isinstance(family, str):
            raise TypeError(f"register_family takes a TaskFamily instance or a factory, not a name ({family!r}); "
                            "a family of your own is registered as an instance: register_family(MyFamily())")
        if not callable(family):
            raise TypeError(f"register_family takes a TaskFamily instance or a factory, got {type(family).__name__}")
        if inspect.isabstract(family):  # get_family would fail to make it, with the name taken
            raise TypeError(f"{family.__name__} is abstract (its {', '.join(sorted(family.__abstractmethods__))} "
                            "not written): it cannot make a family")
        if name is None:
            what = "a TaskFamily class" if isinstance(family, type) else "a factory"
            raise ValueError(f"register_family needs a name for {what} (or pass an instance: "
                             f"register_family({getattr(family, '__name__', 'Family')}()))")
        factory = family
    if not isinstance(name, str) or not name or not all(ch.isalnum() or ch in "_-" for ch in name):
        raise ValueError(f"a family name must be a non-empty word of letters, digits, '_' or '-'; got {name!r}")
    if name in _FACTORIES and not replace:
        raise ValueError(f"a task family named {name!r} is already registered (pass replace=True to change it)")
    _FACTORIES[name] = factory
    _INSTANCES.pop(name, None)


def get_family(family: str | TaskFamily) -> TaskFamily:
    """The family of that name (or the family itself); ValueError listing the known names.

    ``"package.module:Name"`` imports ``Name`` from that module (a TaskFamily subclass, made
    with no arguments, or an instance) and registers it: how the command line reaches a
    family defined outside multiadvisor."""
    if isinstance(family, TaskFamily):
        return family
    if isinstance(family, str) and ":" in family:
        return _import_family(family)
    if family not in _FACTORIES:
        raise ValueError(f"unknown task family {family!r}; known: {', '.join(sorted(_FACTORIES))}")
    if family not in _INSTANCES:
        made = _FACTORIES[family]()
        if not isinstance(made, TaskFamily):
            raise ValueError(f"the factory of task family {family!r} returned {type(made).__name__}, not a TaskFamily")
        _INSTANCES[family] = check_declaration(made)
    return _INSTANCES[family]


def _lacks_itself(error: BaseException, module_name: str) -> bool:
    """Whether ``error`` says the module's own top-level package is not found (not a package
    the module imports)."""
    return isinstance(error, ModuleNotFoundError) and error.name == module_name.partition(".")[0]


def _import_here_too(module_name: str):
    """``importlib.import_module``, and where its package is nowhere on ``sys.path``, again with
    the current folder last on it: ``multiadvisor ...`` then finds a family beside the user,
    as ``python -m multiadvisor ...`` does, and an installed module of that name still wins."""
    import importlib
    import os
    import sys

    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        here = os.getcwd()
        if not _lacks_itself(error, module_name) or here in sys.path or "" in sys.path:
            raise
        sys.path.append(here)
        try:
            return importlib.import_module(module_name)
        except BaseException:
            sys.path.remove(here)
            raise


def _import_family(spec: str) -> TaskFamily:
    import importlib

    module_name, _, attribute = spec.partition(":")
    if not module_name or not attribute:
        raise ValueError(f"a task family outside the registry is written package.module:ClassName, got {spec!r}")
    if module_name.startswith("."):  # import_module would need a package to be relative to: a TypeError
        raise ValueError(f"a task family outside the registry is written package.module:ClassName with an "
                         f"absolute module name, got the relative {spec!r}")
    try:
        module = _import_here_too(module_name)
    except Exception as error:  # the user's module: whatever stops its import (a SyntaxError too)
        hint = (" (a family's module is imported as Python imports it: installed, on PYTHONPATH or in the "
                "current folder)") if _lacks_itself(error, module_name) else ""
        raise ValueError(f"cannot load task family {spec!r}: {type(error).__name__}: {error}{hint}") from None
    try:
        value = getattr(module, attribute)
    except AttributeError as error:
        raise ValueError(f"cannot load task family {spec!r}: {error}") from None
    try:
        made = value() if isinstance(value, type) and issubclass(value, TaskFamily) else value
    except Exception as error:  # abstract, a constructor that needs arguments, or one that fails
        raise ValueError(f"cannot make task family {spec!r}: {type(error).__name__}: {error}") from None
    if not isinstance(made, TaskFamily):
        raise ValueError(f"{spec!r} is {type(made).__name__}, not a TaskFamily (subclass)")
    name = getattr(made, "name", None)
    if not isinstance(name, str) or not name:
        raise ValueError(f"task family {spec!r} declares no name (a TaskFamily's class attribute name = '...')")
    if name in _FACTORIES:
        # the same class again (a second import, or a module that registers its own family)
        # keeps the first instance; another class of that name would stand in for that family
        known = get_family(name)
        if type(known).__qualname__ != type(made).__qualname__:
            raise ValueError(f"task family {spec!r} is named {name!r}, the name of the family "
                             f"{type(known).__qualname__} already known here: give it a name of its own")
        return known
    register_family(made)
    return get_family(name)


def family_names() -> list[str]:
    return sorted(_FACTORIES)
