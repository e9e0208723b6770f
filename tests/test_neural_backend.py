"""The neural backend against a plain dense one-hot network trained with optax.adam.

``NeuralNetwork`` computes one-hot inputs as row lookups and fits the distinct batch rows
and the rest of ``w1`` separately (docs/performance.md, "Neural backend performance"); the
numbers must stay those of dense Adam on the one-hot network, to float rounding.
"""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from multiadvisor.learner import adam, bdpi
from multiadvisor.learner.backends import NeuralNetwork, make_approximators
from multiadvisor.learner.buffer import Transitions, buffer_add, buffer_init
from multiadvisor.learner.config import BDPIConfig

N_INPUTS, N_ACTIONS, HIDDEN, BATCH, STEPS = 20, 4, 16, 32, 10
LR, EPS = 1e-3, 1e-8
N_FITS = 4
RTOL, ATOL = 1e-5, 1e-6


def _net(softmax: bool) -> NeuralNetwork:
    return NeuralNetwork(N_INPUTS, N_ACTIONS, HIDDEN, LR, EPS, STEPS, softmax)


def _dense_apply(params, obs, softmax: bool):
    """The one-hot network written out densely."""
    x = jax.nn.one_hot(obs, N_INPUTS, dtype=jnp.float32)
    out = jnp.tanh(x @ params["w1"] + params["b1"]) @ params["w2"] + params["b2"]
    return jax.nn.softmax(out, axis=-1) if softmax else out


def _dense_fit(params, opt_state, obs, targets, softmax: bool):
    """STEPS optax.adam steps of the mean squared error of the dense one-hot network."""
    optimizer = optax.adam(LR, eps=EPS)

    def loss(p):
        return jnp.mean(jnp.square(_dense_apply(p, obs, softmax) - targets))

    def step(_, carry):
        p, s = carry
        updates, s = optimizer.update(jax.grad(loss)(p), s, p)
        return optax.apply_updates(p, updates), s

    return jax.lax.fori_loop(0, STEPS, step, (params, opt_state))


def _batches(seed: int):
    """N_FITS batches with many duplicates: observations drawn from 8 of the 20 inputs,
    so most rows of w1 are outside each batch (and some outside every batch)."""
    keys = jax.random.split(jax.random.key(seed), 2 * N_FITS)
    obs = [jax.random.randint(keys[2 * i], (BATCH,), 0, 8 + 2 * i) for i in range(N_FITS)]
    targets = [jax.random.uniform(keys[2 * i + 1], (BATCH, N_ACTIONS)) for i in range(N_FITS)]
    return obs, targets


@pytest.fixture(scope="module", params=[False, True], ids=["critic", "actor"])
def pair(request):
    """(softmax, jitted NeuralNetwork.fit, jitted dense reference fit)."""
    softmax = request.param
    net = _net(softmax)
    fit = jax.jit(lambda p, s, o, t, a: net.fit(p, s, o, None, t, a, net.prepare(o, None)))
    dense = jax.jit(lambda p, s, o, t: _dense_fit(p, s, o, t, softmax))
    return softmax, net, fit, dense


def _assert_trees_close(actual, expected, rtol, atol):
    flat_a, tree_a = jax.tree_util.tree_flatten(actual)
    flat_e, tree_e = jax.tree_util.tree_flatten(expected)
    assert tree_a == tree_e
    for a, e in zip(flat_a, flat_e):
        np.testing.assert_allclose(np.asarray(a), np.asarray(e), rtol=rtol, atol=atol)


def test_apply_index_inputs_equal_dense_one_hot(pair):
    softmax, net, _, _ = pair
    params, _ = net.init(jax.random.key(0))
    obs = jnp.array([0, 3, 3, 19, 7, 0], jnp.int32)
    np.testing.assert_allclose(net.apply(params, obs), _dense_apply(params, obs, softmax), rtol=1e-6, atol=1e-7)


def test_softmax_actor_outputs_distributions():
    net = _net(True)
    params, _ = net.init(jax.random.key(1))
    params = jax.tree_util.tree_map(lambda x: x * 5.0, params)  # far from uniform
    probs = np.asarray(net.apply(params, jnp.arange(N_INPUTS)))
    assert probs.shape == (N_INPUTS, N_ACTIONS)
    assert np.all(probs >= 0.0)
    np.testing.assert_allclose(probs.sum(axis=-1), 1.0, atol=1e-6)
    assert probs.max() > 0.3  # not trivially uniform


def test_fit_matches_dense_one_hot_adam_over_consecutive_fits(pair):
    _, net, fit, dense = pair
    params, opt_state = net.init(jax.random.key(2))
    ref_params, ref_state = params, optax.adam(LR, eps=EPS).init(params)
    obs_list, targets_list = _batches(3)
    seen, checked = set(), 0
    for i, (obs, targets) in enumerate(zip(obs_list, targets_list)):
        before = np.asarray(params["w1"])
        params, opt_state = fit(params, opt_state, obs, targets, True)
        ref_params, ref_state = dense(ref_params, ref_state, obs, targets)
        _assert_trees_close(params, ref_params, RTOL, ATOL)
        _assert_trees_close(opt_state[0].mu, ref_state[0].mu, 1e-4, 1e-9)
        _assert_trees_close(opt_state[0].nu, ref_state[0].nu, 1e-4, 1e-12)
        assert int(opt_state[0].count) == int(ref_state[0].count) == STEPS * (i + 1)
        # rows of earlier batches outside this one still move: their first moment is not zero
        outside = np.asarray(sorted(seen - set(np.asarray(obs).tolist())), np.int64)
        assert np.all(np.any(np.asarray(params["w1"])[outside] != before[outside], axis=-1)), outside
        checked += outside.size
        seen |= set(np.asarray(obs).tolist())
    assert checked > 0  # the batches leave out some earlier rows at least once
    # Rows never in any batch keep their initial values exactly (m = v = 0 throughout).
    np.testing.assert_array_equal(np.asarray(params["w1"])[16:], np.asarray(net.init(jax.random.key(2))[0]["w1"])[16:])


@pytest.mark.parametrize("init", ["glorot", "torch"])
def test_without_biases_the_fit_is_dense_adam_with_biases_held_at_zero(init):
    """network_biases=False: b1 and b2 start at 0 and stay exactly 0 over consecutive fits,
    and the other parameters follow dense Adam on the one-hot network whose biases get no
    gradient; with biases the same fits move them."""
    config = BDPIConfig(backend="neural", hidden_units=HIDDEN, gradient_steps=STEPS, adam_lr=LR, init=init,
                        network_biases=False)
    critic, _ = make_approximators(config, N_INPUTS, N_ACTIONS)
    assert not critic.biases and make_approximators(dataclasses.replace(config, network_biases=True),
                                                    N_INPUTS, N_ACTIONS)[0].biases
    params, opt_state = critic.init(jax.random.key(4))
    assert not np.any(np.asarray(params["b1"])) and not np.any(np.asarray(params["b2"]))
    optimizer = optax.adam(LR, eps=EPS)

    def loss(p, obs, targets):
        p = dict(p, b1=jax.lax.stop_gradient(p["b1"]), b2=jax.lax.stop_gradient(p["b2"]))
        return jnp.mean(jnp.square(_dense_apply(p, obs, False) - targets))

    @jax.jit
    def dense(p, s, obs, targets):
        def step(_, carry):
            p, s = carry
            updates, s = optimizer.update(jax.grad(loss)(p, obs, targets), s, p)
            return optax.apply_updates(p, updates), s
        return jax.lax.fori_loop(0, STEPS, step, (p, s))

    fit = jax.jit(lambda p, s, o, t: critic.fit(p, s, o, None, t, True, critic.prepare(o, None)))
    ref_params, ref_state = params, optimizer.init(params)
    for obs, targets in zip(*_batches(5)):
        params, opt_state = fit(params, opt_state, obs, targets)
        ref_params, ref_state = dense(ref_params, ref_state, obs, targets)
        _assert_trees_close(params, ref_params, RTOL, ATOL)
    for name in ("b1", "b2"):
        assert not np.any(np.asarray(params[name])) and not np.any(np.asarray(opt_state[0].mu[name]))
    with_biases = dataclasses.replace(critic, biases=True)
    start, start_state = with_biases.init(jax.random.key(4))
    moved, _ = with_biases.fit(start, start_state, obs, None, targets, True, with_biases.prepare(obs, None))
    assert np.any(np.asarray(moved["b2"]) != np.asarray(start["b2"]))


@pytest.mark.parametrize("softmax", [False, True], ids=["critic", "actor"])
def test_without_biases_vector_inputs_hold_the_biases_at_zero(softmax):
    """Vector observations (a Box space: ``generic.learn``) take the dense fit, where nothing
    but the zero gradient of Eq. 1's and 2's losses holds b1 and b2: they and their Adam moments
    stay exactly 0 while the weights learn, critic and actor alike; with biases they move."""
    config = BDPIConfig(backend="neural", hidden_units=HIDDEN, gradient_steps=STEPS, adam_lr=LR, network_biases=False)
    nets = make_approximators(config, N_INPUTS, N_ACTIONS, index_inputs=False)
    net = nets[1 if softmax else 0]
    assert net.softmax == softmax and not net.index_inputs
    obs = jax.random.normal(jax.random.key(5), (BATCH, N_INPUTS))
    targets = jax.nn.softmax(jax.random.normal(jax.random.key(6), (BATCH, N_ACTIONS)), axis=-1)
    for biases in (False, True):
        net = dataclasses.replace(net, biases=biases)
        start, state = net.init(jax.random.key(7))
        params = start
        for _ in range(3):
            params, state = net.fit(params, state, obs, None, targets, True, net.prepare(obs, None))
        assert np.any(np.asarray(params["w1"]) != np.asarray(start["w1"]))
        for name in ("b1", "b2"):
            moments = [np.asarray(state[0].mu[name]), np.asarray(state[0].nu[name])]
            if biases:
                assert np.any(np.asarray(params[name]) != 0.0) and np.any(moments[0])
            else:
                assert not np.any(np.asarray(params[name])) and not any(np.any(m) for m in moments)


def test_inactive_fit_is_bit_identical(pair):
    _, net, fit, _ = pair
    params, opt_state = net.init(jax.random.key(4))
    obs, targets = _batches(5)
    params, opt_state = fit(params, opt_state, obs[0], targets[0], True)  # non-zero Adam state
    new_params, new_state = fit(params, opt_state, obs[1], targets[1], False)
    for a, b in zip(jax.tree_util.tree_leaves((new_params, new_state)), jax.tree_util.tree_leaves((params, opt_state))):
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_vmapped_fit_equals_fits_one_by_one():
    net = _net(False)
    params, opt_state = jax.vmap(net.init)(jax.random.split(jax.random.key(6), 2))
    obs = jnp.stack(_batches(7)[0][:2])
    targets = jnp.stack(_batches(7)[1][:2])
    active = jnp.array([True, False])
    fit = jax.jit(jax.vmap(lambda p, s, o, t, a: net.fit(p, s, o, None, t, a, net.prepare(o, None))))
    single_fit = jax.jit(lambda p, s, o, t, a: net.fit(p, s, o, None, t, a, net.prepare(o, None)))
    batched = fit(params, opt_state, obs, targets, active)
    for i in range(2):
        one = jax.tree_util.tree_map(lambda x: x[i], (params, opt_state))
        single = single_fit(*one, obs[i], targets[i], active[i])
        _assert_trees_close(jax.tree_util.tree_map(lambda x: x[i], batched), single, 1e-6, 1e-9)


def test_prepare_finds_distinct_rows():
    net = _net(False)
    obs = jnp.array([5, 2, 5, 5, 0, 19, 2, 7], jnp.int32)
    rows, inverse = jax.jit(lambda o: net.prepare(o, None))(obs)
    rows, inverse = np.asarray(rows), np.asarray(inverse)
    np.testing.assert_array_equal(rows, [0, 2, 5, 7, 19, N_INPUTS, N_INPUTS, N_INPUTS])
    np.testing.assert_array_equal(rows[inverse], np.asarray(obs))


def test_adam_helpers_match_optax():
    keys = jax.random.split(jax.random.key(8), 4)
    p = jax.random.normal(keys[0], (24, 8))
    g = jax.random.normal(keys[1], (24, 8))
    optimizer = optax.adam(LR, eps=EPS)
    state = optimizer.init(p)
    updates, state = optimizer.update(g, state, p)  # non-zero moments, count 1
    p = optax.apply_updates(p, updates)

    @jax.jit
    def reference(p, state, scale):
        def body(_, carry):
            q, s = carry
            u, s = optimizer.update(jnp.zeros_like(q) * scale, s, q)  # a zero gradient XLA cannot fold
            return optax.apply_updates(q, u), s

        return jax.lax.fori_loop(0, STEPS, body, (p, state))

    ref_p, ref_state = reference(p, state, jnp.float32(1.0))
    mine = jax.jit(lambda p, m, v, c: adam.zero_gradient_steps(p, m, v, c, STEPS, LR, EPS))
    new_p, new_m, new_v = mine(p, state[0].mu, state[0].nu, state[0].count)
    np.testing.assert_allclose(new_p, ref_p, rtol=1e-6, atol=0)
    np.testing.assert_allclose(new_m, ref_state[0].mu, rtol=1e-6, atol=0)
    np.testing.assert_allclose(new_v, ref_state[0].nu, rtol=1e-6, atol=0)

    # One real step on a pytree, against optax.
    tree = {"a": p, "b": p[0]}
    grads = {"a": g, "b": g[1]}
    st = optimizer.init(tree)
    st = st[0]._replace(mu=jax.tree_util.tree_map(lambda x: 0.5 * x, grads), count=jnp.int32(3))
    st = (st, optax.EmptyState())
    u, ref = optimizer.update(grads, st, tree)
    out = adam.step(tree, st[0].mu, st[0].nu, grads, st[0].count, LR, EPS)
    _assert_trees_close(out[0], optax.apply_updates(tree, u), 1e-6, 0)
    _assert_trees_close(out[1:3], (ref[0].mu, ref[0].nu), 1e-6, 0)
    assert int(out[3]) == int(ref[0].count) == 4


def test_learn_step_runs_with_the_neural_backend():
    config = BDPIConfig(
        backend="neural", num_critics=2, critic_iterations=2, buffer_size=64, batch_size=16, hidden_units=8, gradient_steps=2
    )
    critic, actor = make_approximators(config, N_INPUTS, N_ACTIONS)
    assert isinstance(critic, NeuralNetwork) and isinstance(actor, NeuralNetwork) and actor.softmax
    learner = bdpi.make_learner(config, N_INPUTS, N_ACTIONS)
    agent = bdpi.init_agent(learner, jax.random.key(9))
    buffer = buffer_init(config.buffer_size, N_ACTIONS)
    for i in range(20):
        t = Transitions(jnp.int32(i % 7), jnp.int32(i % 4), jnp.float32(-1.0), jnp.int32((i + 1) % 7), jnp.bool_(False), jnp.full(N_ACTIONS, 0.25))
        buffer = buffer_add(buffer, t)
    step = jax.jit(lambda a, k, active: bdpi.learn_step(learner, a, buffer, k, active, True))
    new, fallbacks = step(agent, jax.random.key(10), True)
    assert int(new.actor_opt[0].count) == config.num_critics * config.gradient_steps
    assert not np.array_equal(np.asarray(new.actor["w1"]), np.asarray(agent.actor["w1"]))
    probs = learner.actor_probabilities(new, jnp.arange(N_INPUTS))
    np.testing.assert_allclose(probs.sum(axis=-1), 1.0, atol=1e-6)
    same, _ = step(agent, jax.random.key(10), False)
    for a, b in zip(jax.tree_util.tree_leaves(same), jax.tree_util.tree_leaves(agent)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_torch_init_draws_weights_and_biases_uniformly_within_one_over_sqrt_fan_in():
    """PyTorch nn.Linear's default (the original BDPI's networks): U(+-1/sqrt(fan_in)) for
    weights and biases alike; the default stays Glorot weights with zero biases."""
    _, actor = make_approximators(BDPIConfig(backend="neural", init="torch"), 812, 4)
    params, _ = actor.init(jax.random.key(0))
    for name, fan_in in (("w1", 812), ("b1", 812), ("w2", 256), ("b2", 256)):
        values, bound = np.asarray(params[name]), 1.0 / np.sqrt(fan_in)
        assert np.abs(values).max() <= bound
        assert np.abs(values).max() > 0.9 * bound and abs(values.mean()) < 0.2 * bound  # fills the interval
    assert abs(np.asarray(params["w1"]).std() - 1.0 / np.sqrt(3 * 812)) < 0.02 / np.sqrt(812)  # uniform's std
    _, glorot = make_approximators(BDPIConfig(backend="neural"), 812, 4)
    default, _ = glorot.init(jax.random.key(0))
    assert not np.any(np.asarray(default["b1"])) and not np.any(np.asarray(default["b2"]))
    assert np.abs(np.asarray(default["w1"])).max() <= np.sqrt(6.0 / (812 + 256))
    assert np.abs(np.asarray(default["w1"])).max() > 0.9 * np.sqrt(6.0 / (812 + 256))


def test_init_truncation_and_actor_scale_are_in_the_config_json_only_when_not_the_default():
    default = json.loads(BDPIConfig(backend="neural").to_json())
    assert not {"init", "truncation", "actor_adam_scale"} & set(default)  # stored definitions unchanged
    assert "network_biases" not in default
    for variant in (BDPIConfig(backend="neural", init="torch"), BDPIConfig(backend="neural", truncation="terminal"),
                    BDPIConfig(backend="neural", actor_adam_scale=0.1), BDPIConfig(backend="neural", network_biases=False)):
        assert BDPIConfig.from_json(variant.to_json()) == variant
    with pytest.raises(ValueError, match="network_biases must be True or False, got 0"):
        BDPIConfig(network_biases=0)
    with pytest.raises(ValueError, match="actor_adam_scale must be positive"):
        BDPIConfig(actor_adam_scale=0.0)


def test_the_actor_adam_scale_scales_the_actors_steps_only():
    """``actor_adam_scale`` = 0.1 (the original BDPI's actor): the actor's first Adam step,
    lr g / (|g| + eps), is a tenth of the default's, on the same gradients; the critic's is unchanged."""
    config = BDPIConfig(backend="neural", hidden_units=8, gradient_steps=1)
    (critic, actor), (critic_s, actor_s) = (make_approximators(c, N_INPUTS, N_ACTIONS) for c in
                                            (config, dataclasses.replace(config, actor_adam_scale=0.1)))
    assert critic_s == critic and actor_s.learning_rate == pytest.approx(0.1 * actor.learning_rate)
    params, opt = actor.init(jax.random.key(2))
    obs, act = jnp.arange(4, dtype=jnp.int32), jnp.zeros(4, jnp.int32)
    targets = jnp.full((4, N_ACTIONS), 1.0 / N_ACTIONS).at[:, 0].set(0.7).at[:, 1:].set(0.1)
    moves = []
    for net in (actor, actor_s):
        new, _ = net.fit(params, opt, obs, act, targets, True, net.prepare(obs, act))
        moves.append(np.asarray(new["b2"]) - np.asarray(params["b2"]))
    assert np.abs(moves[0]).min() > 0
    np.testing.assert_allclose(moves[1], 0.1 * moves[0], rtol=1e-3)
    with pytest.raises(ValueError, match="init must be one of"):
        BDPIConfig(init="he")
