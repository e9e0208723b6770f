"""A neural run's episode rows do not depend on its batch history: the same run computed
alone (a batch of one, as the runner retries a failed batch or resumes a study with one run
missing) and inside a batch whose other agents finish early, so that the batch shrinks,
gives the same rows bit for bit (the fixed shape: ``Trainer.run_chunk_batch``)."""

import time

import jax
import jax.numpy as jnp
import numpy as np

from multiadvisor.envs import five_rooms, paths
from multiadvisor.experiments.executors import execute_batch
from multiadvisor.experiments.runner import RunSpec
from multiadvisor.families import get_family
from multiadvisor.learner.config import BDPIConfig
from multiadvisor.learner.train import make_trainer, uniform_advice

# Reduced (2 critics, 1 iteration, 2 Adam steps, 16 hidden units, batch 32) with fast learning
# rates, so that the roundings of another vmap width reach the trajectories within a few
# episodes: without the fixed shape, the rows of seed 11 part at episode 6 (checked).
CHAOTIC = BDPIConfig(backend="neural", num_critics=2, critic_iterations=1, gradient_steps=2, hidden_units=16,
                     batch_size=32, buffer_size=512, adam_lr=0.01, actor_lr=0.3)
EPISODES = 15


def test_a_neural_run_alone_equals_the_run_in_a_shrinking_batch(monkeypatch):
    # groups of 2 agents (on this machine's devices: one per core) keep the test small; the
    # rule is the same for the default 8
    monkeypatch.setenv("MULTIADVISOR_AGENT_GROUP", "2")
    family = get_family("five_rooms")
    target = RunSpec("target", "advised", "c", "c", family.member((12, 12)), (), None, True, EPISODES, 11)
    target_advice = 0.6 * paths.optimal_policy((12, 12)) + 0.1
    # batch-mates advised by an oracle on their own doors finish before the target
    doors = [(3 + k, 20 - k) for k in range(7)]
    mates = [RunSpec(f"mate{k}", "advised", "c", "c", family.member(d), (), None, True, EPISODES, 100 + k)
             for k, d in enumerate(doors)]
    oracle = [0.9996 * paths.optimal_policy(d) + 0.0001 for d in doors]

    started = time.perf_counter()
    (agent,), (alone,) = execute_batch(family, CHAOTIC, [target], [target_advice], 1)  # a retry, a resume
    # min_parallel=1: without the fixed shape the batch would shrink 8 -> 4 -> 2 -> 1
    agents, batch = execute_batch(family, CHAOTIC, [*mates[:3], target, *mates[3:]],
                             [*oracle[:3], target_advice, *oracle[3:]], 8, min_parallel=1)
    print(f"alone and in a batch of 8: {time.perf_counter() - started:.1f} s")
    inside = batch[3]
    assert max(log["env_steps"][-1] for k, log in enumerate(batch) if k != 3) < inside["env_steps"][-1]  # it shrank
    assert inside["return"].max() > -500  # the target reaches the goal: its trajectory is not all step limits
    for key in alone:
        np.testing.assert_array_equal(alone[key], inside[key], err_msg=key)
    for a, b in zip(jax.tree_util.tree_leaves(agent), jax.tree_util.tree_leaves(agents[3])):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_train_batch_gives_a_neural_agent_the_numbers_it_has_alone(monkeypatch):
    """``Trainer.train_batch``: an agent alone and first of three gives the same weights, bit
    for bit (without the fixed shape its actor differs by about 1e-7 after 400 steps)."""
    monkeypatch.setenv("MULTIADVISOR_AGENT_GROUP", "2")
    trainer = make_trainer(CHAOTIC, num_episodes=1, chunk_steps=200)
    doors = [(12, 12), (3, 20), (20, 3)]
    keys = jnp.stack([jax.random.key(k) for k in (5, 6, 7)])
    params = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[five_rooms.make_params(d) for d in doors])
    advice = jnp.broadcast_to(uniform_advice(812, 4), (3, 812, 4))
    run = trainer.train_batch
    together = run(keys, params, advice)
    alone = run(keys[:1], jax.tree_util.tree_map(lambda x: x[:1], params), advice[:1])
    for a, b in zip(jax.tree_util.tree_leaves(alone), jax.tree_util.tree_leaves(together)):
        assert a.shape[0] == 1 and b.shape[0] == 3
        np.testing.assert_array_equal(np.asarray(a)[0], np.asarray(b)[0])
