"""The neural backend inside the fused loop: the paper's configuration runs with the expected
shapes, vmapped agents match agents alone, and a reduced configuration learns a small task."""

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

from multiadvisor.envs import five_rooms
from multiadvisor.learner import bdpi
from multiadvisor.learner.buffer import Transitions, buffer_add, buffer_contents, buffer_init
from multiadvisor.learner.config import BDPIConfig
from multiadvisor.learner.generic import learn
from multiadvisor.learner.train import make_trainer, uniform_advice

# Reduced for the suite: 2 critics, 1 iteration, 2 Adam steps, 16 hidden units, batch 32.
SMALL = BDPIConfig(backend="neural", num_critics=2, critic_iterations=1, gradient_steps=2, hidden_units=16,
                   batch_size=32, buffer_size=512)


def test_paper_configuration_learn_step_shapes():
    """docs/design.md section 3 exactly: 8 critics x 4 iterations x 10 Adam steps, 256 tanh units."""
    config = BDPIConfig(backend="neural")
    learner = bdpi.make_learner(config, five_rooms.N_CELLS, five_rooms.N_ACTIONS)
    agent = bdpi.init_agent(learner, jax.random.key(0))
    buffer = buffer_init(config.buffer_size, 4)
    rng = np.random.default_rng(0)
    for _ in range(config.batch_size + 4):
        s = int(rng.integers(812))
        buffer = buffer_add(buffer, Transitions(s, int(rng.integers(4)), -1.0, s, False, jnp.full(4, 0.25)))
    step = jax.jit(lambda a, b, k: bdpi.learn_step(learner, a, b, k, True, True))
    new, fallbacks = step(agent, buffer, jax.random.key(1))
    assert new.critics.q_a["w1"].shape == (8, 812, 256)
    assert new.critics.q_b["w2"].shape == (8, 256, 4)
    assert new.actor["w1"].shape == (812, 256) and new.actor["b2"].shape == (4,)
    assert int(fallbacks) == 0
    for leaf in jax.tree_util.tree_leaves(new):
        assert np.all(np.isfinite(np.asarray(leaf)))
    moved = np.abs(np.asarray(new.actor["w2"]) - np.asarray(agent.actor["w2"])).max()
    assert moved > 0
    probabilities = learner.actor_probabilities(new, jnp.arange(812))
    np.testing.assert_allclose(np.asarray(probabilities).sum(-1), 1.0, rtol=1e-5)


def test_vmapped_neural_agents_match_agents_alone_over_the_first_updates():
    trainer = make_trainer(SMALL, num_episodes=2, chunk_steps=120)
    doors = [(12, 12), (0, 25)]
    keys = jnp.stack([jax.random.key(3), jax.random.key(4)])
    params = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[five_rooms.make_params(d) for d in doors])
    advice = jnp.stack([uniform_advice(812, 4)] * 2)
    batched = jax.jit(jax.vmap(trainer.run_chunk))(jax.vmap(trainer.init)(keys, params, advice))
    single = jax.jit(trainer.run_chunk)
    for k in range(2):
        alone = single(trainer.init(keys[k], jax.tree_util.tree_map(lambda x: x[k], params), advice[k]))
        np.testing.assert_array_equal(np.asarray(buffer_contents(alone.buffer).action),
                                      np.asarray(jax.vmap(buffer_contents)(batched.buffer).action)[k])
        for got, want in zip(jax.tree_util.tree_leaves(alone.agent.actor), jax.tree_util.tree_leaves(batched.agent.actor)):
            np.testing.assert_allclose(np.asarray(got), np.asarray(want)[k], rtol=1e-4, atol=1e-6)
    assert int(batched.buffer.size[0]) == 120  # 120 steps, learning from step 32 on


# Reduced for Five Rooms: 2 critics x 1 Clipped-DQN iteration x 2 Adam steps (lr 1e-3), 64 tanh
# units, batch 64, buffer 5 000, actor lambda 0.02, discount 0.98 (docs/learner.md: at the
# paper's 0.999 the critics' shared hidden biases saturate every tanh unit within 20 episodes
# and the critics become constant over the states).
FIVE_ROOMS = BDPIConfig(backend="neural", num_critics=2, critic_iterations=1, gradient_steps=2, hidden_units=64,
                        batch_size=64, buffer_size=5000, adam_lr=1e-3, actor_lr=0.02, discount=0.98)


def test_reduced_neural_configuration_learns_the_original_five_rooms():
    """Seeds 0-2 vmapped, 100 episodes (80-150 s on 2 cores). A random walk returns -500
    (the goal never reached); an agent holds the goal when the median return of its last 20
    episodes is 30 or more (the goal within 71 steps; optimum 46). Float roundings, hence
    trajectories, differ between CPUs and with any change to the network's arithmetic
    (docs/learner.md): of seeds 0-5 on the AMD EPYC, seeds 0, 3 and 5 hold the goal, 1 and 2
    reach it and lose it again, 4 never reaches it. So every seed of 0-2 must reach the
    goal and at least one must hold it."""
    episodes, seeds = 100, (0, 1, 2)
    trainer = make_trainer(FIVE_ROOMS, num_episodes=episodes)
    params = jax.tree_util.tree_map(lambda x: jnp.stack([x] * len(seeds)), five_rooms.make_params((12, 12)))
    keys = jnp.stack([jax.random.key(s) for s in seeds])
    advice = jnp.broadcast_to(uniform_advice(812, 4), (len(seeds), 812, 4))
    _, log = jax.jit(jax.vmap(trainer.train))(keys, params, advice)
    returns = np.asarray(log.returns)
    assert np.all(returns.max(axis=1) > -500), returns.max(axis=1)
    held = np.median(returns[:, -20:], axis=1) >= 30
    assert held.sum() >= 1, returns[:, -20:]


def test_reduced_neural_configuration_learns_frozen_lake():
    """4 critics x 2 iterations x 4 Adam steps (lr 1e-3), 32 hidden units, batch 32, through
    ``learn`` (Python stepping): FrozenLake 4x4, where a random policy reaches the goal in
    about 1.5% of the episodes."""
    env = gymnasium.make("FrozenLake-v1", is_slippery=False)
    config = BDPIConfig(backend="neural", num_critics=4, critic_iterations=2, gradient_steps=4, hidden_units=32,
                        batch_size=32, buffer_size=2000, adam_lr=1e-3)
    _, log = learn(env, config=config, episodes=150, seed=0)
    assert log["return"][-50:].mean() >= 0.6, log["return"]
