"""Table lookups and scatter-adds that, vmapped over agents, address the agents' tables as
one flat table (agent k's rows offset by k N).

``jax.vmap`` of ``table[index]`` or ``table.at[index].add(...)`` gives XLA a batched gather
or scatter whose (agent, row) index pairs its CPU backend builds by concatenation and walks
with two-dimensional bounds checks; one flat table with offset indices is the same
operation, element for element, and is cheaper (docs/performance.md, "What each step is made of"). The
values are identical: only the addressing changes, and agents' rows never collide.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import custom_batching


def _agent_offsets(axis_size: int, rows: int, index: jax.Array) -> jax.Array:
    return (jnp.arange(axis_size, dtype=index.dtype) * rows).reshape((axis_size,) + (1,) * (index.ndim - 1))


def _batched(x, batched: bool, axis_size: int):
    return x if batched else jnp.broadcast_to(x, (axis_size, *x.shape))


@custom_batching.custom_vmap
def gather_rows(table: jax.Array, index: jax.Array) -> jax.Array:
    """``table[index]``: rows of ``table`` (its leading axis) for an integer array of row
    indices, all in range."""
    return table[index]


@gather_rows.def_vmap
def _gather_rows_vmap(axis_size, in_batched, table, index):
    table_batched, index_batched = in_batched
    if not table_batched:
        return gather_rows(table, index), index_batched
    index = _batched(index, index_batched, axis_size)
    rows = table.shape[1]
    flat = table.reshape(axis_size * rows, *table.shape[2:])
    return gather_rows(flat, index + _agent_offsets(axis_size, rows, index)), True


@custom_batching.custom_vmap
def scatter_add_rows(table: jax.Array, index: jax.Array, updates: jax.Array) -> jax.Array:
    """``table.at[index].add(updates, mode="drop")`` for row indices in ``[0, len(table)]``:
    ``len(table)`` (or more) drops the update. Repeated indices add up, in index order."""
    return table.at[index].add(updates, mode="drop")


@scatter_add_rows.def_vmap
def _scatter_add_rows_vmap(axis_size, in_batched, table, index, updates):
    table_batched, index_batched, updates_batched = in_batched
    table = _batched(table, table_batched, axis_size)
    index = _batched(index, index_batched, axis_size)
    updates = _batched(updates, updates_batched, axis_size)
    rows = table.shape[1]
    # A dropped update must stay out of range of the flat table, not land in the next agent's.
    flat_index = jnp.where(index < rows, index + _agent_offsets(axis_size, rows, index), axis_size * rows)
    flat = scatter_add_rows(table.reshape(axis_size * rows, *table.shape[2:]), flat_index, updates)
    return flat.reshape(table.shape), True
