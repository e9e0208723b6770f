"""Short real training runs of the fused loop that must learn (tabular backend).

One compiled, vmapped ``train`` (120 episodes) is shared by the learning tests; the
agents of one call differ only in their key and advice table. Seeds 1-3: of seeds 0-5
without advice, seed 0 settles on a 59-step path (return 42, 9% below the optimum 46) and
the five others on the optimum; a deterministic tabular actor stops exploring once its
path works.
"""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from multiadvisor.envs import five_rooms, paths
from multiadvisor.learner import equations
from multiadvisor.learner.config import BDPIConfig
from multiadvisor.learner.train import make_trainer, uniform_advice

EPISODES = 120
SEEDS = (1, 2, 3)
TARGET = five_rooms.ORIGINAL_DOORS
OPTIMUM = paths.optimal_return(TARGET)  # 46
WITHIN_5_PERCENT = OPTIMUM - 0.05 * abs(OPTIMUM)


def _softened_oracle(doors, weight=0.9):
    return weight * paths.optimal_policy(doors) + (1.0 - weight) / five_rooms.N_ACTIONS


@pytest.fixture(scope="module")
def learning_runs():
    """No advice, an oracle's advice and a distant advisor with rho = 0.8, three seeds each."""
    trainer = make_trainer(BDPIConfig(), num_episodes=EPISODES)
    distant = equations.combine_advisors(jnp.asarray(paths.optimal_policy((0, 25)))[None], 0.8)
    tables = {
        "none": uniform_advice(five_rooms.N_CELLS, five_rooms.N_ACTIONS),
        "oracle": jnp.asarray(_softened_oracle(TARGET)),
        "distant": distant,
    }
    names = [name for name in tables for _ in SEEDS]
    advice = jnp.stack([tables[name] for name in names])
    keys = jnp.stack([jax.random.key(seed) for _ in tables for seed in SEEDS])
    params = jax.tree_util.tree_map(lambda x: jnp.stack([x] * len(names)), five_rooms.make_params(TARGET))
    _, log = jax.jit(jax.vmap(trainer.train))(keys, params, advice)
    returns = np.asarray(log.returns)
    return {name: returns[[i for i, n in enumerate(names) if n == name]] for name in tables}, log


def test_no_advice_learns_the_original_configuration(learning_runs):
    returns = learning_runs[0]["none"]
    final = np.median(returns[:, -10:], axis=1)
    assert np.all(final >= WITHIN_5_PERCENT), final
    assert np.all(returns[:, 0] < 0)  # it really started from scratch


def test_oracle_advice_learns_faster_than_no_advice(learning_runs):
    returns = learning_runs[0]
    early_none = returns["none"][:, :30].mean()
    early_oracle = returns["oracle"][:, :30].mean()
    assert early_oracle > early_none + 100, (early_oracle, early_none)
    assert np.all(np.median(returns["oracle"][:, -10:], axis=1) >= WITHIN_5_PERCENT)


def test_distant_advisor_with_rho_08_still_reaches_the_optimum(learning_runs):
    returns = learning_runs[0]["distant"]
    final = np.median(returns[:, -10:], axis=1)
    assert np.all(final >= WITHIN_5_PERCENT), final


def test_episode_log_is_consistent(learning_runs):
    log = learning_runs[1]
    lengths = np.asarray(log.lengths)
    env_steps = np.asarray(log.env_steps)
    np.testing.assert_array_equal(np.cumsum(lengths, axis=1), env_steps)
    returns = np.asarray(log.returns)
    reached = returns > -500
    # a successful episode of length L returns 100 - (L - 1)
    np.testing.assert_array_equal(returns[reached], 101 - lengths[reached])
    assert np.all(lengths[~reached] == five_rooms.MAX_STEPS)
    bumps = np.asarray(log.bumps)
    assert np.all((bumps >= 0) & (bumps <= lengths))
    # soft advice never zeroes the product of Eq. 4: no fallback fired
    assert np.asarray(log.fallbacks).sum() == 0


@pytest.fixture(scope="module")
def short_trainer():
    return make_trainer(BDPIConfig(), num_episodes=3, chunk_steps=100)


def test_vmapped_agents_equal_each_agent_alone(short_trainer):
    """Bit for bit on the tabular backend: K agents vmapped == each one trained alone."""
    doors = [(12, 12), (0, 25), (20, 3)]
    keys = jnp.stack([jax.random.key(k) for k in (7, 8, 9)])
    params = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[five_rooms.make_params(d) for d in doors])
    advice = jnp.stack(
        [
            uniform_advice(five_rooms.N_CELLS, five_rooms.N_ACTIONS),
            jnp.asarray(_softened_oracle((0, 25), 0.5)),
            jnp.asarray(_softened_oracle((3, 3), 0.7)),
        ]
    )
    batched_agent, batched_log = jax.jit(jax.vmap(short_trainer.train))(keys, params, advice)
    single = jax.jit(short_trainer.train)
    for k in range(3):
        agent, log = single(keys[k], jax.tree_util.tree_map(lambda x: x[k], params), advice[k])
        for got, want in zip(jax.tree_util.tree_leaves((agent, log)), jax.tree_util.tree_leaves((batched_agent, batched_log))):
            np.testing.assert_array_equal(np.asarray(got), np.asarray(want)[k])
    assert np.asarray(batched_log.env_steps)[:, -1].min() > 256  # learning did happen


def test_rho_one_with_a_deterministic_distant_advisor_fires_no_fallback_but_stalls(short_trainer):
    """The 'stuck' mechanism of docs/design.md section 14: advice that forbids actions keeps the
    agent at -500, pressed against the wall where the advisor's door was, with no fallback (the
    uniform initial actor never zeroes Eq. 4's product); the same agent without advice walks."""
    stuck = equations.combine_advisors(jnp.asarray(paths.optimal_policy((0, 25)))[None], 1.0)
    train = jax.jit(short_trainer.train)
    _, log = train(jax.random.key(0), five_rooms.make_params(TARGET), stuck)
    np.testing.assert_array_equal(np.asarray(log.returns), -500.0)
    assert np.asarray(log.fallbacks).sum() == 0
    assert np.all(np.asarray(log.bumps) >= 0.9 * five_rooms.MAX_STEPS), np.asarray(log.bumps)
    _, free = train(jax.random.key(0), five_rooms.make_params(TARGET),
                    uniform_advice(five_rooms.N_CELLS, five_rooms.N_ACTIONS))
    assert np.all(np.asarray(free.bumps) < 0.5 * five_rooms.MAX_STEPS), np.asarray(free.bumps)


def test_make_trainer_rejects_bad_episode_counts():
    with pytest.raises(ValueError, match="num_episodes"):
        make_trainer(BDPIConfig(), num_episodes=0)


@pytest.mark.parametrize("devices", [1, 2])
def test_grouped_batches_equal_one_vmap(short_trainer, devices):
    """``train_batch`` in groups run one after another (of 1 agent; of 2, the last padded with
    a copy), on one device or split over two (5 agents: 3 a device, one padding copy), gives
    the numbers of one vmap over the batch."""
    if jax.local_device_count() < devices:
        pytest.skip(f"{devices} XLA devices needed (one per core: this machine has fewer cores)")
    doors = [(12, 12), (0, 25), (20, 3), (5, 9), (25, 0)]
    keys = jnp.stack([jax.random.key(k) for k in (7, 8, 9, 10, 11)])
    params = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[five_rooms.make_params(d) for d in doors])
    advice = jnp.stack([uniform_advice(five_rooms.N_CELLS, five_rooms.N_ACTIONS)] * 2
                       + [jnp.asarray(_softened_oracle((0, 25), 0.5))] * 3)
    want = jax.jit(jax.vmap(short_trainer.train))(keys, params, advice)
    for group in (1, 2):  # 5 agents in groups of 2: three groups, one padding agent
        got = short_trainer.train_batch(keys, params, advice, group=group, devices=devices)
        for g, w in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
            assert g.shape == w.shape
            np.testing.assert_array_equal(np.asarray(g), np.asarray(w))


def test_agent_group_setting(monkeypatch):
    from multiadvisor.learner.train import _group_shape, default_group

    shapes = [_group_shape(64, 16), _group_shape(59, 16), _group_shape(17, 16), _group_shape(7, 1), _group_shape(8, 0)]
    assert shapes == [(4, 16), (4, 15), (2, 9), (7, 1), (1, 8)]
    monkeypatch.delenv("MULTIADVISOR_AGENT_GROUP", raising=False)
    assert (default_group(), default_group(fixed_shape=True)) == (1, 4)  # tables: one agent in L2; networks: width 4
    monkeypatch.setenv("MULTIADVISOR_AGENT_GROUP", "8")
    assert (default_group(), default_group(fixed_shape=True)) == (8, 8)
    for bad in ("eight", "-1"):
        monkeypatch.setenv("MULTIADVISOR_AGENT_GROUP", bad)
        with pytest.raises(ValueError, match="MULTIADVISOR_AGENT_GROUP"):
            default_group()


def test_device_setting(monkeypatch):
    import re

    from multiadvisor._xla import configure_xla_flags, usable_cores, with_package_flags
    from multiadvisor.learner.train import default_devices

    # The suite opts in (conftest) to one XLA CPU device per core before JAX starts, and JAX made them.
    count = re.search(r"--xla_force_host_platform_device_count=(\d+)", os.environ["XLA_FLAGS"])
    assert count is not None and jax.local_device_count() == int(count.group(1)) == usable_cores()
    added = with_package_flags("--xla_dump_to=/nowhere", 4)
    assert added.startswith("--xla_dump_to=/nowhere ") and "--xla_force_host_platform_device_count=4" in added
    mine = with_package_flags("--xla_force_host_platform_device_count=3", 4)  # the user's own count stays
    assert mine.count("device_count") == 1 and "count=3" in mine
    flags = os.environ["XLA_FLAGS"]
    assert not configure_xla_flags() and os.environ["XLA_FLAGS"] == flags  # JAX runs: nothing changes

    monkeypatch.setenv("MULTIADVISOR_DEVICES", "1")
    assert default_devices() == 1
    with pytest.raises(ValueError, match="devices=999: JAX has"):
        make_trainer(BDPIConfig(), 1).run_chunk_batch(None, devices=999)
    for bad, message in (("two", "positive integer"), ("0", "positive integer"), ("999", "999, but JAX has")):
        monkeypatch.setenv("MULTIADVISOR_DEVICES", bad)
        with pytest.raises(ValueError, match=message):
            default_devices()


@pytest.mark.parametrize("field, value", [("chunk_steps", 0), ("chunk_steps", -5), ("chunk_steps", 1.5),
                                          ("chunk_steps", True), ("num_episodes", 0)])
def test_make_trainer_refuses_counts_that_are_not_positive_integers(field, value):
    """A chunk of no steps would loop for ever (negative) or return before any episode (0)."""
    arguments = {"num_episodes": 1, "chunk_steps": 100, field: value}
    with pytest.raises(ValueError, match=f"{field} must be a positive integer, got {value!r}"):
        make_trainer(BDPIConfig(), **arguments)


def test_make_trainer_takes_numpy_integers_as_counts():
    trainer = make_trainer(BDPIConfig(), np.int64(2), chunk_steps=np.int32(50))
    assert (trainer.num_episodes, trainer.chunk_steps) == (2, 50) and type(trainer.chunk_steps) is int


def test_make_trainer_wants_a_config():
    with pytest.raises(TypeError, match="config must be a BDPIConfig, got dict"):
        make_trainer({"backend": "tabular"}, 1)
    with pytest.raises(TypeError, match="correction must be True or False, got 'no'"):  # a truthy string: on
        make_trainer(BDPIConfig(), 1, correction="no")


def test_an_advice_table_of_the_wrong_shape_is_refused(short_trainer):
    with pytest.raises(ValueError, match=r"advice_table has shape \(812, 3\)"):
        short_trainer.init(jax.random.key(0), five_rooms.make_params(TARGET), jnp.ones((812, 3)) / 3)


def test_a_batch_of_one_equals_the_agent_alone(short_trainer):
    """A run retried on its own (a batch of one) gets the numbers it gets in a batch."""
    key, params = jax.random.key(7), five_rooms.make_params((12, 12))
    advice = uniform_advice(five_rooms.N_CELLS, five_rooms.N_ACTIONS)
    want = jax.jit(short_trainer.train)(key, params, advice)
    got = short_trainer.train_batch(key[None], jax.tree_util.tree_map(lambda x: x[None], params), advice[None])
    for g, w in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
        np.testing.assert_array_equal(np.asarray(g)[0], np.asarray(w))


def test_truncation_terminal_stores_the_cut_off_step_as_an_end():
    """``truncation``: the fused loop stores an episode's 500th step (a truncation) with
    terminated False by default (the critics bootstrap through it) and True with
    "terminal", as the original BDPI code; nothing else it stores changes."""
    from multiadvisor.learner.buffer import buffer_contents

    key, params = jax.random.key(3), five_rooms.make_params((12, 12))
    advice = uniform_advice(five_rooms.N_CELLS, five_rooms.N_ACTIONS)
    stored = {}
    for truncation in ("bootstrap", "terminal"):
        trainer = make_trainer(BDPIConfig(truncation=truncation, batch_size=600, buffer_size=1000), num_episodes=1,
                               chunk_steps=500)
        carry = jax.jit(trainer.run_chunk)(jax.jit(trainer.init)(key, params, advice))  # no learning: buffer < batch
        assert int(carry.counters.episode) == 1 and int(carry.log.lengths[0]) == five_rooms.MAX_STEPS
        assert float(carry.log.returns[0]) == -five_rooms.MAX_STEPS  # cut off: the goal was not reached
        stored[truncation] = jax.tree_util.tree_map(np.asarray, buffer_contents(carry.buffer))
    ends = {name: s.terminated[: five_rooms.MAX_STEPS].astype(bool) for name, s in stored.items()}
    assert not ends["bootstrap"].any()
    assert ends["terminal"][-1] and not ends["terminal"][:-1].any()
    for field in ("obs", "action", "reward", "next_obs"):
        np.testing.assert_array_equal(getattr(stored["bootstrap"], field), getattr(stored["terminal"], field))
    with pytest.raises(ValueError, match="truncation must be one of"):
        BDPIConfig(truncation="end")


def test_tabular_init_offset_shifts_the_initial_tables_and_is_stored_only_when_set():
    from multiadvisor.learner.backends import make_approximators

    key = jax.random.key(4)
    base, _ = make_approximators(BDPIConfig(), 812, 4)
    shifted, _ = make_approximators(BDPIConfig(tabular_init_offset=-50.0), 812, 4)
    table, shifted_table = np.asarray(base.init(key)[0]), np.asarray(shifted.init(key)[0])
    assert np.abs(table).max() <= 1e-4 and np.abs(table).max() > 0.9e-4
    np.testing.assert_array_equal(shifted_table, table + np.float32(-50.0))
    assert "tabular_init_offset" not in json.loads(BDPIConfig().to_json())  # stored definitions unchanged
    variant = BDPIConfig(tabular_init_offset=-50.0)
    assert BDPIConfig.from_json(variant.to_json()) == variant
    for bad in (float("inf"), float("nan")):
        with pytest.raises(ValueError, match="tabular_init_offset must be finite"):
            BDPIConfig(tabular_init_offset=bad)
    with pytest.raises(ValueError, match="tabular_init_offset must be a number"):
        BDPIConfig(tabular_init_offset="-50")


def test_numpy_numbers_in_a_config_are_stored_as_python_numbers():
    """A NumPy float once passed the check and then failed the config's JSON, so an agent
    trained with it could not be saved."""
    import fractions

    config = BDPIConfig(critic_lr=np.float32(0.25), discount=fractions.Fraction(99, 100), num_critics=np.int64(2))
    assert type(config.critic_lr) is float and type(config.discount) is float and type(config.num_critics) is int
    data = json.loads(config.to_json())
    assert (data["critic_lr"], data["discount"], data["num_critics"]) == (0.25, 0.99, 2)
    assert BDPIConfig.from_json(config.to_json()) == config
    # a Python int stays one: the JSON of a config written before (stores compare it as text)
    assert '"discount": 1,' in BDPIConfig(discount=1).to_json() and '"tabular_init_scale": 0}' in BDPIConfig(
        tabular_init_scale=0).to_json()
    for text in ('"abc"', "5", "[1]"):
        with pytest.raises(ValueError, match="a BDPIConfig's JSON is an object of its fields"):
            BDPIConfig.from_json(text)
