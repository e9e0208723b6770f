"""A trained agent: its actor pi_L (what advising needs), optionally its critics, and where
it came from (door configuration, task family, seed, episodes).

``Agent.from_training`` wraps what a training loop returns; ``agent.save(path)`` and
``load_agent(path)`` go through the ``.npz`` format of ``checkpoint``. Agents are values:
nothing here changes one.
"""

from __future__ import annotations

import dataclasses
import functools
import numbers
import os
from typing import Any, Callable

import jax
import numpy as np

from . import checkpoint
from .bdpi import AgentState, Learner, init_agent, make_learner
from .config import BDPIConfig, check_seed
from .equations import check_finite_probabilities, check_sums_to_one


@functools.partial(jax.jit, static_argnums=0)
def _probabilities(actor, params, obs):
    """pi_L(.|obs) for a batch. One jitted function for every agent: the approximator is
    static (a hashable frozen dataclass), so equal learners share their compilations."""
    return actor.apply(params, obs)


def _state_template(learner: Learner) -> AgentState:
    """Shapes and dtypes of a fresh agent state, computed without running the init."""
    return jax.eval_shape(functools.partial(init_agent, learner), jax.random.PRNGKey(0))


@dataclasses.dataclass(frozen=True, eq=False)
class Agent:
    """A trained BDPI agent.

    ``state`` is the full ``AgentState`` after training; an agent loaded from a checkpoint
    saved without critics has ``state.critics`` and ``state.actor_opt`` set to None. For a
    ``Box`` observation space ``num_observations`` is the length of the observation vector.
    """

    config: BDPIConfig
    num_observations: int
    num_actions: int
    index_inputs: bool
    state: AgentState
    doors: tuple[int, int] | None = None
    family: str = "five_rooms"
    seed: int | None = None
    episodes: int | None = None
    member: int | None = None  # the task within its family (multiadvisor.families)

    @classmethod
    def from_training(
        cls,
        learner: Learner,
        agent_state: AgentState,
        doors: Any = None,
        seed: int | None = None,
        episodes: int | None = None,
        family: str = "five_rooms",
        member: int | None = None,
    ) -> "Agent":
        index_inputs = bool(getattr(learner.actor, "index_inputs", True))  # tabular: always indices
        expected = jax.tree_util.tree_map(lambda leaf: tuple(leaf.shape), _state_template(learner).actor)
        if jax.tree_util.tree_map(np.shape, agent_state.actor) != expected:
            raise ValueError(
                f"agent_state's actor does not have the shapes of this learner's ({expected}); "
                "a vmapped training result holds many agents: index one out first"
            )
        agent = cls(
            config=learner.config,
            num_observations=int(learner.num_observations),
            num_actions=int(learner.num_actions),
            index_inputs=index_inputs,
            state=agent_state,
            doors=_door_pair(doors),
            family=getattr(family, "name", family),  # a TaskFamily or its name
            seed=_integer(seed),
            episodes=_integer(episodes),
            member=_integer(member),
        )
        agent.check_provenance("Agent.from_training")  # what load_agent would refuse is refused now
        return agent

    @functools.cached_property
    def learner(self) -> Learner:
        return make_learner(self.config, self.num_observations, self.num_actions, self.index_inputs)

    @property
    def actor(self) -> Any:
        """The actor's parameters (a table, or a dict of network weights)."""
        return self.state.actor

    @property
    def has_critics(self) -> bool:
        return self.state.critics is not None

    def action_probabilities(self, obs: Any) -> np.ndarray:
        """pi_L(.|obs) as NumPy: (A,) for one observation, (B, A) for a batch.

        Index agents take an integer or a 1-D array of integers in range(num_observations);
        vector agents take a float vector (D,) or a batch (B, D).
        """
        obs = np.asarray(obs)
        if self.index_inputs:
            if obs.dtype.kind not in "iu" or obs.ndim > 1:
                raise ValueError(f"this agent takes observation indices (an integer or a 1-D integer array); got dtype {obs.dtype}, shape {obs.shape}")
            if obs.size and (obs.min() < 0 or obs.max() >= self.num_observations):
                raise ValueError(f"observation indices must lie in 0..{self.num_observations - 1}")
            single, batch = obs.ndim == 0, obs.reshape(-1).astype(np.int32)
        else:
            if obs.ndim not in (1, 2) or obs.shape[-1] != self.num_observations:
                raise ValueError(f"this agent takes float vectors of length {self.num_observations} (or a batch of them); got shape {obs.shape}")
            single, batch = obs.ndim == 1, obs.reshape(-1, self.num_observations).astype(np.float32)
            if not np.isfinite(batch).all():  # NaN would give NaN probabilities
                raise ValueError(f"observations must be finite; got {obs!r:.80}")
        probabilities = np.asarray(_probabilities(self.learner.actor, self.actor, batch))
        return probabilities[0] if single else probabilities

    def advice_table(self) -> np.ndarray:
        """pi_L on every observation index: the (num_observations, num_actions) table an
        advisor contributes to Eq. 7. Index (Discrete) agents only."""
        if not self.index_inputs:
            raise ValueError("advice_table needs an agent of a Discrete observation space; this one takes vectors")
        return self.action_probabilities(np.arange(self.num_observations))

    def check_task(self, family: Any, member: int | None = None) -> None:
        """ValueError unless this agent is one of ``family``'s (a ``TaskFamily`` or its name): of its name, on
        its Discrete observations and its numbers of observations and actions, and trained on
        ``member`` where both know the member; a family's name is looked up (``get_family``)."""
        if isinstance(family, str):
            from multiadvisor.families import get_family

            family = get_family(family)
        if not all(hasattr(family, name) for name in ("name", "num_observations", "num_actions")):
            raise TypeError(f"check_task takes a task family or its name, got {family!r}")
        own = self.member
        if own is None and self.doors is not None and self.family == family.name:  # its doors name its member
            try:
                own = family.member_from_doors(self.doors)
            except (NotImplementedError, ValueError):
                own = None
        fits = (self.index_inputs and self.family == family.name
                and (self.num_observations, self.num_actions) == (family.num_observations, family.num_actions)
                and (member is None or own is None or own == member))
        if not fits:
            want = f"the {family.name} family" + ("" if member is None else f", member {member}")
            inputs = "observations" if self.index_inputs else "inputs (vector observations)"
            have = (f"a {self.family} agent" + ("" if own is None else f" of member {own}")
                    + f" with {self.num_observations} {inputs}, {self.num_actions} actions")
            named = "" if self.family == family.name else f" (its family is {self.family!r}, not {family.name!r})"
            raise ValueError(f"not an agent of {want} ({family.num_observations} observations, "
                             f"{family.num_actions} actions): it is {have}{named}")

    def save(self, path: str | os.PathLike, include_critics: bool = False):
        """Write the agent to ``path`` (an ``.npz``, written atomically); a file already there
        is replaced, as ``numpy.savez`` does (``multiadvisor train`` refuses to replace anything
        but an agent of the same task).

        The actor is always saved; critics and optimiser states only with
        ``include_critics`` (a neural agent's 16 critic networks with their Adam states
        are about 40 MB, and advising needs none of it)."""
        if not isinstance(include_critics, (bool, np.bool_)):
            raise TypeError(f"include_critics must be True or False, got {include_critics!r}")
        if include_critics and not self.has_critics:
            raise ValueError("this agent has no critics to save (it was loaded without them)")
        if isinstance(path, str) and path.endswith(("/", os.sep)):
            raise ValueError(f"{path!r} names a folder; give the checkpoint's file name (e.g. {path}agent.npz)")
        self.check_provenance(f"{os.fspath(path)}: not saved")
        arrays = checkpoint.flatten(self.state.actor, "actor")
        if include_critics:
            arrays.update(checkpoint.flatten(self.state.critics, "critics"))
            arrays.update(checkpoint.flatten(self.state.actor_opt, "actor_opt"))
        meta = {**self._meta(), "includes_critics": bool(include_critics),
                "multiadvisor_version": checkpoint.package_version()}
        return checkpoint.write_checkpoint(path, self.config, meta, arrays)

    def _meta(self) -> dict:
        """Where the agent came from, as a checkpoint's meta_json holds it."""
        return {
            "doors": None if self.doors is None else list(self.doors),
            "family": self.family,
            "member": self.member,
            "seed": self.seed,
            "episodes": self.episodes,
            "num_observations": self.num_observations,
            "num_actions": self.num_actions,
            "index_inputs": self.index_inputs,
        }

    def check_provenance(self, where: str = "agent") -> None:
        """ValueError (prefixed with ``where``) where the agent's doors, family, member, seed or
        episodes are what ``load_agent`` refuses in a checkpoint, so that no agent is written
        that cannot be read back; a finite, non-negative actor table too."""
        _check_meta({**self._meta(), "includes_critics": False}, where, lambda name: name, noun="the agent")
        _check_actor(self.actor, self.config.backend, where)


def _door_pair(doors: Any) -> tuple | None:
    """``doors`` as a tuple of ints (None: none), or a ValueError for what is not a pair of
    integers (Python, NumPy or JAX)."""
    if doors is None:
        return None
    pair = [_integer(d) for d in doors] if not isinstance(doors, (str, bytes)) and hasattr(doors, "__len__") else None
    if pair is None or len(pair) != 2 or not all(isinstance(d, numbers.Integral) and not isinstance(d, bool) for d in pair):
        raise ValueError(f"doors must be a pair (i, j) of door indices, got {doors!r}")
    return tuple(pair)


def _integer(value: Any) -> Any:
    """An integer scalar of NumPy or JAX (0-d, integer dtype) as an int; anything else as it is
    (for the checks to name)."""
    if getattr(value, "ndim", None) == 0 and np.issubdtype(getattr(value, "dtype", np.float32), np.integer):
        return int(value)
    return value


def _meta_field(meta: dict, name: str, kinds: tuple[type, ...], where: Any, field: Callable[[str], str],
                optional: bool = False):
    if name not in meta:
        raise ValueError(f"{where}: checkpoint meta_json lacks {name!r}")
    value = meta[name]
    if value is None and optional:
        return None
    if not isinstance(value, kinds) or (bool not in kinds and isinstance(value, bool)):
        raise ValueError(f"{where}: {field(name)} is malformed: {value!r}")
    return value


def _check_doors(family: Any, doors: list[int], member: int | None, where, field: Callable[[str], str]) -> None:
    """A checkpoint's doors: its member's where it names one (``door_pair``), else doors the
    family knows (``member_from_doors``); a family without door configurations has none."""
    if member is not None:
        expected = family.door_pair(member)
        if expected is None:
            raise ValueError(f"{where}: {field('doors')} is set, but the {family.name} family "
                             "has no door configurations")
        if tuple(doors) != tuple(expected):
            raise ValueError(f"{where}: {field('doors')} {doors} disagrees with {field('member')} {member} "
                             f"(member {member} is doors {tuple(expected)})")
        return
    try:
        family.member_from_doors(doors)
    except NotImplementedError:
        raise ValueError(f"{where}: {field('doors')} is set, but the {family.name} family "
                         "has no door configurations") from None
    except ValueError as error:
        raise ValueError(f"{where}: {field('doors')}: {error}") from None


def _check_meta(meta: dict, where: Any, field: Callable[[str], str], noun: str = "checkpoint") -> dict:
    """An agent's provenance (a checkpoint's meta_json) checked, as a dict of its fields: the
    sizes, the family (where this process knows it: sizes, member and doors against it), seed
    and episodes. ``where`` prefixes each message, ``field(name)`` names a field in it and
    ``noun`` what declares the sizes."""
    from multiadvisor.families import family_names, get_family

    fields = {name: _meta_field(meta, name, kinds, where, field) for name, kinds in
              (("num_observations", (int,)), ("num_actions", (int,)), ("index_inputs", (bool,)),
               ("includes_critics", (bool,)))}
    doors = _meta_field(meta, "doors", (list,), where, field, optional=True)
    if doors is not None and not all(isinstance(d, int) and not isinstance(d, bool) for d in doors):
        raise ValueError(f"{where}: {field('doors')} is malformed: {doors!r}")
    num_observations, num_actions = fields["num_observations"], fields["num_actions"]
    if num_observations < 1 or num_actions < 1:
        raise ValueError(f"{where}: {noun} declares {num_observations} observations and {num_actions} actions")
    family = meta.get("family", "five_rooms")  # older checkpoints have no family: Five Rooms
    if not isinstance(family, str) or not family:
        raise ValueError(f"{where}: {field('family')} is malformed: {family!r}")
    # older checkpoints have no member: None
    member = _meta_field(meta, "member", (int,), where, field, optional=True) if "member" in meta else None
    if family in family_names():  # a family this process does not know is not checked
        known = get_family(family)
        # index inputs only: an agent trained on a family's environment behind a wrapper that
        # turns its cells into vectors is the family's, of its own input size
        if fields["index_inputs"] and (num_observations, num_actions) != (known.num_observations, known.num_actions):
            raise ValueError(f"{where}: {noun} of the {family} family declares {num_observations} observations and "
                             f"{num_actions} actions; the family has {known.num_observations} observations and "
                             f"{known.num_actions} actions")
        if member is not None:
            try:
                known.check_member(member)
            except ValueError as error:
                raise ValueError(f"{where}: {field('member')}: {error}") from None
        if doors is not None:
            _check_doors(known, [int(d) for d in doors], member, where, field)
    seed = _meta_field(meta, "seed", (int,), where, field, optional=True)
    if seed is not None:
        try:
            check_seed(seed, field("seed"))
        except ValueError as error:
            raise ValueError(f"{where}: {error}") from None
    episodes = _meta_field(meta, "episodes", (int,), where, field, optional=True)
    if episodes is not None and episodes < 1:
        raise ValueError(f"{where}: {field('episodes')} must be at least 1, got {episodes}")
    return {**fields, "doors": doors, "family": family, "member": member, "seed": seed, "episodes": episodes}


def _check_actor(actor: Any, backend: str, where: Any) -> None:
    """A tabular actor's table holds finite, non-negative probabilities, each row summing to 1; a
    network's weights are finite."""
    for leaf in jax.tree_util.tree_leaves(actor):
        if backend == "tabular":
            check_finite_probabilities(leaf, f"{where}: its actor")
            check_sums_to_one(np.asarray(leaf).sum(axis=-1), f"{where}: its actor")
        elif not np.all(np.isfinite(np.asarray(leaf))):
            raise ValueError(f"{where}: its actor's weights must be finite (not NaN or infinite)")


def load_agent(path: str | os.PathLike) -> Agent:
    """Read an agent written by ``Agent.save``; its critics come back when it was saved with
    them. ValueError naming the file and the problem for anything else (a member outside its
    family, where the family is registered, included)."""
    config, meta, arrays = checkpoint.read_checkpoint(path)
    fields = _check_meta(meta, path, lambda name: f"checkpoint meta_json field {name!r}")
    num_observations, num_actions, index_inputs, includes_critics = (
        fields[name] for name in ("num_observations", "num_actions", "index_inputs", "includes_critics"))
    doors, family, member, seed, episodes = (fields[name] for name in ("doors", "family", "member", "seed", "episodes"))
    try:
        learner = make_learner(config, num_observations, num_actions, index_inputs)
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None
    template = _state_template(learner)
    parts = {"actor": template.actor}
    if includes_critics:
        parts.update(critics=template.critics, actor_opt=template.actor_opt)
    expected = {name for prefix, tree in parts.items() for name, _ in checkpoint.leaf_paths(tree, prefix)}
    unexpected = sorted(set(arrays) - expected)
    if unexpected:
        raise ValueError(f"{path}: checkpoint holds unexpected arrays {unexpected[:5]}")
    if config.backend == "neural" and not config.network_biases:  # the biases its training held at 0
        moved = sorted(name for name, array in arrays.items() if name.rsplit("/", 1)[-1] in ("b1", "b2") and np.any(array))
        if moved:
            raise ValueError(f"{path}: the checkpoint's config has network_biases = false, yet its {moved[0]} "
                             "is not 0: it is not what training without biases writes")
    loaded = {prefix: checkpoint.unflatten(tree, prefix, arrays, path) for prefix, tree in parts.items()}
    _check_actor(loaded["actor"], config.backend, path)
    state = AgentState(critics=loaded.get("critics"), actor=loaded["actor"], actor_opt=loaded.get("actor_opt"))
    return Agent(
        config=config,
        num_observations=num_observations,
        num_actions=num_actions,
        index_inputs=index_inputs,
        state=state,
        doors=None if doors is None else tuple(int(d) for d in doors),
        family=family,
        seed=seed,
        episodes=episodes,
        member=member,
    )
