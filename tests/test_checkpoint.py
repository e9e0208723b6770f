"""Agent checkpoints: save -> load round trips for both backends, with and without critics,
atomic writes, and a clear ValueError for every kind of bad file."""

from __future__ import annotations

import functools
import io
import json
import os
import re
import struct
import zipfile

import jax
import numpy as np
import pytest

from multiadvisor.learner import Agent, BDPIConfig, load_agent
from multiadvisor.learner.bdpi import init_agent, learn_step, make_learner
from multiadvisor.learner.buffer import ReplayBuffer, Transitions
from multiadvisor.learner.checkpoint import FORMAT

S, A = 812, 4
CONFIGS = {
    "tabular": BDPIConfig(backend="tabular", num_critics=2, batch_size=32, buffer_size=64),
    "neural": BDPIConfig(
        backend="neural", num_critics=2, critic_iterations=1, hidden_units=16, batch_size=32, buffer_size=64, gradient_steps=1
    ),
}


def _random_buffer(key, capacity: int) -> ReplayBuffer:
    """A full buffer of random transitions with uniform advice: enough for learn_step to
    move the actor away from its initial values."""
    k_obs, k_act, k_next, k_rew = jax.random.split(key, 4)
    data = Transitions(
        obs=jax.random.randint(k_obs, (capacity,), 0, S),
        action=jax.random.randint(k_act, (capacity,), 0, A),
        reward=jax.random.normal(k_rew, (capacity,)),
        next_obs=jax.random.randint(k_next, (capacity,), 0, S),
        terminated=np.zeros(capacity, bool),
        advice=np.full((capacity, A), 1.0 / A, np.float32),
    )
    return ReplayBuffer(data, np.int32(0), np.int32(capacity))


@pytest.fixture(scope="module", params=sorted(CONFIGS))
def agent(request) -> Agent:
    config = CONFIGS[request.param]
    learner = make_learner(config, S, A)
    state = init_agent(learner, jax.random.PRNGKey(0))
    buffer = _random_buffer(jax.random.PRNGKey(1), config.buffer_size)
    step = jax.jit(functools.partial(learn_step, learner, correction=True))
    for k in range(3):
        state, _ = step(state, buffer, jax.random.PRNGKey(10 + k), True)
    return Agent.from_training(learner, state, doors=(3, 17), seed=7, episodes=42)


@pytest.fixture(scope="module")
def saved(agent, tmp_path_factory):
    path = tmp_path_factory.mktemp(agent.config.backend) / "agent.npz"
    agent.save(path)
    return path


def test_round_trip_gives_identical_probabilities_on_every_state(agent, saved):
    loaded = load_agent(saved)
    expected = agent.advice_table()
    assert expected.shape == (S, A)
    assert not np.allclose(expected, 1.0 / A), "the fixture should have moved the actor"
    np.testing.assert_array_equal(loaded.advice_table(), expected)
    assert loaded.config == agent.config
    assert (loaded.doors, loaded.seed, loaded.episodes, loaded.family) == ((3, 17), 7, 42, "five_rooms")
    assert (loaded.num_observations, loaded.num_actions, loaded.index_inputs) == (S, A, True)
    assert not loaded.has_critics


def test_action_probabilities_shapes(agent):
    single = agent.action_probabilities(5)
    batch = agent.action_probabilities(np.array([5, 6, 7]))
    assert single.shape == (A,) and batch.shape == (3, A)
    np.testing.assert_allclose(batch.sum(axis=1), 1.0, rtol=1e-5)
    np.testing.assert_array_equal(batch[0], single)
    with pytest.raises(ValueError, match="0..811"):
        agent.action_probabilities(S)


def test_round_trip_with_critics_restores_the_whole_state(agent, tmp_path):
    path = tmp_path / "full.npz"
    agent.save(path, include_critics=True)
    loaded = load_agent(path)
    assert loaded.has_critics
    leaves, loaded_leaves = jax.tree_util.tree_leaves(agent.state), jax.tree_util.tree_leaves(loaded.state)
    assert len(leaves) == len(loaded_leaves)
    for a, b in zip(leaves, loaded_leaves):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert jax.tree_util.tree_structure(loaded.state) == jax.tree_util.tree_structure(agent.state)


def test_an_actor_only_agent_cannot_save_critics(saved, tmp_path):
    with pytest.raises(ValueError, match="no critics"):
        load_agent(saved).save(tmp_path / "x.npz", include_critics=True)
    assert not (tmp_path / "x.npz").exists()


def test_atomic_write_leaves_no_temporary_files(agent, tmp_path, monkeypatch):
    path = tmp_path / "agent.npz"
    agent.save(path)
    agent.save(path)  # overwriting is fine
    assert os.listdir(tmp_path) == ["agent.npz"]
    before = path.read_bytes()

    def crash(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(np, "savez", crash)
    with pytest.raises(RuntimeError, match="disk full"):
        agent.save(path)
    assert os.listdir(tmp_path) == ["agent.npz"]
    assert path.read_bytes() == before  # the old checkpoint is intact


def _arrays(path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as loaded:
        return {name: loaded[name] for name in loaded.files}


def _expect_error(path, message: str):
    with pytest.raises(ValueError, match=re.escape(str(path)) + ".*" + message):
        load_agent(path)


def test_truncated_and_random_files_raise(saved, tmp_path):
    data = saved.read_bytes()
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(data[: len(data) // 2])
    _expect_error(truncated, "truncated or corrupt")
    noise = tmp_path / "noise.npz"
    noise.write_bytes(np.random.default_rng(0).bytes(4096))
    _expect_error(noise, "not an .npz archive")
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    _expect_error(empty, "not an .npz archive")
    zip_noise = tmp_path / "zip_noise.npz"  # looks like a zip, is not one
    zip_noise.write_bytes(b"PK\x03\x04" + np.random.default_rng(1).bytes(4096))
    _expect_error(zip_noise, "truncated or corrupt")
    damaged = tmp_path / "damaged.npz"  # "PK" and two bytes of noise: np.load reads it as a pickle
    damaged.write_bytes(data[:2] + b"\x00\x00" + data[4:])
    _expect_error(damaged, r"truncated or corrupt\): its zip header is damaged")
    _expect_error(tmp_path / "missing.npz", "no such checkpoint")
    _expect_error(tmp_path, "is a directory, not an agent checkpoint")
    bare = tmp_path / "bare.npy"
    np.save(bare, np.zeros(3))
    _expect_error(bare, "not an .npz archive")


def test_foreign_and_pickled_npz_raise(saved, tmp_path):
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, weights=np.zeros((3, 3)))
    _expect_error(foreign, "not a multiadvisor checkpoint")
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, **_arrays(saved), payload=np.array([{"x": 1}], dtype=object))
    _expect_error(pickled, "object array \\(pickled data\\)")


@pytest.mark.parametrize("version, message", [(2, "newer than this multiadvisor reads"), (0, "unsupported checkpoint format_version 0")])
def test_wrong_format_version_raises(saved, tmp_path, version, message):
    path = tmp_path / "version.npz"
    np.savez(path, **{**_arrays(saved), "format_version": np.asarray(version)})
    _expect_error(path, message)


def test_missing_misshapen_and_extra_arrays_raise(saved, tmp_path):
    arrays = _arrays(saved)
    actor_name = next(name for name in arrays if name.startswith("actor"))
    missing = tmp_path / "missing_array.npz"
    np.savez(missing, **{k: v for k, v in arrays.items() if k != actor_name})
    _expect_error(missing, f"missing the array '{actor_name}'")
    misshapen = tmp_path / "misshapen.npz"
    np.savez(misshapen, **{**arrays, actor_name: arrays[actor_name][:3]})
    _expect_error(misshapen, f"array '{actor_name}' has shape")
    extra = tmp_path / "extra.npz"
    np.savez(extra, **arrays, **{"critics/q_a": np.zeros(3)})
    _expect_error(extra, "unexpected arrays")
    assert str(arrays["format"]) == FORMAT


@pytest.mark.parametrize("doors", [[None, None], ["3", 17], [True, 17], [3.5, 17]])
def test_malformed_doors_in_the_meta_raise(saved, tmp_path, doors):
    arrays = _arrays(saved)
    meta = json.loads(str(arrays["meta_json"]))
    path = tmp_path / "doors.npz"
    np.savez(path, **{**arrays, "meta_json": np.asarray(json.dumps({**meta, "doors": doors}))})
    _expect_error(path, "field 'doors' is malformed")


def _patch_zip_headers(data: bytes, local: int, central: int, value: int) -> bytes:
    """``data`` (a zip archive) with the 2-byte field at offset ``local`` of every local header
    and ``central`` of every central directory entry set to ``value``."""
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        infos, position = archive.infolist(), archive.start_dir
    patched = bytearray(data)
    for info in infos:
        assert patched[info.header_offset:info.header_offset + 4] == b"PK\x03\x04"
        struct.pack_into("<H", patched, info.header_offset + local, value)
    for _ in infos:
        assert patched[position:position + 4] == b"PK\x01\x02"
        struct.pack_into("<H", patched, position + central, value)
        name, extra, comment = struct.unpack_from("<HHH", patched, position + 28)
        position += 46 + name + extra + comment
    return bytes(patched)


@pytest.mark.parametrize("local, central, value, message", [
    (8, 10, 99, "compression method is not supported"),  # zipfile: NotImplementedError
    (6, 8, 0x1, "is encrypted"),  # the encryption flag bit: RuntimeError
])
def test_an_unsupported_compression_or_an_encrypted_member_raises(saved, tmp_path, local, central, value, message):
    from multiadvisor.learner import resume

    path = tmp_path / "crafted.npz"
    path.write_bytes(_patch_zip_headers(saved.read_bytes(), local, central, value))
    _expect_error(path, "not a readable .npz archive.*" + message)  # an advisor
    with pytest.raises(ValueError, match=re.escape(str(path)) + ".*not a readable .npz archive.*" + message):
        resume.load_carry(path, None, {})  # a resume file: read before the template is looked at


@pytest.mark.parametrize("field, value, message", [
    ("family", None, "field 'family' is malformed: None"),
    ("family", 3, "field 'family' is malformed: 3"),
    ("member", 676, r"field 'member': a member of the five_rooms family must be an integer in 0\.\.675; got 676"),
    ("member", -1, r"field 'member': a member of the five_rooms family must be an integer in 0\.\.675; got -1"),
])
def test_a_malformed_family_or_a_member_outside_its_family_raises(saved, tmp_path, field, value, message):
    arrays = _arrays(saved)
    meta = json.loads(str(arrays["meta_json"]))
    path = tmp_path / "meta.npz"
    np.savez(path, **{**arrays, "meta_json": np.asarray(json.dumps({**meta, field: value}))})
    _expect_error(path, message)
    # a family this process has not registered cannot be checked: its member is taken as it is
    np.savez(path, **{**arrays, "meta_json": np.asarray(json.dumps({**meta, "family": "elsewhere", "member": 5000}))})
    assert (load_agent(path).family, load_agent(path).member) == ("elsewhere", 5000)


@pytest.mark.parametrize("change, message", [
    ({"doors": [99, 0]}, r"field 'doors': doors must be a pair \(i, j\) of integers, each in 0\.\.25"),
    ({"doors": [1, 2, 3]}, r"field 'doors': doors must be a pair"),
    ({"doors": [0, 0], "member": 98}, r"field 'doors' \[0, 0\] disagrees with checkpoint meta_json field 'member' 98 \(member 98 is doors \(3, 20\)\)"),
    ({"family": "offices", "member": 3, "num_observations": 256},
     r"field 'doors' is set, but the offices family has no door configurations"),
    ({"family": "offices", "member": 3}, r"checkpoint of the offices family declares 812 observations and 4 actions; "
                                         r"the family has 256 observations and 4 actions"),
    ({"episodes": -3}, r"field 'episodes' must be at least 1, got -3"),
    ({"seed": -7}, r"field 'seed' must be an integer in 0 \.\. 2\*\*32 - 1, got -7"),
    ({"seed": 2**32}, r"field 'seed' must be an integer in 0 \.\. 2\*\*32 - 1"),
])
def test_meta_that_contradicts_its_task_raises(saved, tmp_path, change, message):
    """An advisor's task, as its meta states it, is what train and the studies read: a door
    pair outside Five Rooms, or one that is not its member's, is refused, naming the file."""
    arrays = _arrays(saved)
    meta = json.loads(str(arrays["meta_json"]))
    path = tmp_path / "meta.npz"
    np.savez(path, **{**arrays, "meta_json": np.asarray(json.dumps({**meta, **change}))})
    _expect_error(path, message)


def test_a_long_but_valid_file_name_is_written(agent, tmp_path):
    path = tmp_path / ("a" * 250 + ".npz")  # 254 bytes: a temporary name that adds the name to itself would not fit
    agent.save(path)
    assert os.listdir(tmp_path) == [path.name]
    np.testing.assert_array_equal(load_agent(path).advice_table(), agent.advice_table())


def test_a_config_without_biases_beside_biases_that_moved_raises(saved, tmp_path):
    """network_biases = false says training held b1 and b2 at 0: a file whose biases are not
    0 contradicts its own config (edited by hand, or its config replaced), and is refused."""
    arrays = _arrays(saved)
    config = json.loads(str(arrays["config_json"]))
    if config["backend"] != "neural":
        pytest.skip("tables have no biases")
    assert np.any(arrays["actor/b2"])  # trained with biases: they moved
    path = tmp_path / "biases.npz"
    np.savez(path, **{**arrays, "config_json": np.asarray(json.dumps({**config, "network_biases": False}))})
    _expect_error(path, r"network_biases = false, yet its actor/b\d is not 0")
    zeroed = {name: np.zeros_like(a) if name.rsplit("/", 1)[-1] in ("b1", "b2") else a for name, a in arrays.items()}
    np.savez(path, **{**zeroed, "config_json": np.asarray(json.dumps({**config, "network_biases": False}))})
    assert not load_agent(path).config.network_biases


@pytest.mark.parametrize("fields, message", [
    ({"doors": (40, 1)}, r"^Agent.from_training: doors: doors must be a pair \(i, j\) of integers, each in 0\.\.25"),
    ({"doors": "3,20"}, r"^doors must be a pair \(i, j\) of door indices, got '3,20'"),
    ({"doors": (3, 20), "member": 5}, r"^Agent.from_training: doors \[3, 20\] disagrees with member 5 \(member 5 is doors"),
    ({"member": 9999}, r"^Agent.from_training: member: "),
    ({"seed": -1}, r"^Agent.from_training: seed must be an integer in 0 \.\. 2\*\*32 - 1, got -1"),
    ({"episodes": 0}, r"^Agent.from_training: episodes must be at least 1, got 0"),
    ({"family": "offices"}, r"^Agent.from_training: the agent of the offices family declares 812 observations"),
])
def test_from_training_refuses_what_load_agent_would(fields, message):
    """A trained agent whose provenance load_agent would refuse is refused when it is made, not
    after a file has been written that cannot be read back."""
    learner = make_learner(CONFIGS["tabular"], S, A)
    state = init_agent(learner, jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=message):
        Agent.from_training(learner, state, **fields)


def test_from_training_takes_numpy_integers_and_a_family_object(tmp_path):
    from multiadvisor.families import get_family

    learner = make_learner(CONFIGS["tabular"], S, A)
    state = init_agent(learner, jax.random.PRNGKey(0))
    agent = Agent.from_training(learner, state, doors=np.array([3, 20]), seed=np.uint32(7), episodes=np.int64(5),
                                family=get_family("five_rooms"), member=np.int32(98))
    assert (agent.doors, agent.seed, agent.episodes, agent.family, agent.member) == ((3, 20), 7, 5, "five_rooms", 98)
    import jax.numpy as jnp  # JAX scalars too, as the environment's parameters hold them

    again = Agent.from_training(learner, state, doors=jnp.array([3, 20]), seed=jnp.uint32(7), episodes=jnp.int32(5),
                                member=jnp.int32(98))
    assert (again.doors, again.seed, again.episodes, again.member) == ((3, 20), 7, 5, 98)
    with pytest.raises(ValueError, match=r"doors must be a pair \(i, j\) of door indices"):
        Agent.from_training(learner, state, doors=np.array([3.0, 20.0]))
    agent.save(tmp_path / "a.npz")
    assert load_agent(tmp_path / "a.npz").member == 98


def test_save_refuses_a_folder_a_bad_flag_and_an_edited_provenance(agent, tmp_path):
    import dataclasses

    folder = str(tmp_path / "agents") + "/"
    with pytest.raises(ValueError, match="names a folder; give the checkpoint's file name"):
        agent.save(folder)
    with pytest.raises(TypeError, match="include_critics must be True or False, got 'no'"):
        agent.save(tmp_path / "a.npz", include_critics="no")
    with pytest.raises(ValueError, match=r"b.npz: not saved: episodes must be at least 1, got 0"):
        dataclasses.replace(agent, episodes=0).save(tmp_path / "b.npz")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("value", [np.nan, np.inf, -0.5])
def test_an_actor_that_is_not_finite_or_negative_raises(saved, tmp_path, value):
    """NaN weights, or a table with a negative probability, would advise with NaN or
    impossible probabilities: refused on load, naming the file (negative weights are fine)."""
    arrays = _arrays(saved)
    neural = json.loads(str(arrays["config_json"]))["backend"] == "neural"
    name = "actor/w2" if neural else "actor"
    assert name in arrays, sorted(arrays)
    if neural and value < 0:
        pytest.skip("a network's weights may be negative")
    broken = arrays[name].copy()
    broken.reshape(-1)[0] = value
    path = tmp_path / "actor.npz"
    np.savez(path, **{**arrays, name: broken})
    _expect_error(path, "its actor's weights must be finite" if neural else "its actor must hold finite, non-negative probabilities")


def test_a_table_whose_rows_are_not_distributions_raises(saved, tmp_path):
    """A tabular actor of 5.0 everywhere would give action_probabilities [5, 5, 5, 5] and
    outweigh the other advisors of Eq. 7's average: refused on load, naming the file and row."""
    arrays = _arrays(saved)
    if json.loads(str(arrays["config_json"]))["backend"] == "neural":
        pytest.skip("a network's softmax sums to 1 whatever its weights")
    path = tmp_path / "scaled.npz"
    np.savez(path, **{**arrays, "actor": np.full_like(arrays["actor"], 5.0)})
    _expect_error(path, "its actor is not a probability distribution at row 0: its probabilities sum to 20")
    drifted = arrays["actor"].copy()
    drifted[3] *= 1.0005  # float32 drift of the actor updates is far below the tolerance
    np.savez(path, **{**arrays, "actor": drifted})
    load_agent(path)
