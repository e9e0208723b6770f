"""The fused training loop: environment, acting with advice (Eq. 4) and learning, in JAX.

``make_trainer(config, num_episodes, env=None, correction=True, chunk_steps=500)`` builds a
``Trainer`` for the environment ``env`` (a ``multiadvisor.envs.jax_env.JaxEnv``; Five Rooms
when None) whose ``train(key, env_params, advice_table)`` is pure: the whole run is a
``lax.while_loop`` over chunks of ``lax.scan`` steps, so ``jax.vmap(trainer.train)`` trains
many agents (different keys, door configurations and advice tables) in one compiled call.
``run_chunk_batch`` is one chunk of a batch of agents, split over devices and groups;
``learner.drive`` runs it chunk by chunk (``Trainer.train_batch``, the study runner,
``multiadvisor train``), with progress, shrinking batches and checkpoints.

An agent that has finished its episodes stops changing (all its writes are dropped), so a
batch of tabular agents gives the same results as each agent alone; neural agents give the
same results in any batch computed at the fixed shape (``Trainer.run_chunk_batch``).
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from multiadvisor.envs.jax_env import JaxEnv  # noqa: F401 (also re-exported here)

from . import equations
from .bdpi import AgentState, Learner, init_agent, learn_step, make_learner
from .buffer import ReplayBuffer, Transitions, buffer_add, buffer_init, buffer_init_indexed, packable
from .config import BDPIConfig, check_flag, check_positive
from .episodes import EpisodeLog, empty_log, step_counts


def five_rooms_env() -> JaxEnv:
    """Five Rooms' functional core (the default environment of ``make_trainer``)."""
    from multiadvisor.envs import five_rooms

    return five_rooms.jax_env()


class Counters(NamedTuple):
    env_steps: jax.Array
    episode: jax.Array
    ep_return: jax.Array
    ep_length: jax.Array
    ep_bumps: jax.Array
    ep_fallbacks: jax.Array
    ep_correction_fallbacks: jax.Array


class Carry(NamedTuple):
    agent: AgentState
    buffer: ReplayBuffer
    env_state: Any
    obs: jax.Array
    key: jax.Array
    counters: Counters
    log: EpisodeLog
    env_params: Any
    advice_table: jax.Array


def sample_action(key: jax.Array, policy: jax.Array) -> jax.Array:
    """One draw from a categorical distribution given as probabilities (last axis); an
    action of probability exactly 0 is never drawn."""
    u = jax.random.uniform(key, policy.shape[:-1] + (1,), policy.dtype)
    return invert_cumulative(u, policy)


def invert_cumulative(u: jax.Array, policy: jax.Array) -> jax.Array:
    """The action whose share of the cumulative sum holds ``u`` (in [0, 1), one per row, last
    axis of size 1): the first with u * total < cumulative. A draw of u = 0 (2^-23 of
    float32 draws) is raised to the smallest normal number, so that it skips actions of
    probability 0 before the first positive one instead of taking the first action. Every
    other draw of a row whose total is above about 1e-31 (a distribution's is 1) lies above
    that number and keeps its action; a row without mass draws its last action."""
    cumulative = jnp.cumsum(policy, axis=-1)
    threshold = jnp.maximum(u * cumulative[..., -1:], jnp.finfo(policy.dtype).tiny)
    action = jnp.sum(cumulative < threshold, axis=-1)
    return jnp.minimum(action, policy.shape[-1] - 1).astype(jnp.int32)


@dataclasses.dataclass(frozen=True)
class Trainer:
    learner: Learner
    env: JaxEnv
    num_episodes: int
    correction: bool = True
    chunk_steps: int = 500

    # -- pieces -------------------------------------------------------------------------
    def init(self, key: jax.Array, env_params, advice_table: jax.Array) -> Carry:
        self.env.check_params(env_params)
        k_agent, k_reset, key = jax.random.split(key, 3)
        obs, env_state = self.env.reset(k_reset, env_params)
        cfg = self.learner.config
        zero = jnp.int32(0)
        advice_table = jnp.asarray(advice_table, jnp.float32)
        expected = (self.env.num_observations, self.env.num_actions)
        if advice_table.shape != expected:
            raise ValueError(f"advice_table has shape {advice_table.shape}; this environment needs {expected}")
        if not isinstance(advice_table, jax.core.Tracer):  # given as values, not traced by jit or vmap
            equations.check_finite_probabilities(advice_table, "advice_table")
        if packable(self.env.num_observations, self.env.num_actions):  # the advice is advice_table[s]
            buffer = buffer_init_indexed(cfg.buffer_size, advice_table)
        else:
            buffer = buffer_init(cfg.buffer_size, self.env.num_actions)
        return Carry(
            agent=init_agent(self.learner, k_agent),
            buffer=buffer,
            env_state=env_state,
            obs=obs,
            key=key,
            counters=Counters(zero, zero, jnp.float32(0.0), zero, zero, zero, zero),
            log=empty_log(self.num_episodes, jnp),
            env_params=env_params,
            advice_table=advice_table,
        )

    def step(self, carry: Carry) -> Carry:
        """One environment step: act with Eq. 4, store, learn, book-keep, reset at episode end."""
        learner, env, c = self.learner, self.env, carry.counters
        active = c.episode < self.num_episodes
        key, k_act, k_env, k_reset, k_learn = jax.random.split(carry.key, 5)

        advice = carry.advice_table[carry.obs]
        pi_learned = learner.actor_probabilities(carry.agent, carry.obs[None])[0]
        policy, fell_back = equations.shape_policy_safe(pi_learned, advice)
        action = sample_action(k_act, policy)
        next_obs, env_state, reward, terminated, truncated = env.step(
            k_env, carry.env_state, action, carry.env_params
        )
        ends = terminated | truncated if learner.config.truncation == "terminal" else terminated  # V(s') = 0
        buffer = buffer_add(carry.buffer, Transitions(carry.obs, action, reward, next_obs, ends, advice), active)
        can_learn = active & (buffer.size >= learner.config.batch_size)
        agent, correction_fallbacks = learn_step(learner, carry.agent, buffer, k_learn, can_learn, self.correction)

        # Episode book-keeping; a finished agent's counters stay frozen.
        live = active.astype(jnp.int32)
        ep_return = c.ep_return + jnp.where(active, reward, 0.0)
        ep_length = c.ep_length + live
        counts = step_counts(carry.obs, next_obs, terminated, fell_back)
        ep_bumps = c.ep_bumps + live * counts.bumps
        ep_fallbacks = c.ep_fallbacks + live * counts.fallbacks
        ep_corr = c.ep_correction_fallbacks + correction_fallbacks
        env_steps = c.env_steps + live
        done = terminated | truncated
        slot = jnp.where(active & done, c.episode, self.num_episodes)  # out of range: dropped
        log = EpisodeLog(
            carry.log.returns.at[slot].set(ep_return, mode="drop"),
            carry.log.lengths.at[slot].set(ep_length, mode="drop"),
            carry.log.env_steps.at[slot].set(env_steps, mode="drop"),
            carry.log.bumps.at[slot].set(ep_bumps, mode="drop"),
            carry.log.fallbacks.at[slot].set(ep_fallbacks, mode="drop"),
            carry.log.correction_fallbacks.at[slot].set(ep_corr, mode="drop"),
        )
        restart = done & active
        keep = lambda x: jnp.where(restart, jnp.zeros_like(x), x)  # noqa: E731
        counters = Counters(
            env_steps,
            c.episode + restart.astype(jnp.int32),
            keep(ep_return),
            keep(ep_length),
            keep(ep_bumps),
            keep(ep_fallbacks),
            keep(ep_corr),
        )
        reset_obs, reset_state = env.reset(k_reset, carry.env_params)
        env_state = jax.tree_util.tree_map(lambda r, s: jnp.where(done, r, s), reset_state, env_state)
        obs = jnp.where(done, reset_obs, next_obs)
        return carry._replace(agent=agent, buffer=buffer, env_state=env_state, obs=obs, key=key, counters=counters, log=log)

    def run_chunk(self, carry: Carry) -> Carry:
        """``chunk_steps`` environment steps in one ``lax.scan``.

        With an odd number of critic iterations every learning step leaves Q^A and Q^B
        swapped, so a loop of single steps copies every critic array at each step to put
        the carry back in place; two steps per loop iteration swap twice, in place (the
        same numbers; 1.1-1.3x for the suite's smallest neural configuration)."""
        unroll = 2 if self.learner.config.critic_iterations % 2 else 1
        return jax.lax.scan(lambda c, _: (self.step(c), None), carry, None, length=self.chunk_steps,
                            unroll=unroll)[0]

    def finished(self, carry: Carry) -> jax.Array:
        return carry.counters.episode >= self.num_episodes

    @staticmethod
    def result(carry: Carry) -> tuple[AgentState, EpisodeLog]:
        return carry.agent, carry.log

    # -- many agents ---------------------------------------------------------------------
    @property
    def fixed_shape(self) -> bool:
        """Whether a batch is computed at one fixed shape (``run_chunk_batch``): on the neural
        backend matmul roundings change with the vmap width and the device split, so an agent's
        numbers would depend on its batch-mates; the tables' numbers do not."""
        return self.learner.config.backend != "tabular"

    def resolve_shape(self, group: int | None, devices: int | None) -> tuple[int | None, int | None]:
        """(group, devices) of ``run_chunk_batch`` for a driver's compile cache: at the fixed
        shape (neural) the defaults are read now, so a compiled chunk is keyed on its shape;
        otherwise as given (None: read when the chunk is traced)."""
        if not self.fixed_shape:
            return group, devices
        return (default_group(fixed_shape=True) if group is None else group,
                default_devices() if devices is None else devices)

    def batch_unit(self, group: int | None = None, devices: int | None = None) -> int:
        """The multiple of agents a batch is padded to: ``devices x width`` at the fixed shape
        (neural), 1 otherwise (``None``: the defaults)."""
        if not self.fixed_shape:
            return 1
        group, devices = self.resolve_shape(group, devices)
        return devices * fixed_width(group)

    def even_width(self, size: int, group: int | None = None, devices: int | None = None) -> int:
        """The smallest batch width of at least ``size`` agents that ``run_chunk_batch`` splits
        over its devices without padding inside the compiled chunk (padding there and dropping
        the copies compiles to steps across the devices, which drive.py keeps out): a multiple
        of ``batch_unit`` at the fixed shape; for tables a multiple of the devices the batch is
        split over (one agent alone runs on one device)."""
        if self.fixed_shape:
            unit = self.batch_unit(group, devices)
        else:
            unit = max(1, min(default_devices() if devices is None else devices, size))
        return -(-size // unit) * unit

    def run_chunk_batch(self, carry: Carry, group: int | None = None, devices: int | None = None) -> Carry:
        """``run_chunk`` for a batch of agents (leading axis of every leaf).

        The batch is split over ``devices`` devices (``shard_map``; ``None``:
        ``default_devices()``), and on each device vmapped in groups of at most ``group``
        agents that run one after another (``lax.map``; ``None``: ``default_group()``). On a
        CPU a group's tables and buffers stay in the caches for its whole chunk, where one
        vmapped batch of 64 sweeps 25 MB every step, and one device per core runs the cores'
        shares side by side: together 2.4-3.7x one vmap's agent-steps/s on the 2-core CPUs
        measured (docs/performance.md).

        Tabular backend: splits and groups are of equal width, a batch that does not split
        evenly is padded with copies of its last agent (computed and dropped), and a batch
        smaller than ``devices`` uses fewer devices; the numbers are those of one vmap, bit
        for bit. Neural backend (``fixed_shape``): the split and the vmap width change float
        roundings, so every batch, even of one agent, is split over all ``devices`` and
        vmapped in groups of exactly ``fixed_width(group)`` agents, padded to a multiple of
        ``batch_unit`` with copies of its last agent; an agent's numbers then do not depend on
        the batch it is in (one agent alone costs ``batch_unit`` agents)."""
        if devices is not None and not 1 <= devices <= jax.local_device_count():
            raise ValueError(f"devices={devices}: JAX has {jax.local_device_count()} local devices")
        size = _num_agents(carry)
        if devices is None and size > 1:
            _hint_use_all_cores()
        if self.fixed_shape:
            return self._run_fixed(carry, *self.resolve_shape(group, devices))
        devices = min(default_devices() if devices is None else devices, size)
        if devices <= 1:
            return self._run_groups(carry, group)
        run = _on_devices(lambda c: self._run_groups(c, group), devices)
        share = -(-size // devices)
        out = run(_pad(carry, share * devices))
        return out if share * devices == size else jax.tree_util.tree_map(lambda x: x[:size], out)

    def _run_fixed(self, carry: Carry, group: int, devices: int) -> Carry:
        """``run_chunk_batch`` at the fixed shape: ``devices`` devices, groups of exactly
        ``fixed_width(group)`` agents on each."""
        size, width = _num_agents(carry), fixed_width(group)
        total = -(-size // (devices * width)) * devices * width

        def on_device(c: Carry) -> Carry:  # always lax.map over vmaps of ``width``, even for one group
            n = _num_agents(c)
            split = jax.tree_util.tree_map(lambda x: x.reshape(n // width, width, *x.shape[1:]), c)
            out = jax.lax.map(jax.vmap(self.run_chunk), split)
            return jax.tree_util.tree_map(lambda x: x.reshape(n, *x.shape[2:]), out)

        run = on_device if devices == 1 else _on_devices(on_device, devices)
        out = run(_pad(carry, total))
        return out if total == size else jax.tree_util.tree_map(lambda x: x[:size], out)

    def _run_groups(self, carry: Carry, group: int | None) -> Carry:
        """``run_chunk`` for a batch on one device, vmapped in groups (``run_chunk_batch``)."""
        size = _num_agents(carry)
        groups, width = _group_shape(size, default_group() if group is None else group)
        if width == 1:  # each agent alone: a vmap of one agent compiles to other roundings
            return jax.lax.map(self.run_chunk, carry)
        if groups == 1:
            return jax.vmap(self.run_chunk)(carry)
        split = jax.tree_util.tree_map(lambda x: x.reshape(groups, width, *x.shape[1:]), _pad(carry, groups * width))
        out = jax.lax.map(jax.vmap(self.run_chunk), split)
        return jax.tree_util.tree_map(lambda x: x.reshape(groups * width, *x.shape[2:])[:size], out)

    def train_batch(self, keys: jax.Array, env_params, advice_tables: jax.Array, group: int | None = None,
                    devices: int | None = None) -> tuple[AgentState, EpisodeLog]:
        """``train`` for a batch of agents (one key, parameter set and advice table each),
        split and grouped as in ``run_chunk_batch`` and driven chunk by chunk by
        ``drive.drive`` (not traceable: call it, do not jit it): on the tabular backend the
        same results as ``jax.vmap(train)``; on the neural one those of the fixed shape,
        whatever the batch (padded once to a multiple of ``batch_unit``)."""
        from .drive import drive, stack

        return stack(drive(self, keys, env_params, advice_tables, group=group, devices=devices))

    # -- the pure whole run -------------------------------------------------------------
    def train(self, key: jax.Array, env_params, advice_table: jax.Array) -> tuple[AgentState, EpisodeLog]:
        carry = jax.lax.while_loop(
            lambda c: ~self.finished(c), self.run_chunk, self.init(key, env_params, advice_table)
        )
        return self.result(carry)


def _num_agents(carry: Carry) -> int:
    return jax.tree_util.tree_leaves(carry.counters)[0].shape[0]


def _on_devices(fn: Callable, devices: int) -> Callable:
    """``fn`` on shares of the batch split over the first ``devices`` devices (``shard_map``)."""
    from jax.sharding import Mesh, PartitionSpec

    mesh = Mesh(np.array(jax.devices()[:devices]), ("agents",))
    spec = PartitionSpec("agents")
    return jax.shard_map(fn, mesh=mesh, in_specs=spec, out_specs=spec)


def _pad(carry: Carry, size: int) -> Carry:
    """The batch padded to ``size`` agents with copies of its last one."""
    pad = size - _num_agents(carry)
    if not pad:
        return carry
    return jax.tree_util.tree_map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)]), carry)


def _int_setting(name: str, minimum: int, meaning: str) -> int | None:
    """The integer environment variable ``name`` (None if unset); ValueError if it is not an
    integer of at least ``minimum``."""
    value = os.environ.get(name)
    if value is None:
        return None
    try:
        number = int(value)
    except ValueError:
        number = None
    if number is None or number < minimum:
        raise ValueError(f"{name} must be {meaning}, got {value!r}")
    return number


def default_devices() -> int:
    """Devices a batch of agents is split over: ``MULTIADVISOR_DEVICES`` if set, else every
    local device of the default backend (on a CPU, one per core where the process opted in:
    ``multiadvisor.use_all_cores()``, which the command line does)."""
    devices = _int_setting("MULTIADVISOR_DEVICES", 1, "a positive integer")
    if devices is None:
        return jax.local_device_count()
    if devices > jax.local_device_count():
        raise ValueError(
            f"MULTIADVISOR_DEVICES={devices}, but JAX has {jax.local_device_count()} local devices "
            "(on a CPU: call multiadvisor.use_all_cores() before JAX starts, or set "
            "XLA_FLAGS=--xla_force_host_platform_device_count=N)"
        )
    return devices


_HINTED = False


def _hint_use_all_cores() -> None:
    """Says once per process that a batch runs on one CPU device while more cores are usable
    (the package leaves XLA_FLAGS alone unless asked: ``multiadvisor.use_all_cores()``)."""
    global _HINTED
    if _HINTED or "MULTIADVISOR_DEVICES" in os.environ or jax.default_backend() != "cpu":
        return
    from .._xla import usable_cores

    cores = usable_cores()
    if jax.local_device_count() == 1 and cores > 1:
        _HINTED = True
        warnings.warn(
            f"a batch of agents runs on one XLA CPU device while {cores} cores are usable: call "
            "multiadvisor.use_all_cores() before JAX starts (or set MULTIADVISOR_USE_ALL_CORES=1) to "
            "split it over the cores (docs/performance.md); MULTIADVISOR_DEVICES=1 silences this",
            RuntimeWarning,
            stacklevel=3,
        )


# Agents per vmapped group on a CPU. Tables: one agent at a time, its tables and buffer
# (394 KB) in the caches for a whole chunk; a step of random lookups gains nothing from a vmap
# over agents: groups of 1 are 1.02-1.15x groups of 4 on the AMD EPYC Zen 2 and Zen 5, on one
# device or two, and groups of 2 were 1.24x groups of 4 on the Intel Xeon (docs/performance.md,
# "Groups"). Networks: the fixed shape's width, which sets their roundings; 4 makes the
# smallest batch 8 agents on 2 cores (docs/performance.md, "The fixed shape's width").
DEFAULT_CPU_GROUP = 1
NEURAL_CPU_WIDTH = 4


def default_group(fixed_shape: bool = False) -> int:
    """Agents per vmapped group: ``MULTIADVISOR_AGENT_GROUP`` if set, else on a CPU 1 for the
    tables and 4 at the neural backend's fixed shape (``fixed_shape``); on an accelerator
    one vmap over the whole batch (0 = no grouping)."""
    group = _int_setting("MULTIADVISOR_AGENT_GROUP", 0, "0 (no grouping) or a positive integer")
    if group is not None:
        return group
    if jax.default_backend() != "cpu":
        return 0
    return NEURAL_CPU_WIDTH if fixed_shape else DEFAULT_CPU_GROUP


FIXED_VMAP_WIDTH = 64  # the neural fixed shape's width where the group is 0 (one vmap: accelerators)


def fixed_width(group: int) -> int:
    """Agents per vmap at the neural backend's fixed shape: ``group``, or ``FIXED_VMAP_WIDTH``
    where it is 0 (the width must not follow the batch)."""
    return group if group > 0 else FIXED_VMAP_WIDTH


def _group_shape(size: int, group: int) -> tuple[int, int]:
    """(groups, width): the fewest groups of at most ``group`` agents that hold ``size``, all
    of one width (one group when ``group`` is 0)."""
    if group <= 0 or group >= size:
        return 1, size
    groups = -(-size // group)
    return groups, -(-size // groups)


def make_trainer(
    config: BDPIConfig,
    num_episodes: int,
    env: JaxEnv | None = None,
    correction: bool = True,
    chunk_steps: int = 500,
) -> Trainer:
    if not isinstance(config, BDPIConfig):
        raise TypeError(f"config must be a BDPIConfig, got {type(config).__name__}")
    num_episodes, chunk_steps = check_positive(num_episodes, "num_episodes"), check_positive(chunk_steps, "chunk_steps")
    correction = check_flag(correction, "correction")
    env = env if env is not None else five_rooms_env()
    if not isinstance(env, JaxEnv):
        hint = (" (a task family: give its jax_env())" if callable(getattr(env, "jax_env", None))
                else " (a family by name: get_family(name).jax_env())" if isinstance(env, str) else "")
        raise TypeError(f"env must be a JaxEnv, got {type(env).__name__}{hint}")
    learner = make_learner(config, env.num_observations, env.num_actions)
    return Trainer(learner, env, num_episodes, correction, chunk_steps)  # ints: check_positive


def make_train(
    config: BDPIConfig,
    num_episodes: int,
    env: JaxEnv | None = None,
    correction: bool = True,
    chunk_steps: int = 500,
) -> Callable:
    """A pure ``train(key, env_params, advice_table) -> (agent, episode_log)``; vmap it."""
    return make_trainer(config, num_episodes, env, correction, chunk_steps).train


def uniform_advice(num_observations: int, num_actions: int) -> jax.Array:
    """No advice: pi_E uniform, which reduces Eq. 4 to pi_L (plain BDPI)."""
    return jnp.full((num_observations, num_actions), 1.0 / num_actions, jnp.float32)
