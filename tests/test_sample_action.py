"""The action draw (``train.sample_action``): the inverse of the cumulative sum at a uniform
draw, which never draws an action of probability exactly 0."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from multiadvisor.learner.train import invert_cumulative, sample_action


def _draw(u, policy):
    u = jnp.asarray(u, jnp.float32).reshape(-1, 1)
    policy = jnp.broadcast_to(jnp.asarray(policy, jnp.float32), (u.shape[0], len(policy)))
    return np.asarray(invert_cumulative(u, policy)).tolist()


def test_a_draw_of_zero_skips_leading_actions_of_probability_zero():
    assert _draw([0.0], [0.0, 0.0, 0.7, 0.3]) == [2]
    assert _draw([0.0], [0.0, 1.0, 0.0, 0.0]) == [1]
    assert _draw([0.0], [0.25, 0.25, 0.25, 0.25]) == [0]
    assert _draw([0.0], [1e-37, 1.0, 0.0, 0.0]) == [0]  # tiny but positive: still its action


def test_each_action_holds_its_share_of_the_unit_interval_by_hand():
    # cumulative 0.25, 0.5, 0.75, 1: action k takes u * total in (c_{k-1}, c_k]
    u = [0.1, 0.25, np.nextafter(np.float32(0.25), np.float32(1)), 0.5, 0.6, 0.75, 0.9, np.float32(1 - 2**-24)]
    assert _draw(u, [0.25] * 4) == [0, 0, 1, 1, 2, 2, 3, 3]
    # an unnormalised row is scaled by its total
    assert _draw([0.1, 0.3, 0.9], [1.0, 2.0, 0.0, 1.0]) == [0, 1, 3]


def test_no_draw_on_the_float32_grid_takes_an_action_of_probability_zero():
    grid = np.arange(2**16, dtype=np.float32) / 2**16  # 0 included
    for policy in ([0.0, 0.5, 0.0, 0.5], [0.0, 0.0, 0.0, 1.0], [0.3, 0.0, 0.7, 0.0]):
        drawn = set(_draw(grid, policy))
        assert drawn == {a for a, p in enumerate(policy) if p > 0}, policy


def test_every_draw_but_zero_keeps_the_action_of_the_plain_inverse():
    # the plain inverse, the first action with u * total < cumulative, on float32's whole grid
    grid = jnp.arange(2**23, dtype=jnp.float32)[:, None] / 2**23
    for policy in ([0.25] * 4, [0.1, 0.0, 0.6, 0.3], [1e-37, 1.0 - 1e-7, 1e-7, 0.0], [0.0, 0.5, 0.0, 0.5]):
        row = jnp.broadcast_to(jnp.asarray(policy, jnp.float32), (grid.shape[0], 4))
        cumulative = jnp.cumsum(row, axis=-1)
        plain = jnp.minimum(jnp.sum(cumulative < grid * cumulative[..., -1:], axis=-1), 3)
        differ = np.flatnonzero(np.asarray(invert_cumulative(grid, row) != plain))
        assert set(differ.tolist()) <= {0}, policy  # u = 0 only, and only where it met a zero
        assert (differ.size == 1) == (policy[0] == 0.0), policy


def test_a_row_without_mass_draws_its_last_action():
    assert _draw([0.0, 0.5], [0.0, 0.0, 0.0, 0.0]) == [3, 3]


def test_draws_follow_the_probabilities():
    policy = jnp.asarray([0.1, 0.0, 0.6, 0.3], jnp.float32)
    keys = jax.random.split(jax.random.key(0), 40_000)
    actions = np.asarray(jax.vmap(lambda k: sample_action(k, policy))(keys))
    shares = np.bincount(actions, minlength=4) / actions.size
    assert shares[1] == 0.0
    np.testing.assert_allclose(shares, [0.1, 0.0, 0.6, 0.3], atol=0.01)  # 4 binomial sd at n = 40 000 is 0.0098
