"""Replay buffer of (s, a, r, s', terminated, advice) as a fixed-size ring of arrays.

Two layouts, one interface (``buffer_add`` stores a ``Transitions``, ``buffer_sample``
returns one):

- **plain** (``buffer_init``): one array per field, the advice vector stored with each
  transition. Any observation (indices or vectors) and any advice.
- **indexed** (``buffer_init_indexed``): for index observations acted on with a fixed
  advice table pi_E(.|s), as in the fused loop. The advice an action was taken under is
  then ``advice_table[s]``, so it is looked up at sampling time instead of being stored,
  and (s, a, s', terminated) are packed as bit fields of one int32 beside the float32
  reward: 8 bytes a transition instead of 33. Same numbers as the plain layout. The
  buffer's footprint is what limits many vmapped agents on a CPU (at 20 000 transitions
  each, 64 agents' plain buffers are 42 MB, past the caches; docs/performance.md).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .flat import gather_rows


class Transitions(NamedTuple):
    """A batch (or the buffer's storage) of experience tuples, leading axis = transitions."""

    obs: jax.Array  # int32 (...,) indices, or float32 (..., D) vectors
    action: jax.Array  # int32
    reward: jax.Array  # float32
    next_obs: jax.Array
    terminated: jax.Array  # bool: V(s') = 0 only here; truncation bootstraps
    advice: jax.Array  # float32 (..., A): the advice vector the action was taken under


class PackedTransitions(NamedTuple):
    """The indexed layout's storage: ``code`` = s | a | s' | terminated as bit fields."""

    code: jax.Array  # int32
    reward: jax.Array  # float32


class ReplayBuffer(NamedTuple):
    data: Transitions | PackedTransitions
    insert: jax.Array  # int32: the next slot to write
    size: jax.Array  # int32: slots filled, at most capacity
    advice_table: jax.Array | None = None  # (S, A), indexed layout only


def _bits(n: int) -> int:
    """Bits that hold the values 0 .. n - 1."""
    return max(int(n - 1).bit_length(), 1)


def packable(num_observations: int, num_actions: int) -> bool:
    """Whether (s, a, s', terminated) fit the 31 value bits of an int32."""
    return 2 * _bits(num_observations) + _bits(num_actions) + 1 <= 31


def buffer_init(capacity: int, num_actions: int, obs_shape: tuple[int, ...] = (), obs_dtype=jnp.int32) -> ReplayBuffer:
    data = Transitions(
        obs=jnp.zeros((capacity, *obs_shape), obs_dtype),
        action=jnp.zeros(capacity, jnp.int32),
        reward=jnp.zeros(capacity, jnp.float32),
        next_obs=jnp.zeros((capacity, *obs_shape), obs_dtype),
        terminated=jnp.zeros(capacity, bool),
        advice=jnp.zeros((capacity, num_actions), jnp.float32),
    )
    return ReplayBuffer(data, jnp.int32(0), jnp.int32(0))


def buffer_init_indexed(capacity: int, advice_table: jax.Array) -> ReplayBuffer:
    """The indexed layout for index observations and a fixed advice table (S, A); transitions
    added must carry ``advice_table[obs]`` as their advice, as the fused loop's do (the
    advice field is not stored)."""
    num_observations, num_actions = advice_table.shape
    if not packable(num_observations, num_actions):
        raise ValueError(f"{num_observations} observations x {num_actions} actions do not fit the packed layout")
    data = PackedTransitions(jnp.zeros(capacity, jnp.int32), jnp.zeros(capacity, jnp.float32))
    return ReplayBuffer(data, jnp.int32(0), jnp.int32(0), jnp.asarray(advice_table, jnp.float32))


def _layout(advice_table: jax.Array) -> tuple[int, int]:
    """Bit widths of an observation and of an action for the table's (static) shape."""
    num_observations, num_actions = advice_table.shape
    return _bits(num_observations), _bits(num_actions)


def _pack(transition: Transitions, advice_table: jax.Array) -> PackedTransitions:
    obs_bits, action_bits = _layout(advice_table)
    code = jnp.asarray(transition.obs, jnp.int32)
    code = (code << action_bits) | jnp.asarray(transition.action, jnp.int32)
    code = (code << obs_bits) | jnp.asarray(transition.next_obs, jnp.int32)
    code = (code << 1) | jnp.asarray(transition.terminated, jnp.int32)
    return PackedTransitions(code, jnp.asarray(transition.reward, jnp.float32))


def _unpack(packed: PackedTransitions, advice_table: jax.Array) -> Transitions:
    obs_bits, action_bits = _layout(advice_table)
    code = packed.code
    terminated = (code & 1).astype(bool)
    code = code >> 1
    next_obs = code & ((1 << obs_bits) - 1)
    code = code >> obs_bits
    action = code & ((1 << action_bits) - 1)
    obs = code >> action_bits
    return Transitions(obs, action, packed.reward, next_obs, terminated, gather_rows(advice_table, obs))


def buffer_add(buffer: ReplayBuffer, transition: Transitions, active=True) -> ReplayBuffer:
    """Writes one transition at the ring's insert slot; an exact no-op when not ``active``."""
    capacity = buffer.data.reward.shape[0]
    slot = jnp.where(active, buffer.insert, capacity)  # out of range: dropped
    stored = transition if buffer.advice_table is None else _pack(transition, buffer.advice_table)
    data = jax.tree_util.tree_map(
        lambda store, value: store.at[slot].set(jnp.asarray(value, store.dtype), mode="drop"),
        buffer.data,
        stored,
    )
    advance = jnp.asarray(active, jnp.int32)
    return buffer._replace(
        data=data,
        insert=(buffer.insert + advance) % capacity,
        size=jnp.minimum(buffer.size + advance, capacity),
    )


def buffer_sample(buffer: ReplayBuffer, key: jax.Array, shape: tuple[int, ...]) -> Transitions:
    """Uniform sample (with replacement) of ``shape`` transitions among the filled slots.

    Indices are 32 random bits modulo the size: a bias below size / 2**32 (5e-6 for a full
    buffer of 20 000), for a third of ``jax.random.randint``'s cost on the CPU."""
    bits = jax.random.bits(key, shape, jnp.uint32)
    index = (bits % jnp.maximum(buffer.size, 1).astype(jnp.uint32)).astype(jnp.int32)
    picked = jax.tree_util.tree_map(lambda store: gather_rows(store, index), buffer.data)
    return picked if buffer.advice_table is None else _unpack(picked, buffer.advice_table)


def buffer_contents(buffer: ReplayBuffer) -> Transitions:
    """Every slot of the ring (filled or not) as ``Transitions``, whatever the layout (one
    buffer: ``jax.vmap`` it for a batch)."""
    return buffer.data if buffer.advice_table is None else _unpack(buffer.data, buffer.advice_table)
