"""Advisors in, advice out (docs/design.md sections 6 and 8).

An advisor is a trained ``Agent`` (its actor pi_L is the advice), a callable
``obs -> probabilities``, or, for discrete observations, a raw (S, A) array. With discrete
observations a set of advisors is evaluated once on every state and combined by Eq. 7
(``equations.combine_advisors``) into one (S, A) advice table.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator, Mapping
from typing import Any, Callable, Sequence, Union

import jax
import jax.numpy as jnp
import numpy as np

from . import equations
from .equations import check_finite_probabilities, check_sums_to_one
from .agent import Agent
from .config import check_positive

#: Eq. 7's rho when none is given (``learn``, ``advice_table``, ``multiadvisor train``). Below 1
#: so that advice never forbids an action: rho = 1 - d adds d to every action's probability
#: before normalising, a floor of about d / (1 + A d) per action. Tabular advisors give most
#: actions about 1e-37, and at rho = 1 an advised agent whose doors differ from its advisors'
#: can stay at the step limit for good (docs/advice-defaults.md measures the choice). rho = 1.0
#: stays available by asking for it.
DEFAULT_RHO = 0.99

Advisor = Union[Agent, Callable[[Any], Any], np.ndarray]


def advisor_probabilities(advisor: Advisor, obs: Any) -> np.ndarray:
    """One advisor's probabilities at one observation, as a float32 NumPy vector."""
    if isinstance(advisor, Agent):
        return advisor.action_probabilities(obs)
    if callable(advisor):
        return np.asarray(advisor(obs), np.float32)
    raise ValueError(f"an advisor must be an Agent or a callable obs -> probabilities; got {type(advisor).__name__}")


def check_advice(values: np.ndarray, what: str, shape: tuple[int, ...]) -> np.ndarray:
    """``values`` as float32 of ``shape``, finite, non-negative, no all-zero row (Eq. 7 would
    then divide 0 by 0 at rho = 1), each row summing to 1 (Eq. 7 averages distributions: a row
    of counts or scores would outweigh the other advisors); ValueError naming ``what`` otherwise."""
    values = np.asarray(values, np.float32)
    if values.shape != shape:
        raise ValueError(f"{what} has shape {values.shape}, expected {shape}")
    check_finite_probabilities(values, what)
    totals = values.sum(axis=-1)
    if np.any(totals <= 0.0):
        raise ValueError(f"{what} gives probability 0 to every action somewhere")
    if np.any(totals < np.finfo(np.float32).tiny):  # XLA's CPU code flushes these to 0: 0 / 0
        raise ValueError(f"{what} gives every action a probability below float32's smallest normal number "
                         f"({np.finfo(np.float32).tiny:.3g}) somewhere, which computes as 0")
    check_sums_to_one(totals, what)
    return values


def advice_table(
    advisors: Sequence[Advisor],
    rho: float = DEFAULT_RHO,
    num_observations: int | None = None,
    num_actions: int | None = None,
    names: Sequence[str] | None = None,
) -> jax.Array:
    """Eq. 7 over every state: the (S, A) advice table of ``advisors``.

    Each advisor is evaluated once on all S states: an ``Agent`` through its actor (one
    batched call), a callable on each index 0..S-1, an array as given. S and A come from
    ``num_observations``/``num_actions`` or from the first agent or array; callables alone
    need ``num_observations``. ValueError for no advisors, rho outside [0, 1], or advice of
    the wrong shape or not finite, non-negative probabilities, naming the advisor by its
    position or by ``names`` (one per advisor: a file, say).
    """
    check_advisor_sequence(advisors)
    advisors = list(advisors)
    if not advisors:
        raise ValueError("advice_table needs at least one advisor (an empty advisor list was given)")
    num_observations, num_actions = (None if n is None else check_positive(n, what)
                                     for n, what in ((num_observations, "num_observations"), (num_actions, "num_actions")))
    if isinstance(names, (str, bytes)):  # a string is a sequence of its letters, not one name each
        raise TypeError(f"names: one name per advisor, a list; got the string {names!r}")
    names = [f"advisor {k}" + (f" (an agent of the {a.family} family)" if isinstance(a, Agent) and a.family else "")
             for k, a in enumerate(advisors)] if names is None else list(names)
    if len(names) != len(advisors):
        raise ValueError(f"advice_table: {len(names)} names for {len(advisors)} advisors")
    is_function = [callable(a) and not isinstance(a, Agent) for a in advisors]
    tables = [
        None if function else advisor.advice_table() if isinstance(advisor, Agent) else np.asarray(advisor, np.float32)
        for advisor, function in zip(advisors, is_function)
    ]
    for name, t in zip(names, tables):
        if t is not None and t.ndim != 2:  # a stack of tables is one argument per advisor
            raise ValueError(f"{name}'s advice has shape {t.shape}; an advisor's table is (num_observations, "
                             "num_actions): pass a stack of tables as a list of them (list(stack))")
    known = [t for t in tables if t is not None]
    if num_observations is None:
        if not known:
            raise ValueError("advice_table needs num_observations to evaluate callable advisors")
        num_observations = known[0].shape[0]
    for k, function in enumerate(is_function):
        if function:
            tables[k] = np.stack([advisor_probabilities(advisors[k], s) for s in range(num_observations)])
    if num_actions is None:
        num_actions = (known or tables)[0].shape[-1]
    tables = [check_advice(t, f"{name}'s advice", (num_observations, num_actions)) for name, t in zip(names, tables)]
    return equations.combine_advisors(jnp.asarray(np.stack(tables)), rho)


def best_advisor(target_doors: Any, advisor_doors: Sequence[Any]) -> int:
    """Paper 5.3: the pool index whose door configuration is nearest the target's, by
    |i - i'| + |j - j'| in door index; ties go to the lower index."""
    from multiadvisor.envs.five_rooms import validate_doors

    if len(advisor_doors) == 0:
        raise ValueError("best_advisor needs at least one advisor (an empty advisor list was given)")
    i, j = validate_doors(target_doors)
    distances = [abs(i - a) + abs(j - b) for a, b in map(validate_doors, advisor_doors)]
    return int(np.argmin(distances))  # argmin returns the first minimum: the lower index


# Eq. 7 per step for vector observations; rho is static (it is validated where it is a number).
_combine_advisors = jax.jit(equations.combine_advisors, static_argnames="rho")


class AdviceSource:
    """Eq. 7 of a set of advisors at any observation (``source(obs)``: float32 (A,)).

    Index observations: ``table``, the (S, A) advice table computed once (``advice_table``).
    Vectors: ``table`` is None and the advisors are evaluated and combined at every call.
    The advisor count and rho are checked at construction."""

    def __init__(self, advisors: Sequence[Advisor], rho: float, index_inputs: bool, num_observations: int,
                 num_actions: int):
        self.rho, self.num_actions = rho, num_actions
        self.table, self.advisors = None, list(advisors)
        if index_inputs:
            self.table = np.asarray(advice_table(self.advisors, rho, num_observations, num_actions))
        else:
            equations.combine_advisors(np.ones((len(self.advisors), num_actions)), rho)  # Eq. 7's check of N, now

    def __call__(self, obs) -> np.ndarray:
        if self.table is not None:
            return self.table[obs]
        stacked = np.stack([advisor_probabilities(a, obs) for a in self.advisors])
        stacked = check_advice(stacked, "advisors' advice", (len(self.advisors), self.num_actions))
        return np.asarray(_combine_advisors(stacked, rho=self.rho))


def check_advisor_sequence(advisors) -> None:
    """TypeError for one advisor given where a sequence of them (or None) is expected, for a
    mapping, and for an entry that is no advisor (a path, None)."""
    if advisors is None:
        return
    if isinstance(advisors, (str, bytes, Agent)) or callable(advisors) or (
            len(getattr(advisors, "shape", ())) == 2):  # one (S, A) table, NumPy or JAX
        raise TypeError("advisors must be a sequence of advisors (Agents, callables obs -> probabilities, or "
                        f"advice tables), got one {type(advisors).__name__}: wrap it in a list")
    if isinstance(advisors, Mapping):
        raise TypeError("advisors must be a sequence of advisors, got a mapping: give a list of its values")
    if not isinstance(advisors, Iterator):  # a generator is read once, by its user
        for k, advisor in enumerate(advisors):
            check_advisor(advisor, f"advisor {k}")


def check_advisor(advisor, what: str) -> None:
    """TypeError unless ``advisor`` is an Agent, a callable or an array of numbers (a table)."""
    if isinstance(advisor, Agent) or callable(advisor):
        return
    try:
        kind = getattr(np.asarray(advisor) if isinstance(advisor, (list, tuple)) else advisor, "dtype", None)
    except ValueError:  # nested lists of several lengths
        kind = None
    if advisor is None or getattr(kind, "kind", "") not in tuple("biuf"):
        loads = " (multiadvisor.load_agent reads a checkpoint)" if isinstance(advisor, (str, os.PathLike)) else ""
        raise TypeError(f"{what} is {type(advisor).__name__} {advisor!r:.60}: an advisor is an Agent{loads}, a "
                        "callable obs -> probabilities or an (S, A) table of probabilities")


def warn_of_other_families(advisors, family: str, what: str, agent: Agent | None = None) -> None:
    """A warning when ``agent`` or agents among ``advisors`` were trained on another task family
    than the environment's (``family``: ``gym_spaces.task_of``'s, the name an agent trained
    there would record): their observations and actions have the same sizes (else the shapes
    are refused), not necessarily the same meaning. The command line refuses them
    (``Agent.check_task``)."""
    listed = [agent, *(advisors if isinstance(advisors, (list, tuple)) else ())]  # a generator is its user's to read
    others = sorted({a.family for a in listed if isinstance(a, Agent) and a.family != family})
    if others:
        warnings.warn(f"{what}: agents of other task families ({', '.join(others)}) advise on an environment "
                      f"of the {family} family; their observations and actions are of the same sizes, their meaning may differ",
                      UserWarning, stacklevel=3)


def advice_source(advisors: Sequence[Advisor], rho: float, index_inputs: bool, num_observations: int,
                  num_actions: int) -> AdviceSource:
    """``AdviceSource`` of ``advisors`` (a sequence: a single Agent, callable or table is a TypeError)."""
    check_advisor_sequence(advisors)
    return AdviceSource(advisors, rho, index_inputs, num_observations, num_actions)
