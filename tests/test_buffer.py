"""The replay buffer's two layouts (buffer.py) hold and return the same transitions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from multiadvisor.learner.buffer import (
    Transitions,
    buffer_add,
    buffer_contents,
    buffer_init,
    buffer_init_indexed,
    buffer_sample,
    packable,
)

S, A = 812, 4


def _transitions(n, seed=0):
    rng = np.random.default_rng(seed)
    obs = rng.integers(S, size=n)
    obs[:3] = (0, S - 1, 5)  # the extremes of every bit field
    action = rng.integers(A, size=n)
    action[:3] = (A - 1, 0, 2)
    next_obs = rng.integers(S, size=n)
    next_obs[:3] = (S - 1, 0, 5)
    terminated = rng.random(n) < 0.3
    terminated[:3] = (True, False, True)
    reward = rng.normal(size=n).astype(np.float32)
    return obs, action, reward, next_obs, terminated


@pytest.fixture(scope="module")
def table():
    t = np.random.default_rng(1).random((S, A)).astype(np.float32)
    return jnp.asarray(t / t.sum(-1, keepdims=True))


def _fill(buffer, table, data):
    add = jax.jit(buffer_add)
    for o, a, r, n, d in zip(*data):
        buffer = add(buffer, Transitions(o, a, r, n, d, table[o]))
    return buffer


def test_indexed_layout_samples_what_the_plain_layout_samples(table):
    data = _transitions(40)
    plain = _fill(buffer_init(64, A), table, data)
    indexed = _fill(buffer_init_indexed(64, table), table, data)
    assert indexed.data.code.dtype == jnp.int32 and indexed.data.code.shape == (64,)
    key = jax.random.key(3)
    got, want = buffer_sample(indexed, key, (2, 50)), buffer_sample(plain, key, (2, 50))
    for g, w in zip(got, want):
        assert g.shape == w.shape
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w))
    stored = buffer_contents(indexed)
    np.testing.assert_array_equal(np.asarray(stored.obs[:40]), data[0])
    np.testing.assert_array_equal(np.asarray(stored.action[:40]), data[1])
    np.testing.assert_array_equal(np.asarray(stored.reward[:40]), data[2])
    np.testing.assert_array_equal(np.asarray(stored.next_obs[:40]), data[3])
    np.testing.assert_array_equal(np.asarray(stored.terminated[:40]), data[4])
    np.testing.assert_array_equal(np.asarray(stored.advice[:40]), np.asarray(table)[data[0]])


def test_the_ring_keeps_the_latest_and_an_inactive_add_writes_nothing(table):
    data = _transitions(7)
    buffer = _fill(buffer_init_indexed(5, table), table, data)
    assert int(buffer.size) == 5 and int(buffer.insert) == 2
    stored = buffer_contents(buffer)
    # slots 0, 1 hold transitions 5, 6; slots 2-4 hold 2-4
    np.testing.assert_array_equal(np.asarray(stored.obs), data[0][[5, 6, 2, 3, 4]])
    skipped = buffer_add(buffer, Transitions(9, 1, 0.5, 9, False, table[9]), active=False)
    for got, want in zip(jax.tree_util.tree_leaves(skipped), jax.tree_util.tree_leaves(buffer)):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


def test_sizes_past_the_packed_fields_are_refused():
    assert packable(812, 4) and packable(2**14, 4)
    assert not packable(2**14 + 1, 4)
    with pytest.raises(ValueError, match="16385 observations x 4 actions"):
        buffer_init_indexed(8, jnp.zeros((2**14 + 1, 4)))
