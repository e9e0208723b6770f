"""One tabular BDPI learning step (``bdpi.learn_step``) against a hand computation in NumPy:
the swap of Q^A and Q^B before each Clipped-DQN iteration (Eq. 1), the mean target where a
state-action pair repeats in a batch, the actor's updates in turn per critic (Eq. 2) with and
without Eq. 6's correction, each target row renormalised before it is written."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from multiadvisor.learner.bdpi import init_agent, learn_step, make_learner
from multiadvisor.learner.buffer import Transitions, buffer_add, buffer_init, buffer_sample
from multiadvisor.learner.config import BDPIConfig

S, A = 5, 3
CONFIG = BDPIConfig(num_critics=2, critic_iterations=2, batch_size=6, buffer_size=8, critic_lr=0.5, actor_lr=0.3,
                    discount=0.9, tabular_init_scale=1.0)
# (s, a, r, s', terminated, advice): the first two share (s, a) with different targets
DATA = [
    (0, 1, 1.0, 2, False, (0.2, 0.5, 0.3)),
    (0, 1, -2.0, 3, False, (0.2, 0.5, 0.3)),
    (2, 0, 0.5, 4, True, (0.6, 0.3, 0.1)),
    (3, 2, 0.0, 0, False, (0.1, 0.1, 0.8)),
]


def _buffer():
    buffer = buffer_init(CONFIG.buffer_size, A)
    for s, a, r, n, d, advice in DATA:
        buffer = buffer_add(buffer, Transitions(jnp.int32(s), jnp.int32(a), jnp.float32(r), jnp.int32(n),
                                                jnp.bool_(d), jnp.asarray(advice, jnp.float32)))
    return buffer


def _mean_write(table, keys, values):
    """Each distinct key gets the mean of its values; the other entries stay."""
    out = table.copy()
    for k in set(keys):
        out[k] = np.mean([v for kk, v in zip(keys, values) if kk == k], axis=0)
    return out


def _by_hand(q_a, q_b, actor, batch, correction):
    cfg = CONFIG
    q_a, q_b, actor = np.array(q_a, np.float64), np.array(q_b, np.float64), np.array(actor, np.float64)
    obs, action, reward, next_obs, terminated, advice = (np.asarray(x) for x in batch)
    for c in range(cfg.num_critics):
        qa, qb = q_a[c], q_b[c]
        for _ in range(cfg.critic_iterations):
            qa, qb = qb, qa  # swap before each iteration
            targets = []
            for i in range(cfg.batch_size):
                s, a, r, n = obs[c, i], action[c, i], reward[c, i], next_obs[c, i]
                best = int(np.argmax(qa[n]))  # first maximum
                value = 0.0 if terminated[c, i] else min(qa[n, best], qb[n, best])
                targets.append(qa[s, a] + cfg.critic_lr * (r + cfg.discount * value - qa[s, a]))
            qa = _mean_write(qa, [(obs[c, i], action[c, i]) for i in range(cfg.batch_size)], targets)
        q_a[c], q_b[c] = qa, qb
    for c in range(cfg.num_critics):  # one actor update per critic, in turn
        rows = []
        for i in range(cfg.batch_size):
            s = obs[c, i]
            greedy = np.eye(A)[int(np.argmax(q_a[c, s]))]
            pi = actor[s]
            if correction:
                agreement = pi @ advice[c, i]
                greedy = greedy * agreement / (advice[c, i] + cfg.correction_eps)
            target = (1 - cfg.actor_lr) * pi + cfg.actor_lr * greedy
            rows.append(target / target.sum())
        actor = _mean_write(actor, list(obs[c]), rows)
    return q_a, q_b, actor


@pytest.mark.parametrize("correction", [True, False], ids=["eq6", "no-correction"])
def test_one_tabular_learn_step_by_hand(correction):
    learner = make_learner(CONFIG, S, A)
    agent = init_agent(learner, jax.random.key(0))
    buffer, key = _buffer(), jax.random.key(1)
    batch = buffer_sample(buffer, key, (CONFIG.num_critics, CONFIG.batch_size))  # the step's own draw
    obs, action = np.asarray(batch.obs), np.asarray(batch.action)
    assert any(list(zip(obs[c], action[c])).count((0, 1)) >= 2 for c in range(2))  # a repeated pair
    assert len({(s, a, r) for s, a, r in zip(obs.ravel(), action.ravel(), np.asarray(batch.reward).ravel())}) >= 3
    new, fallbacks = jax.jit(lambda a, b, k: learn_step(learner, a, b, k, True, correction))(agent, buffer, key)
    q_a, q_b, actor = _by_hand(agent.critics.q_a, agent.critics.q_b, agent.actor, batch, correction)
    np.testing.assert_allclose(np.asarray(new.critics.q_a), q_a, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(new.critics.q_b), q_b, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(new.actor), actor, rtol=1e-5, atol=1e-6)
    assert not np.allclose(actor, 1.0 / A) and int(fallbacks) == 0
    # an inactive step changes nothing
    same, _ = jax.jit(lambda a, b, k: learn_step(learner, a, b, k, False, correction))(agent, buffer, key)
    for x, y in zip(jax.tree_util.tree_leaves(same), jax.tree_util.tree_leaves(agent)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_the_correction_changes_the_tabular_actor():
    """Eq. 6 with non-uniform advice moves the actor elsewhere than Eq. 2 alone."""
    learner = make_learner(CONFIG, S, A)
    agent = init_agent(learner, jax.random.key(0))
    step = jax.jit(lambda a, b, k, c: learn_step(learner, a, b, k, True, c), static_argnums=3)
    with_correction, _ = step(agent, _buffer(), jax.random.key(1), True)
    without, _ = step(agent, _buffer(), jax.random.key(1), False)
    assert np.abs(np.asarray(with_correction.actor) - np.asarray(without.actor)).max() > 1e-3
