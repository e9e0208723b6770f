"""The one driver of the fused loop (``learner.drive``): progress, shrinking, checkpoints and
the one compile cache that ``train_batch``, the study runner and ``multiadvisor train`` share."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from multiadvisor.envs import five_rooms
from multiadvisor.learner.config import BDPIConfig
from multiadvisor.learner.drive import Checkpoints, compiled, drive, row, rows, stack
from multiadvisor.learner.train import make_trainer, uniform_advice


def _batch(doors):
    keys = jnp.stack([jax.random.key(k) for k in range(len(doors))])
    params = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[five_rooms.make_params(d) for d in doors])
    return keys, params, jnp.broadcast_to(uniform_advice(812, 4), (len(doors), 812, 4))


def test_progress_adds_up_to_every_episode_and_a_shrinking_batch_changes_no_number():
    trainer = make_trainer(BDPIConfig(), num_episodes=2, chunk_steps=250)
    batch = _batch([(12, 12), (0, 25), (20, 3)])
    steps = []
    shrunk = drive(trainer, *batch, width=8, min_width=1, on_progress=steps.append)
    assert sum(steps) == 3 * 2 and all(s >= 0 for s in steps) and len(steps) >= 4  # 1000 steps at most: 4 chunks
    whole = drive(trainer, *batch)
    for a, b in zip(jax.tree_util.tree_leaves(stack(shrunk)), jax.tree_util.tree_leaves(stack(whole))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.skipif(jax.local_device_count() < 2, reason="needs a batch split over two devices")
def test_rows_of_a_batch_split_over_devices_are_read_on_one_device():
    """Between chunks the driver reads finished agents (``row``) and moves the rest to a
    narrower batch (``rows``) on one device each, where JAX's own indexing of an array split
    over devices runs a program on all of them (see drive.py)."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    split = NamedSharding(Mesh(np.array(jax.devices()[:2]), ("agents",)), PartitionSpec("agents"))
    values = np.arange(24, dtype=np.float32).reshape(8, 3)
    keys = jax.random.split(jax.random.key(3), 8)
    x, k = jax.device_put(jnp.asarray(values), split), jax.device_put(keys, split)
    for slot in range(8):
        got = row(x, slot)
        assert len(got.sharding.device_set) == 1
        np.testing.assert_array_equal(np.asarray(got), values[slot])
        np.testing.assert_array_equal(jax.random.key_data(row(k, slot)), jax.random.key_data(keys[slot]))
    keep = np.array([1, 6, 6, 7])
    got, got_keys = rows(x, keep), rows(k, keep)
    assert len(got.sharding.device_set) == 1 and len(got_keys.sharding.device_set) == 1
    np.testing.assert_array_equal(np.asarray(got), values[keep])
    assert got_keys.dtype == keys.dtype
    np.testing.assert_array_equal(jax.random.key_data(got_keys), jax.random.key_data(keys)[keep])
    np.testing.assert_array_equal(np.asarray(rows(jnp.asarray(values), keep)), values[keep])  # one device: as is


def test_equal_trainers_and_shapes_compile_once():
    make = lambda: make_trainer(BDPIConfig(), num_episodes=1, chunk_steps=500)  # noqa: E731
    compiled.cache_clear()
    drive(make(), *_batch([(12, 12)]), group=1, devices=1)
    drive(make(), *_batch([(3, 20)]), group=1, devices=1)  # another trainer object, equal: the same pieces
    assert compiled.cache_info().misses == 1 and compiled.cache_info().hits == 1


def test_a_shrinking_batch_cannot_be_checkpointed(tmp_path):
    trainer = make_trainer(BDPIConfig(), num_episodes=1)
    with pytest.raises(ValueError, match="min_width or checkpoints"):
        drive(trainer, *_batch([(12, 12)]), min_width=1, checkpoints=Checkpoints(tmp_path / "c.npz", {}, 0.0))


def test_the_train_command_shape_gives_a_neural_run_the_rows_of_a_study_at_that_shape(monkeypatch):
    """``multiadvisor train`` drives its one agent with group=1, devices=1; a study run with
    MULTIADVISOR_AGENT_GROUP=1 and MULTIADVISOR_DEVICES=1 computes the same rows for it."""
    from multiadvisor.experiments.executors import execute_batch, trainer_for
    from multiadvisor.experiments.runner import RunSpec
    from multiadvisor.families import get_family
    from multiadvisor.learner.episodes import as_rows

    small = BDPIConfig(backend="neural", num_critics=2, critic_iterations=1, gradient_steps=1, hidden_units=8,
                       batch_size=16, buffer_size=128, adam_lr=0.01, actor_lr=0.3)
    family = get_family("five_rooms")
    spec, mate = (RunSpec(k, "advised", "c", "c", family.member(d), (), None, True, 1, s)
                  for k, d, s in (("a", (12, 12), 3), ("b", (3, 20), 4)))
    advice = np.asarray(uniform_advice(812, 4))
    trainer = trainer_for(family, small, 1, True)
    ((_, log),) = drive(trainer, jax.random.key(3)[None], jax.tree_util.tree_map(lambda x: x[None], family.params(spec.member)),
                        advice[None], group=1, devices=1)
    monkeypatch.setenv("MULTIADVISOR_AGENT_GROUP", "1")
    monkeypatch.setenv("MULTIADVISOR_DEVICES", "1")
    _, (rows, _) = execute_batch(family, small, [spec, mate], [advice, advice], 2)
    for name, column in as_rows(jax.device_get(log)).items():
        np.testing.assert_array_equal(column, rows[name], err_msg=name)


@pytest.mark.parametrize("config", [
    BDPIConfig(critic_iterations=3, num_critics=2, batch_size=16, buffer_size=128),
    BDPIConfig(backend="neural", num_critics=2, critic_iterations=1, gradient_steps=2, hidden_units=8,
               batch_size=16, buffer_size=128, adam_lr=0.01),
], ids=["tabular-3-iterations", "neural-1-iteration"])
def test_a_chunk_of_two_steps_per_iteration_equals_a_loop_of_single_steps(config):
    """Odd critic iterations leave Q^A and Q^B swapped after each learning step, so
    ``run_chunk`` takes two steps per loop iteration (the swap then happens in place): the
    numbers of a scan of single steps, bit for bit, for an odd number of steps too."""
    trainer = make_trainer(config, num_episodes=2, chunk_steps=41)
    carry = jax.jit(trainer.init)(jax.random.key(5), five_rooms.make_params((12, 12)), uniform_advice(812, 4))
    single = jax.jit(lambda c: jax.lax.scan(lambda c, _: (trainer.step(c), None), c, None, length=41)[0])
    a, b = carry, carry
    for _ in range(2):  # the buffer holds a batch from the first chunk on: learning steps included
        a, b = jax.jit(trainer.run_chunk)(a), single(b)
    assert int(a.counters.env_steps) == 82
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        if jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_a_batch_with_fewer_tables_or_parameter_sets_than_keys_is_refused():
    """Each agent has its key, parameters and advice table: a shorter one would be padded with
    copies of its last entry, training agents on what they were not given."""
    trainer = make_trainer(BDPIConfig(), num_episodes=1, chunk_steps=100)
    keys = jax.random.split(jax.random.key(0), 2)
    params = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *(five_rooms.make_params((d, d)) for d in (1, 2, 3)))
    advice = jnp.full((2, 812, 4), 0.25)
    with pytest.raises(ValueError, match=r"env_params: every leaf needs a leading axis of 2, one entry per key; "
                                         r"found leading sizes 3 \(stack one per agent\)"):
        drive(trainer, keys, params, advice)
    with pytest.raises(ValueError, match=r"advice_tables: every leaf needs a leading axis of 2, .* found leading sizes 1 "):
        drive(trainer, keys, jax.tree_util.tree_map(lambda x: x[:2], params), advice[:1])
    with pytest.raises(ValueError, match=r"env_params: .* found leading sizes 2, 812 "):  # one set, not stacked
        drive(trainer, keys, five_rooms.make_params((1, 1)), advice)
    for one in (jax.random.PRNGKey(0), jax.random.key(0)):  # a raw key's two words once read as two agents
        with pytest.raises(ValueError, match=r"keys: one key per agent, stacked \(jax.random.split\(key, K\)\); got one key"):
            drive(trainer, one, jax.tree_util.tree_map(lambda x: x[:2], params), advice)
    two = jax.tree_util.tree_map(lambda x: x[:2], params)
    for bad in (jnp.nan, -0.25):
        with pytest.raises(ValueError, match="advice_tables must hold finite, non-negative probabilities"):
            drive(trainer, keys, two, advice.at[1, 7, 2].set(bad))


def test_a_batch_split_that_is_not_a_positive_count_and_an_empty_batch_are_refused():
    """``train_batch``'s group and devices (and drive's widths) are counts of agents and
    devices (a group of 0 is one vmap): 2.5, "2", -7 and True are refused naming the argument,
    as is a batch of 0 keys."""
    trainer = make_trainer(BDPIConfig(), num_episodes=1, chunk_steps=100)
    keys, params, advice = _batch([(3, 20), (4, 20)])
    for bad in (2.5, "2", -7, True):
        with pytest.raises(ValueError, match=rf"group \(0 for one vmap, or a positive count\) must be a positive "
                                             rf"integer, got {bad!r}"):
            trainer.train_batch(keys, params, advice, group=bad)
    with pytest.raises(ValueError, match=r"devices must be a positive integer, got 0"):
        trainer.train_batch(keys, params, advice, devices=0)
    _, log = trainer.train_batch(keys, params, advice, group=0)  # one vmap: documented, and taken
    assert np.asarray(log.returns).shape[0] == 2
    with pytest.raises(ValueError, match=r"min_width must be a positive integer, got -1"):
        drive(trainer, keys, params, advice, min_width=-1)
    with pytest.raises(ValueError, match=r"keys: no agents to train \(a batch of 0 keys\)"):
        trainer.train_batch(keys[:0], jax.tree_util.tree_map(lambda x: x[:0], params), advice[:0])


def test_train_called_with_values_refuses_bad_advice_and_a_family_for_an_env():
    """Trainer.train (and init) given a concrete table checks it, as drive does (under jit or vmap
    it is a tracer, checked where it was a value); make_trainer names a family given as env."""
    from multiadvisor.families import get_family
    from multiadvisor.learner import BDPIConfig, make_trainer

    tiny = BDPIConfig(num_critics=1, critic_iterations=1, batch_size=8, buffer_size=64)
    trainer = make_trainer(tiny, 1)
    for bad in (np.nan, -0.25):
        table = np.full((812, 4), 0.25, np.float32)
        table[7, 2] = bad
        with pytest.raises(ValueError, match="advice_table must hold finite, non-negative probabilities"):
            trainer.train(jax.random.key(0), five_rooms.make_params((3, 20)), table)
    with pytest.raises(TypeError, match=r"env must be a JaxEnv, got OfficesFamily \(a task family: give its jax_env\(\)\)"):
        make_trainer(tiny, 1, env=get_family("offices"))
    with pytest.raises(TypeError, match=r"env must be a JaxEnv, got str \(a family by name: get_family\(name\).jax_env\(\)\)"):
        make_trainer(tiny, 1, env="offices")


def test_keys_that_are_not_keys_and_a_stack_of_tables_as_one_advisor_are_named():
    from multiadvisor.learner import BDPIConfig, advice_table, make_trainer

    trainer = make_trainer(BDPIConfig(num_critics=1, critic_iterations=1, batch_size=8, buffer_size=64), 1)
    with pytest.raises(TypeError, match=r"keys: one key per agent, stacked \(jax.random.split\(key, K\)\); got int 0"):
        trainer.train_batch(0, five_rooms.make_params((3, 20)), np.full((1, 812, 4), 0.25, np.float32))
    with pytest.raises(ValueError, match=r"advisor 0's advice has shape \(2, 16, 4\); .* as a list of them"):
        advice_table([np.full((2, 16, 4), 0.25)])
    with pytest.raises(TypeError, match=r"from_json takes JSON text, got dict \(for a dict of fields: BDPIConfig\(\*\*fields\)\)"):
        BDPIConfig.from_json({"num_critics": 2})
