"""Resumable training: a run stopped at a chunk boundary and resumed from its checkpoint ends
with the episode rows and agent of the run never stopped, bit for bit (tabular, small neural,
a batch of agents, and ``multiadvisor train`` killed with SIGKILL); checkpoints of other
runs and damaged files are refused."""

from __future__ import annotations

import csv
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from multiadvisor.envs import five_rooms
from multiadvisor.learner import load_agent
from multiadvisor.learner.config import BDPIConfig
from multiadvisor.learner.resume import NUMERICS_KEY, digest, load_carry, run_resumable, save_carry
from multiadvisor.learner.train import make_trainer, uniform_advice

SMALL = BDPIConfig(backend="neural", num_critics=2, critic_iterations=1, gradient_steps=2, hidden_units=16,
                   batch_size=32, buffer_size=512)  # tests/test_neural_training.py's reduced configuration


def _assert_same(a, b):
    leaves_a, tree_a = jax.tree_util.tree_flatten(a)
    leaves_b, tree_b = jax.tree_util.tree_flatten(b)
    assert tree_a == tree_b
    for x, y in zip(leaves_a, leaves_b):
        if jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _single(config, episodes, seed, doors=(12, 12), chunk_steps=100):
    trainer = make_trainer(config, episodes, chunk_steps=chunk_steps)
    init = jax.jit(trainer.init)
    start = lambda: init(jax.random.key(seed), five_rooms.make_params(doors), uniform_advice(812, 4))  # noqa: E731
    return trainer, start, jax.jit(trainer.run_chunk), lambda c: bool(trainer.finished(c))


@pytest.mark.parametrize("config", [BDPIConfig(), SMALL], ids=["tabular", "neural"])
def test_a_run_stopped_after_k_chunks_and_resumed_matches_the_uninterrupted_run(config, tmp_path):
    trainer, start, chunk, finished = _single(config, episodes=3, seed=5)
    whole, done = run_resumable(start, chunk, finished, None, {})
    assert done and int(whole.counters.episode) == 3
    path, fingerprint = tmp_path / "run.resume.npz", {"run": "x"}
    stopped, done = run_resumable(start, chunk, finished, path, fingerprint, stop_after_chunks=7)
    assert not done and path.is_file() and 0 < int(stopped.counters.env_steps) == 700
    stops = 0
    while not done:  # several interruptions, each after a few chunks
        resumed, done = run_resumable(start, chunk, finished, path, fingerprint, every_s=1e9, stop_after_chunks=4)
        stops += 1
    assert stops > 1
    _assert_same(whole, resumed)  # agent with Adam moments, buffer, key, env, counters, log


def test_a_batch_of_neural_agents_resumes_bit_for_bit(tmp_path):
    trainer = make_trainer(SMALL, 2, chunk_steps=150)
    keys = jnp.stack([jax.random.key(1), jax.random.key(2)])
    params = jax.tree_util.tree_map(lambda *x: jnp.stack(x), five_rooms.make_params((12, 12)), five_rooms.make_params((3, 20)))
    init = jax.jit(jax.vmap(trainer.init))
    start = lambda: init(keys, params, jnp.stack([uniform_advice(812, 4)] * 2))  # noqa: E731
    chunk = jax.jit(lambda c: trainer.run_chunk_batch(c, group=2, devices=1))
    finished = lambda c: bool(jnp.all(trainer.finished(c)))  # noqa: E731
    whole, _ = run_resumable(start, chunk, finished, None, {})
    path = tmp_path / "batch.npz"
    _, done = run_resumable(start, chunk, finished, path, {}, stop_after_chunks=3)
    assert not done
    resumed, done = run_resumable(start, chunk, finished, path, {})
    assert done
    _assert_same(whole, resumed)


def test_saves_come_every_interval_at_chunk_boundaries(tmp_path):
    _, start, chunk, finished = _single(BDPIConfig(), episodes=2, seed=0)
    now = [0.0]

    def clock():  # each chunk takes 10 "seconds"
        now[0] += 10.0
        return now[0]

    saved = []
    run_resumable(start, chunk, finished, tmp_path / "c.npz", {}, every_s=25.0,
                  on_save=lambda c: saved.append(int(c.counters.env_steps)), clock=clock)
    assert saved == [300, 600, 900]  # 10 chunks of 100 steps; a finished run is not saved


def test_a_resumed_run_keeps_the_history_of_the_processes_that_computed_it(tmp_path):
    """``history``: each process's code version and time, carried in the checkpoints; a
    checkpoint written without it stands for one earlier process of unknown code and time."""
    from multiadvisor.learner.resume import load_history

    _, start, run_chunk, finished = _single(BDPIConfig(), episodes=2, seed=0)
    now = [0.0]

    def chunk(carry):  # each chunk takes 20 "seconds"
        now[0] += 20.0
        return run_chunk(carry)

    clock = lambda: now[0]  # noqa: E731
    path, history = tmp_path / "c.npz", []
    run_resumable(start, chunk, finished, path, {}, every_s=0, stop_after_chunks=2, clock=clock,
                  history=history, code_version="v1")
    assert history == load_history(path) == [{"code_version": "v1", "seconds": 40.0}]
    _, done = run_resumable(start, chunk, finished, path, {}, every_s=0, stop_after_chunks=1, clock=clock,
                            history=history, code_version="v2")
    assert not done and load_history(path) == [{"code_version": "v1", "seconds": 40.0},
                                               {"code_version": "v2", "seconds": 20.0}]
    carry, _ = run_resumable(start, chunk, finished, path, {}, every_s=1e9, clock=clock)  # no history kept
    save_carry(path, carry, {})  # as a checkpoint of an older version, without one
    assert load_history(path) == [{"code_version": None, "seconds": None}]
    run_resumable(start, chunk, finished, path, {}, every_s=1e9, clock=clock, history=history, code_version="v3")
    assert history[0] == {"code_version": None, "seconds": None} and history[1]["code_version"] == "v3"


def test_refuses_another_runs_checkpoint_and_damaged_files(tmp_path):
    trainer, start, chunk, finished = _single(BDPIConfig(), episodes=1, seed=0)
    carry = start()
    path = tmp_path / "c.npz"
    save_carry(path, carry, {"seed": 0, "episodes": 1})
    template = jax.eval_shape(start)
    _assert_same(load_carry(path, template, {"seed": 0, "episodes": 1}), carry)
    with pytest.raises(ValueError, match=r"another run \(seed: checkpoint 0, now 1\)"):
        load_carry(path, template, {"seed": 1, "episodes": 1})
    with pytest.raises(ValueError, match="another run"):
        run_resumable(start, chunk, finished, path, {"seed": 1, "episodes": 1})
    # what computed the carry: refused elsewhere with its own message; a checkpoint saved
    # without the entry resumes anywhere
    machine = {"seed": 0, "episodes": 1, NUMERICS_KEY: {"device": "CPU A", "jax": "0.10.2"}}
    save_carry(path, carry, machine)
    _assert_same(load_carry(path, template, machine), carry)
    with pytest.raises(ValueError, match=r"another kind of machine \(device: checkpoint 'CPU A', now 'CPU B'\)"):
        load_carry(path, template, {**machine, NUMERICS_KEY: {"device": "CPU B", "jax": "0.10.2"}})
    with pytest.raises(ValueError, match=r"another run \(seed: checkpoint 0, now 1\)"):
        load_carry(path, template, {**machine, "seed": 1})
    with pytest.raises(ValueError, match=r"another run \(seed: checkpoint 0, now 1\)\; delete"):  # not the machine
        load_carry(path, template, {**machine, "seed": 1, NUMERICS_KEY: {"device": "CPU B", "jax": "0.10.2"}})
    versioned = {**machine, "jax": "0.10.2"}  # the commands record JAX's version beside the numerics too
    save_carry(path, carry, versioned)
    with pytest.raises(ValueError, match=r"other software or another kind of machine \(jax: checkpoint '0\.10\.2', "
                                         r"now '0\.10\.3'\)"):  # no argument of the run would change it
        load_carry(path, template, {**versioned, "jax": "0.10.3"})
    with open(path, "rb") as handle:
        arrays = dict(np.load(handle, allow_pickle=False))
    np.savez(path, **{**arrays, "fingerprint_json": np.asarray("[1, 2]")})
    with pytest.raises(ValueError, match="fingerprint is not an object"):
        load_carry(path, template, machine)
    save_carry(path, carry, machine)
    _assert_same(load_carry(path, template, {"seed": 0, "episodes": 1}), carry)  # a caller that does not say
    save_carry(path, carry, {"seed": 0, "episodes": 1})
    _assert_same(load_carry(path, template, machine), carry)
    _, other, _, _ = _single(SMALL, episodes=1, seed=0)
    with pytest.raises(ValueError, match="has shape|missing the array|unexpected arrays"):
        load_carry(path, jax.eval_shape(other), {"seed": 0, "episodes": 1})
    truncated = tmp_path / "t.npz"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(ValueError, match="truncated or corrupt"):
        load_carry(truncated, template, {"seed": 0, "episodes": 1})
    foreign = tmp_path / "f.npz"
    np.savez(foreign, x=np.zeros(3))
    with pytest.raises(ValueError, match="not a multiadvisor training checkpoint"):
        load_carry(foreign, template, {})
    assert digest(np.zeros(3, np.float32)) != digest(np.zeros(3, np.float64))


def _cli(*args):
    code = "from multiadvisor.cli import main; import sys; sys.exit(main(sys.argv[1:]))"
    return [sys.executable, "-c", code, "train", "--doors", "3,20", "--episodes", "30", "--seed", "2",
            "--no-progress", *args]


def _rows(path):
    with open(path, newline="") as handle:
        return list(csv.reader(handle))


def test_train_killed_with_sigkill_resumes_to_the_rows_of_an_uninterrupted_run(tmp_path):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    whole = tmp_path / "whole"
    subprocess.run(_cli("--out", str(whole / "a.npz"), "--log", str(whole / "e.csv"), "--no-resume"),
                   check=True, env=env, timeout=300)
    cut = tmp_path / "cut"
    args = _cli("--out", str(cut / "a.npz"), "--log", str(cut / "e.csv"), "--checkpoint-every", "0")
    state = cut / "a.resume.npz"
    process = subprocess.Popen(args, env=env)
    try:
        deadline = time.monotonic() + 240
        while not state.exists() and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert state.exists(), "no checkpoint was written"
        process.send_signal(signal.SIGKILL)
    finally:
        process.wait(timeout=60)
    if process.returncode == 0:
        pytest.skip("the run finished before it could be killed")
    assert process.returncode == -signal.SIGKILL and not (cut / "e.csv").exists() and state.exists()
    subprocess.run(args, check=True, env=env, timeout=300)
    assert _rows(cut / "e.csv") == _rows(whole / "e.csv")
    assert max(float(row[1]) for row in _rows(whole / "e.csv")[1:]) > 0  # it learned: the goal is reached
    np.testing.assert_array_equal(load_agent(cut / "a.npz").actor, load_agent(whole / "a.npz").actor)
    assert not state.exists()  # removed once the results are written
    # a checkpoint of other arguments is refused with a clear message
    save_carry(state, {"x": np.zeros(1)}, {"command": "train"})
    failed = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300)
    assert failed.returncode == 2 and "a training checkpoint of another run" in failed.stderr


def test_the_horizon_experiment_resumes_into_the_rows_of_an_uninterrupted_run(tmp_path, capsys, monkeypatch):
    """multiadvisor horizon's loop on the reduced network: stopped after its first chunk (the
    partial CSV holds the episodes so far), resumed, recorded exactly as a run never stopped."""
    from multiadvisor.experiments.horizon import HorizonRun, run_horizon
    from multiadvisor.experiments.provenance import carry_numerics, current
    from multiadvisor.experiments.runner import code_version
    from multiadvisor.experiments.store import ResultsStore

    small = {k: getattr(SMALL, k) for k in ("num_critics", "critic_iterations", "gradient_steps", "hidden_units",
                                               "batch_size", "buffer_size")}
    runs = [HorizonRun((12, 12), 4)]
    common = dict(episodes=2, runs=runs, progress=False, say=lambda _: None, overrides=small)
    assert run_horizon(tmp_path / "whole.sqlite", every_s=1e9, **common) == 1
    cut = tmp_path / "cut.sqlite"
    assert run_horizon(cut, every_s=0, stop_after_chunks=1, **common) == 0
    partial = tmp_path / "cut-partial" / "neural-horizon-reduced" / "doors-12-12-seed4.csv"
    assert len(_rows(partial)) == 2  # header and episode 1 (500 steps: the first chunk)
    state = tmp_path / "cut-agents" / "neural-horizon-reduced" / "doors-12-12-seed4.resume.npz"
    assert state.is_file()
    with np.load(state, allow_pickle=False) as saved:  # it says what computed it
        computed = json.loads(str(saved["fingerprint_json"]))[NUMERICS_KEY]
    assert computed == carry_numerics(fixed_shape=False, neural=True) and computed["device"] == current()["device"]
    _inspect_state(state, capsys)
    kept = tmp_path / "episode-1.csv"
    kept.write_bytes(partial.read_bytes())
    # as if an earlier process of other code had computed the first chunk in 1 000 s
    with np.load(state, allow_pickle=False) as saved:
        entries = {k: saved[k] for k in saved.files}
    (first,) = json.loads(str(entries["history_json"]))
    assert first["code_version"] == code_version() and first["seconds"] > 0
    entries["history_json"] = np.asarray(json.dumps([{"code_version": "0.0.0+earlier", "seconds": 1000.0}]))
    with open(state, "wb") as handle:
        np.savez(handle, **entries)
    assert run_horizon(cut, every_s=0, **common) == 1
    assert not partial.exists()
    with ResultsStore.open_existing(cut) as store:
        (run,) = store.runs()
    assert run["code_version"] == f"0.0.0+earlier, {code_version()}"  # every code that computed it
    assert 1000.0 < run["wall_s"] < 1000.0 + 600.0  # the times of both processes
    agent = tmp_path / "cut-agents" / "neural-horizon-reduced" / "doors-12-12-seed4.npz"
    with pytest.raises(SystemExit) as refused:  # an agent, not a training state: a message, not a KeyError
        _script("horizon_state").main([str(agent)])
    assert refused.value.code == 2 and "not a training state" in capsys.readouterr().err
    rows = []
    for db in (tmp_path / "whole.sqlite", cut):
        with ResultsStore.open_existing(db) as store:
            (run,) = store.runs()
            rows.append(store.episodes(run["id"]))
            assert len(store.advisor_entropy()) == 1 and run["backend"] == "neural"
            # where it was computed (its CPU model, compared when it resumes)
            recorded = store.provenances()[run["provenance_id"]]
            assert recorded["device"] == current()["device"]
            assert "neural_shape" not in recorded["jax_config_json"]  # one agent alone: no batch shape
    for field in rows[0]:
        np.testing.assert_array_equal(rows[0][field], rows[1][field])
    # scripts/horizon_plot.py draws the recorded run and the partial curve
    plot = _script("horizon_plot")
    np.testing.assert_array_equal(plot.running_median(np.array([-500.0, 0.0, 40.0, -500.0]), 2),
                                  [-500.0, -250.0, 20.0, -230.0])
    capsys.readouterr()
    plot.main(["--db", str(cut), "--csv", f"episode 1={kept}", "--out", str(tmp_path / "curves.png")])
    assert capsys.readouterr().out.strip().endswith("curves.png: 2 curves")
    plot.main(["--db", str(cut), "--db", str(tmp_path / "whole.sqlite"), "--out", str(tmp_path / "curves.png")])
    assert capsys.readouterr().out.strip().endswith("curves.png: 2 curves")  # a run of each store
    assert (tmp_path / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # scripts/horizon_table.py: the README's tables, rows without the goal merged
    monkeypatch.syspath_prepend(str(pathlib.Path(__file__).parents[1] / "scripts"))
    table = _script("horizon_table")
    reached = np.array([False] * 25 + [True] + [False] * 4 + [False] * 10 + [False] * 3)
    assert table.blocks(reached, 10) == [(0, 19), (20, 29), (30, 42)]
    assert table.blocks(np.array([True, False, False]), 1) == [(0, 0), (1, 2)]
    log = {"return": np.array([-500.0, 40.0, -500.0]), "length": np.array([500.0, 61.0, 500.0]),
           "env_steps": np.array([500.0, 561.0, 1061.0])}
    assert table.describe("x", log, 2).splitlines() == [
        "x: 3 episodes, 1061 environment steps; the goal in 1 episode, the first 2 (40), the best 2 (40: 61 steps)",
        "", "| episodes | reach the goal | mean return | best |", "|---|---:|---:|---:|",
        "| 1-2 | 1 of 2 | -230 | 40 |", "| 3-3 | 0 of 1 | -500 | -500 |"]
    # the goal reached on the 500th step: as long as a cut-off episode, but it reached the goal
    last_step = {"return": np.array([-399.0]), "length": np.array([500.0]), "env_steps": np.array([500.0])}
    assert table.describe("y", last_step, 1).splitlines()[0] == (
        "y: 1 episode, 500 environment steps; the goal in 1 episode, the first 1 (-399), the best 1 (-399: 500 steps)")
    capsys.readouterr()
    table.main(["--db", str(cut), "--csv", f"episode 1={kept}"])
    printed = capsys.readouterr().out
    assert printed.startswith("doors-12-12-seed4 (reduced): 2 episodes, 1000 environment steps; the goal never reached")
    assert "\nepisode 1: 1 episode, 500 environment steps" in printed


def test_horizon_processes_that_share_a_store_each_record_their_own_runs(tmp_path):
    """``multiadvisor horizon --runs``: the named runs only, in the plan's order; an unknown
    name is refused with the known ones; two selections record into one study (its
    definition is the whole plan, whichever runs a process computes)."""
    from multiadvisor.experiments.horizon import plan, run_horizon, select
    from multiadvisor.experiments.store import ResultsStore

    assert [r.run_key for r in select(["doors-3-20-seed0", "doors-12-12-seed1"])] == [
        "doors-12-12-seed1", "doors-3-20-seed0"]
    assert select([]) == plan()
    with pytest.raises(ValueError, match="doors-12-12-seed9.*the runs are doors-12-12-seed0"):
        select(["doors-12-12-seed9"])
    from multiadvisor.cli import main

    assert main(["horizon", "--truncation", "end", "--db", str(tmp_path / "x.sqlite")]) == 2  # refused, nothing written
    assert main(["horizon", "--init", "he", "--db", str(tmp_path / "x.sqlite")]) == 2
    assert main(["horizon", "--actor-adam-scale", "0", "--db", str(tmp_path / "x.sqlite")]) == 2
    # each variant of the paper configuration is its own study profile, named by what it changes
    from multiadvisor.experiments.horizon import profile_name

    assert profile_name({"init": "glorot", "truncation": "bootstrap", "actor_adam_scale": 1.0}) == "paper"
    assert profile_name({"init": "torch", "truncation": "terminal"}) == "paper-init-torch-truncation-terminal"
    assert profile_name({"actor_adam_scale": 0.1}) == "paper-actor-adam-scale-0.1"
    assert profile_name({"actor_adam_scale": 2}) == profile_name({"actor_adam_scale": 2.0}) == "paper-actor-adam-scale-2.0"
    with pytest.raises(ValueError, match="unknown horizon variant field"):
        profile_name({"adam_lr": 1e-3})
    assert not (tmp_path / "x.sqlite").exists()
    small = {k: getattr(SMALL, k) for k in ("num_critics", "critic_iterations", "gradient_steps", "hidden_units",
                                               "batch_size", "buffer_size")}
    common = dict(episodes=1, progress=False, say=lambda _: None, overrides=small, every_s=1e9)
    db = tmp_path / "shared.sqlite"
    assert run_horizon(db, runs=select(["doors-20-3-seed0"]), **common) == 1
    assert run_horizon(db, runs=select(["doors-12-12-seed2"]), **common) == 1
    with ResultsStore.open_existing(db) as store:
        assert sorted(r["run_key"] for r in store.runs()) == ["doors-12-12-seed2", "doors-20-3-seed0"]
        assert len(store.studies()) == 1
    with pytest.raises(ValueError, match="different definition.*here: give another --db"):
        run_horizon(db, runs=select(["doors-12-12-seed0"]), **{**common, "episodes": 2})
    # a run started again from its first step (its state deleted) keeps the earlier partial curve
    said = []
    stop = dict(common, episodes=2, every_s=0, stop_after_chunks=1, say=said.append)  # stops after episode 1
    run, again = select(["doors-3-20-seed0"]), tmp_path / "again.sqlite"
    assert run_horizon(again, runs=run, **stop) == 0
    folder = tmp_path / "again-partial" / "neural-horizon-reduced"
    earlier = (folder / "doors-3-20-seed0.csv").read_bytes()
    (tmp_path / "again-agents" / "neural-horizon-reduced" / "doors-3-20-seed0.resume.npz").unlink()
    assert run_horizon(again, runs=run, **stop) == 0
    assert (folder / "doors-3-20-seed0.previous.csv").read_bytes() == earlier
    assert any("is kept as" in line and "doors-3-20-seed0.previous.csv" in line for line in said)
    assert (folder / "doors-3-20-seed0.csv").is_file()


def _script(name: str):
    """A module of scripts/ loaded from its file."""
    import importlib.util

    path = pathlib.Path(__file__).parents[1] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _inspect_state(state, capsys):
    """scripts/horizon_state.py on a run stopped after its first chunk (500 steps, the goal
    not reached): what it reads off the saved state."""
    module = _script("horizon_state")
    capsys.readouterr()
    module.main([str(state)])
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("doors (12, 12): environment step 500, episode 1; 742 free cells")
    assert "(500 transitions)" in lines[0] and lines[0].endswith("the goal in the buffer: False")
    assert [line.split(":")[0] for line in lines[1:]] == [
        "critics q_a", "critics q_b", "max_a Q^A against the distance to the goal (mean over the critics)",
        "Eq. 1 errors of Q^A over the buffer", "actor"]
    assert "into the goal none, the others" in lines[4]
    assert "(500th, no goal; 1 in the buffer) as ends" in lines[4]  # episode 1 was cut off at step 500
    assert "most probable action: up" in lines[5]
    module.main([str(state), "--step"])
    step = capsys.readouterr().out.splitlines()[-1]
    # the step fits every critic on its batch, so the batch's cells move
    inside = float(step.split("over the cells of its batch ")[1].split(",")[0])
    assert step.startswith("one learning step (key 12345)") and inside != 0.0


def test_horizon_state_finds_the_cut_off_steps_in_a_wrapped_buffer():
    """``_cut_off``: the buffer (capacity C) holds the last ``size`` steps, step g in slot g % C;
    an episode's 500th step without the goal is a cut-off step, the goal's is not."""
    module = _script("horizon_state")
    lengths = np.array([500, 500, 300, 500, 500, 0])  # episode 3 reaches the goal on its 300th step
    returns = np.array([-500.0, -500.0, -199.0, -500.0, -500.0, 0.0])
    arrays = {"carry/counters/env_steps": np.int32(2300), "carry/counters/episode": np.int32(5),
              "carry/buffer/data/code": np.zeros(1000, np.int32), "carry/log/lengths": lengths,
              "carry/log/returns": returns, "carry/log/env_steps": np.cumsum(lengths)}
    # steps 1300-2299 are in the buffer: the cut-off steps 1799 and 2299 (499 and 999 were overwritten)
    assert np.flatnonzero(module._cut_off(arrays, 1000)).tolist() == [299, 799]
    arrays.update({"carry/counters/env_steps": np.int32(1000), "carry/counters/episode": np.int32(2)})
    assert np.flatnonzero(module._cut_off(arrays, 1000)).tolist() == [499, 999]  # full, not wrapped
