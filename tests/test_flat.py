"""learner/flat.py: vmapped over agents, its lookups and scatter-adds address the agents'
tables as one flat table; the results must equal the plain per-agent operations."""

import jax
import jax.numpy as jnp
import numpy as np

from multiadvisor.learner.flat import gather_rows, scatter_add_rows

TABLES = jnp.arange(3 * 5 * 2, dtype=jnp.float32).reshape(3, 5, 2)  # 3 agents, 5 rows of 2
INDEX = jnp.array([[4, 0, 4], [1, 1, 2], [0, 3, 3]])


def test_vmapped_lookup_is_each_agent_s_own():
    got = jax.vmap(gather_rows)(TABLES, INDEX)
    np.testing.assert_array_equal(got, np.stack([np.asarray(TABLES[k])[np.asarray(INDEX[k])] for k in range(3)]))
    shared = jax.vmap(gather_rows, in_axes=(None, 0))(TABLES[1], INDEX)  # one table, batched indices
    np.testing.assert_array_equal(shared, np.asarray(TABLES[1])[np.asarray(INDEX)])


def test_vmapped_scatter_add_sums_repeats_and_drops_out_of_range_updates():
    updates = jnp.ones((3, 3, 2))
    index = INDEX.at[0, 1].set(5)  # agent 0's second update: out of range, dropped
    got = np.asarray(jax.vmap(scatter_add_rows)(TABLES, index, updates))
    want = np.asarray(TABLES).copy()
    for k in range(3):
        for i in range(3):
            if index[k, i] < 5:
                want[k, int(index[k, i])] += 1.0
    np.testing.assert_array_equal(got, want)
    assert got[1, 0, 0] == TABLES[1, 0, 0]  # the dropped update did not land in agent 1's row 0
    assert got[0, 4, 0] == TABLES[0, 4, 0] + 2.0  # repeated indices add up
    # An unbatched table is copied for each agent.
    one = np.asarray(jax.vmap(scatter_add_rows, in_axes=(None, 0, 0))(TABLES[2], index, updates))
    np.testing.assert_array_equal(one[1], np.asarray(scatter_add_rows(TABLES[2], index[1], updates[1])))
