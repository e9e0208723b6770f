"""Executing a policy without learning: Eq. 4's executed rows by hand, episodes of known
policies on Five Rooms against its spec, the JAX rollout against the Gymnasium loop, and
bad input."""

from __future__ import annotations

import gymnasium
import jax
import numpy as np
import pytest

import multiadvisor  # noqa: F401 (registers the environments)
from multiadvisor.envs import five_rooms
from multiadvisor.envs.paths import optimal_policy, optimal_return, shortest_path_length
from multiadvisor.learner import equations
from multiadvisor.learner.evaluation import DRAW_BLOCK, episode_draws, evaluate, executed_policy, rollout

DOORS = (12, 12)


def _rollout(policy, doors=DOORS, seed=0, episodes=3):
    out = jax.jit(rollout, static_argnums=(0, 4))(five_rooms.jax_env(), np.asarray(policy, np.float32),
                                                  five_rooms.make_params(doors), jax.random.PRNGKey(seed), episodes)
    return {k: np.asarray(v) for k, v in out.items()}


def _env(doors=DOORS):
    return gymnasium.make("multiadvisor/FiveRooms-v0", doors=doors)


def test_executed_rows_are_eq4_by_hand():
    actor = np.array([[0.5, 0.5, 0.0, 0.0], [0.1, 0.2, 0.3, 0.4]], np.float32)
    advice = np.array([[0.0, 0.5, 0.5, 0.0], [0.25, 0.25, 0.25, 0.25]], np.float32)
    np.testing.assert_allclose(executed_policy(actor, advice), [[0, 1, 0, 0], [0.1, 0.2, 0.3, 0.4]], rtol=1e-6)
    np.testing.assert_allclose(executed_policy(None, advice[:1]), [[0, 0.5, 0.5, 0]], rtol=1e-6)  # advice alone
    np.testing.assert_allclose(executed_policy(actor[1:], None), [[0.1, 0.2, 0.3, 0.4]], rtol=1e-6)  # actor alone
    # greedy: the most probable actions, equally; Eq. 4's product of 0 falls back to the advice
    np.testing.assert_array_equal(executed_policy(None, advice, greedy=True), [[0, 0.5, 0.5, 0], [0.25] * 4])
    np.testing.assert_array_equal(executed_policy(actor, advice, greedy=True), [[0, 1, 0, 0], [0, 0, 0, 1]])
    forbidding = np.array([[0.0, 0.0, 1.0, 0.0]], np.float32)
    np.testing.assert_allclose(executed_policy(np.array([[1.0, 0, 0, 0]], np.float32), forbidding), forbidding)
    with pytest.raises(ValueError, match="an actor, advice or both"):
        executed_policy(None, None)


def test_the_draws_are_blocks_of_the_episode_key():
    key = jax.random.PRNGKey(5)
    u = np.asarray(episode_draws(key, 2, DRAW_BLOCK + 3))
    k = jax.random.fold_in(key, 2)
    np.testing.assert_array_equal(u[:DRAW_BLOCK], jax.random.uniform(jax.random.fold_in(k, 0), (DRAW_BLOCK,)))
    np.testing.assert_array_equal(u[DRAW_BLOCK:], jax.random.uniform(jax.random.fold_in(k, 1), (DRAW_BLOCK,))[:3])


def test_a_shortest_path_policy_reaches_the_goal_at_the_optimal_return():
    policy = executed_policy(optimal_policy(DOORS), None, greedy=True)  # one of the shortest moves, drawn
    out = _rollout(policy)
    assert out["terminated"].all() and (out["bumps"] == 0).all()
    np.testing.assert_array_equal(out["length"], shortest_path_length(DOORS))
    np.testing.assert_array_equal(out["return"], optimal_return(DOORS))


def test_a_policy_into_the_wall_bumps_every_step_until_the_limit():
    up = np.zeros((five_rooms.N_CELLS, 4), np.float32)
    up[:, five_rooms.UP] = 1.0  # the start is in the top row: up is the grid's edge
    out = _rollout(up, episodes=2)
    np.testing.assert_array_equal(out["length"], five_rooms.MAX_STEPS)
    np.testing.assert_array_equal(out["bumps"], five_rooms.MAX_STEPS)
    np.testing.assert_array_equal(out["return"], -float(five_rooms.MAX_STEPS))
    assert not out["terminated"].any()


def test_the_rollout_is_the_gymnasium_loop_of_the_same_seed():
    rng = np.random.default_rng(0)
    actor = rng.dirichlet(np.ones(4), five_rooms.N_CELLS).astype(np.float32)
    for seed in (0, 7):
        want = _rollout(executed_policy(actor, None), seed=seed, episodes=4)
        got = evaluate(_env(), advisors=[actor], rho=1.0, episodes=4, seed=seed)  # advice alone: the same rows
        assert want["bumps"].std() > 0  # a stochastic policy: the draws matter
        for name in want:
            np.testing.assert_array_equal(got[name], want[name], err_msg=name)


@pytest.fixture(scope="module")
def agent():
    from multiadvisor.learner import learn

    agent, log = learn(_env((3, 20)), episodes=40, seed=0)
    assert (log["return"][-5:] > 0).all()  # it learned its own task
    return agent


def test_an_agent_at_home_and_elsewhere(agent):
    away = evaluate(_env((3, 21)), agent, episodes=2, seed=4)  # one door a cell over
    want = _rollout(executed_policy(agent.advice_table(), None), doors=(3, 21), seed=4, episodes=2)
    for name in want:
        np.testing.assert_array_equal(away[name], want[name], err_msg=name)
    home = evaluate(_env((3, 20)), agent, episodes=3, greedy=True)
    assert home["terminated"].all() and (home["length"] <= 2 * shortest_path_length((3, 20))).all()
    uniform = evaluate(_env((3, 20)), episodes=2)  # neither agent nor advice: the uniform random walk
    assert not uniform["terminated"].any() and (uniform["bumps"] > 0).all()
    both = evaluate(_env((3, 20)), agent, advisors=[agent], rho=0.5, episodes=2, seed=1)
    table = equations.combine_advisors(agent.advice_table()[None], 0.5)
    want = _rollout(executed_policy(agent.advice_table(), table), doors=(3, 20), seed=1, episodes=2)
    for name in want:
        np.testing.assert_array_equal(both[name], want[name], err_msg=name)


def _by_hand(env, row, episodes, seed):
    """The module's draws applied by hand: episode e's step t takes ``episode_draws``' number t."""
    key = jax.random.split(jax.random.PRNGKey(seed))[0]
    lengths = []
    for episode in range(episodes):
        env.reset(seed=seed if episode == 0 else None)
        u, done, t = np.asarray(episode_draws(key, episode, 2 * DRAW_BLOCK)), False, 0
        while not done:
            action = int(np.sum(np.cumsum(row) < max(u[t] * np.sum(row), np.finfo(np.float32).tiny)))
            _, _, terminated, truncated, _ = env.step(min(action, len(row) - 1))
            done, t = terminated or truncated, t + 1
        lengths.append(t)
    return lengths


def test_draws_past_one_block_and_on_vectors_follow_the_stream():
    from multiadvisor.envs.five_rooms_gym import FiveRooms

    long = FiveRooms(DOORS, max_episode_steps=DRAW_BLOCK + 100)  # a second block of draws
    row = np.zeros(4, np.float32)
    row[[five_rooms.UP, five_rooms.DOWN]] = 0.5  # up or down, at random
    log = evaluate(long, advisors=[np.tile(row, (five_rooms.N_CELLS, 1))], rho=1.0, episodes=1, seed=6)
    assert log["length"][0] == DRAW_BLOCK + 100
    env, positions = FiveRooms(DOORS, max_episode_steps=DRAW_BLOCK + 100), []
    key = jax.random.split(jax.random.PRNGKey(6))[0]
    u = np.asarray(episode_draws(key, 0, DRAW_BLOCK + 100))
    obs, _ = env.reset(seed=6)
    bumps = 0
    for t in range(DRAW_BLOCK + 100):
        first, second = sorted((five_rooms.UP, five_rooms.DOWN))  # the cumulative sum's order
        action = first if u[t] <= 0.5 else second  # invert_cumulative: the first with u < cumulative
        nxt, _, terminated, _, _ = env.step(action)
        bumps += int(nxt == obs and not terminated)
        obs = nxt
    assert log["bumps"][0] == bumps
    coin = lambda obs: np.array([0.3, 0.7], np.float32)  # noqa: E731 (a stochastic advisor on vectors)
    log = evaluate("CartPole-v1", advisors=[coin], rho=1.0, episodes=3, seed=5)
    assert log["length"].tolist() == _by_hand(gymnasium.make("CartPole-v1"), np.array([0.3, 0.7], np.float32), 3, 5)


def test_vector_observations_are_evaluated_at_every_step():
    left = lambda obs: np.array([1.0, 0.0], np.float32)  # noqa: E731
    log = evaluate("CartPole-v1", advisors=[left], rho=1.0, episodes=2, seed=3)
    env = gymnasium.make("CartPole-v1")
    lengths = []
    for episode in range(2):
        env.reset(seed=3 if episode == 0 else None)
        done, n = False, 0
        while not done:
            _, _, terminated, truncated, _ = env.step(0)
            done, n = terminated or truncated, n + 1
        lengths.append(n)
    np.testing.assert_array_equal(log["length"], lengths)
    assert log["terminated"].all() and (log["return"] == log["length"]).all()


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="episodes must be a positive integer"):
        evaluate(_env(), episodes=0)
    with pytest.raises(ValueError, match="rho"):
        evaluate(_env(), advisors=[np.full((812, 4), 0.25)], rho=1.5)
    with pytest.raises(TypeError, match="wrap it in a list"):
        evaluate(_env(), advisors=np.full((812, 4), 0.25))
    with pytest.raises(TypeError, match="agent must be an Agent"):
        evaluate(_env(), agent="a.npz")
    with pytest.raises(ValueError, match="shape"):
        evaluate(_env(), advisors=[np.full((10, 4), 0.25)])
    with pytest.raises(ValueError, match="Discrete action space"):
        evaluate("Pendulum-v1")
    with pytest.raises(TypeError, match="greedy must be True or False"):
        evaluate(_env(), greedy="yes")


def test_an_agent_of_other_spaces_and_an_unsupported_space_are_refused(agent):
    with pytest.raises(ValueError, match="the agent takes indices of 812 and 4 actions; this environment gives "
                                         "vectors of 4 and 2 actions"):
        evaluate("CartPole-v1", agent)
    with pytest.raises(ValueError, match="supports Discrete or 1-D Box observation spaces"):
        evaluate("Blackjack-v1")  # a Tuple of Discrete spaces



def _corrupt(path, out, actor):
    """A copy of the checkpoint at ``path`` with its actor table replaced (a damaged file)."""
    saved = dict(np.load(path, allow_pickle=False))
    np.savez(out, **{**saved, "actor": np.asarray(actor, np.float32)})
    return out


def test_an_actor_that_is_not_probabilities_is_refused(agent, tmp_path, capsys):
    """In memory by evaluate; in a file by load_agent, and so by every command that reads one."""
    import dataclasses

    from multiadvisor.cli import main
    from multiadvisor.learner import load_agent

    path = agent.save(tmp_path / "a.npz")
    table = np.asarray(agent.advice_table())
    for name, actor in (("nan", np.where(np.arange(812)[:, None] == 5, np.nan, table)), ("negative", -table)):
        broken = dataclasses.replace(agent, state=agent.state._replace(actor=np.asarray(actor, np.float32)))
        with pytest.raises(ValueError, match="the agent's actor must hold finite, non-negative probabilities"):
            evaluate(_env(), broken)
        bad = _corrupt(path, tmp_path / f"{name}.npz", actor)
        with pytest.raises(ValueError, match=f"{bad}: its actor must hold finite, non-negative probabilities"):
            load_agent(bad)
        for command in (["evaluate", "--agent", str(bad)], ["evaluate", "--agent", str(path), "--advisors", str(bad)],
                        ["train", "--advisors", str(bad), "--episodes", "1", "--out", str(tmp_path / "t.npz")]):
            assert main(command + ["--doors", "4,20"]) == 2, command
            assert f"{bad}: its actor must hold finite, non-negative probabilities" in capsys.readouterr().err


def test_the_package_gives_the_function_after_the_module_is_imported():
    import multiadvisor.learner
    import multiadvisor.learner.evaluation  # noqa: F401 (a submodule named like the function would shadow it)

    assert callable(multiadvisor.learner.evaluate) and callable(multiadvisor.evaluate)
    assert multiadvisor.evaluate is evaluate


def test_the_command_prints_and_logs_the_episodes(agent, tmp_path, capsys):
    from multiadvisor.cli import main

    path = agent.save(tmp_path / "a.npz")
    log = tmp_path / "e.csv"
    assert main(["evaluate", "--agent", str(path), "--advisors", f"{path},{path}", "--rho", "0.8", "--doors", "4,20",
                 "--episodes", "3", "--seed", "2", "--log", str(log)]) == 0
    want = evaluate(_env((4, 20)), agent, [agent, agent], rho=0.8, episodes=3, seed=2)
    rows = [line.split(",") for line in log.read_text().splitlines()]
    assert rows[0] == ["episode", "return", "length", "bumps", "terminated", "goal"] and len(rows) == 4
    assert [r[4] for r in rows[1:]] == [r[5] for r in rows[1:]] == [str(int(t)) for t in want["terminated"]]
    assert [float(r[1]) for r in rows[1:]] == want["return"].tolist()
    assert [int(r[3]) for r in rows[1:]] == want["bumps"].tolist()
    out = capsys.readouterr()
    assert f"the goal in {int(want['terminated'].sum())}, mean return {want['return'].mean():.1f}" in out.out
    assert "given more than once" in out.err
    store = tmp_path / "results.sqlite"
    store.write_bytes(b"SQLite format 3\x00 not an episode CSV")
    assert main(["evaluate", "--agent", str(path), "--doors", "4,20", "--log", str(store)]) == 2
    assert store.read_bytes().startswith(b"SQLite format 3")  # refused, not replaced
    assert "is not an episode CSV" in capsys.readouterr().err
    assert main(["evaluate", "--agent", str(path), "--doors", "4,20", "--log", str(log)]) == 0  # its own: replaced
    assert main(["evaluate", "--agent", str(path)]) == 2  # no task
    assert main(["evaluate", "--agent", str(tmp_path / "none.npz"), "--doors", "1,1"]) == 2
    assert main(["evaluate", "--agent", str(path), "--family", "offices", "--member", "3"]) == 2  # another family's
    assert "not an agent of the offices family" in capsys.readouterr().err
