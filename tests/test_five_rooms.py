"""Five Rooms (docs/design.md section 2): layout, dynamics, shortest paths, Gymnasium shell, and
that the JAX core and the Gymnasium class agree step for step on all 676 configurations.

Expectations are written out by hand here from the table of docs/design.md section 2, not derived from the package.
"""

from __future__ import annotations

import collections
import importlib
import warnings

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import multiadvisor
from multiadvisor import envs
from multiadvisor.envs import (
    DOWN,
    LEFT,
    MAX_STEPS,
    RIGHT,
    UP,
    EnvState,
    FiveRooms,
    all_params,
    door_configurations,
    door_id,
    doors_from_id,
    make_params,
    optimal_return,
    params_from_doors,
    shortest_path,
    shortest_path_length,
    validate_doors,
    wall_mask,
)

# docs/design.md section 2, by hand: the 26 columns that are not 9 or 18.
HAND_DOOR_COLUMNS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 11, 12, 13, 14, 15, 16, 17, 19, 20, 21, 22, 23, 24, 25, 26, 27)
MOVES = {UP: (-1, 0), DOWN: (1, 0), LEFT: (0, -1), RIGHT: (0, 1)}


def hand_walls(i: int, j: int) -> set[tuple[int, int]]:
    """The wall cells (y, x) of configuration (i, j), straight from the table of docs/design.md section 2."""
    walls = set()
    for x in range(28):
        if x != HAND_DOOR_COLUMNS[i]:
            walls.add((9, x))
        if x != HAND_DOOR_COLUMNS[j]:
            walls.add((19, x))
    for y in range(10, 19):
        if y != 14:  # the fixed doors of both vertical walls
            walls.add((y, 9))
            walls.add((y, 18))
    return walls


def hand_bfs_length(i: int, j: int) -> int:
    """Steps from (0, 0) to (28, 27), by a plain BFS over the hand-written layout."""
    walls = hand_walls(i, j)
    seen = {(0, 0): 0}
    queue = collections.deque([(0, 0)])
    while queue:
        y, x = queue.popleft()
        if (y, x) == (28, 27):
            return seen[(y, x)]
        for dy, dx in MOVES.values():
            nxt = (y + dy, x + dx)
            if 0 <= nxt[0] < 29 and 0 <= nxt[1] < 28 and nxt not in walls and nxt not in seen:
                seen[nxt] = seen[(y, x)] + 1
                queue.append(nxt)
    raise AssertionError(f"goal unreachable for {(i, j)}")


def cell(y: int, x: int) -> int:
    return y * 28 + x


@pytest.fixture(scope="module")
def jit_step():
    return jax.jit(envs.step)


@pytest.fixture(scope="module")
def jax_step_from(jit_step):
    """Step the JAX core once from (cell, time); returns Python values."""
    key = jax.random.key(0)

    def run(doors, from_cell, action, time=0):
        state = EnvState(cell=jnp.int32(from_cell), time=jnp.int32(time))
        obs, state, reward, terminated, truncated = jit_step(key, state, jnp.int32(action), make_params(doors))
        assert int(obs) == int(state.cell)
        return int(obs), float(reward), bool(terminated), bool(truncated), int(state.time)

    return run


# ---------------------------------------------------------------------------------------------
# Layout


def test_constants_match_the_spec():
    assert (envs.N_ROWS, envs.N_COLS, envs.N_CELLS, envs.N_ACTIONS) == (29, 28, 812, 4)
    assert (envs.N_DOOR_POSITIONS, envs.N_CONFIGURATIONS, envs.MAX_STEPS) == (26, 676, 500)
    assert envs.DOOR_COLUMNS == HAND_DOOR_COLUMNS
    assert envs.DOOR_COLUMNS[12] == 13 and envs.ORIGINAL_DOORS == (12, 12)
    assert (envs.START, envs.GOAL, envs.START_CELL, envs.GOAL_CELL) == ((0, 0), (28, 27), 0, 811)
    assert (UP, DOWN, LEFT, RIGHT) == (0, 1, 2, 3)
    assert (envs.GOAL_REWARD, envs.STEP_REWARD) == (100.0, -1.0)


def test_wall_mask_matches_the_spec_for_every_configuration():
    for i, j in door_configurations():
        mask = wall_mask((i, j))
        assert mask.shape == (29, 28) and mask.dtype == bool
        assert set(zip(*map(list, np.nonzero(mask)))) == hand_walls(i, j), (i, j)
        assert mask.sum() == 27 + 27 + 8 + 8
        assert not mask[0, 0] and not mask[28, 27]


def test_original_configuration_by_eye():
    mask = wall_mask((12, 12))
    assert np.flatnonzero(~mask[9]).tolist() == [13]
    assert np.flatnonzero(~mask[19]).tolist() == [13]
    assert np.flatnonzero(~mask[10:19, 9]).tolist() == [14 - 10]
    assert np.flatnonzero(~mask[10:19, 18]).tolist() == [14 - 10]
    assert not mask[:9].any() and not mask[20:].any()  # top and bottom rooms are open


def test_configuration_ids():
    configurations = door_configurations()
    assert len(configurations) == 676 == len(set(configurations))
    assert configurations[:3] == [(0, 0), (0, 1), (0, 2)]
    assert configurations[26] == (1, 0) and configurations[-1] == (25, 25)
    for k, pair in enumerate(configurations):
        assert door_id(pair) == k == 26 * pair[0] + pair[1]
        assert doors_from_id(k) == pair
    assert door_id((12, 12)) == 324
    assert doors_from_id(np.int64(5)) == (0, 5)


# ---------------------------------------------------------------------------------------------
# Dynamics, on both the JAX core and the Gymnasium class


def gym_step_from(doors, from_cell, action, time=0):
    env = FiveRooms(doors=doors)
    env.reset(seed=0)
    env._cell, env._time = from_cell, time  # place the agent directly for a one-step check
    obs, reward, terminated, truncated, info = env.step(action)
    return obs, reward, terminated, truncated, info


@pytest.mark.parametrize(
    "doors, start, action, end",
    [
        # free moves in the middle of the top room
        ((12, 12), (4, 4), UP, (3, 4)),
        ((12, 12), (4, 4), DOWN, (5, 4)),
        ((12, 12), (4, 4), LEFT, (4, 3)),
        ((12, 12), (4, 4), RIGHT, (4, 5)),
        # grid edges
        ((12, 12), (0, 0), UP, (0, 0)),
        ((12, 12), (0, 0), LEFT, (0, 0)),
        ((12, 12), (28, 0), DOWN, (28, 0)),
        ((12, 12), (5, 27), RIGHT, (5, 27)),
        # horizontal walls: blocked beside the door, through the door
        ((12, 12), (8, 12), DOWN, (8, 12)),
        ((12, 12), (8, 13), DOWN, (9, 13)),
        ((12, 12), (9, 13), DOWN, (10, 13)),
        ((12, 12), (9, 13), LEFT, (9, 13)),
        ((12, 12), (20, 13), UP, (19, 13)),
        ((12, 12), (20, 14), UP, (20, 14)),
        ((0, 25), (8, 0), DOWN, (9, 0)),
        ((0, 25), (18, 27), DOWN, (19, 27)),
        ((0, 25), (18, 0), DOWN, (18, 0)),
        # vertical walls: blocked beside the fixed door, through it
        ((12, 12), (13, 8), RIGHT, (13, 8)),
        ((12, 12), (14, 8), RIGHT, (14, 9)),
        ((12, 12), (14, 9), RIGHT, (14, 10)),
        ((12, 12), (14, 9), UP, (14, 9)),
        ((12, 12), (12, 19), LEFT, (12, 19)),
        ((12, 12), (14, 19), LEFT, (14, 18)),
    ],
)
def test_each_move(jax_step_from, doors, start, action, end):
    jax_result = jax_step_from(doors, cell(*start), action)
    obs, reward, terminated, truncated, info = gym_step_from(doors, cell(*start), action)
    assert jax_result == (cell(*end), -1.0, False, False, 1)
    assert (obs, reward, terminated, truncated) == (cell(*end), -1.0, False, False)
    assert info == {"doors": doors, "bumped": start == end}


def test_walls_map_to_themselves():
    for doors in [(12, 12), (0, 25), (25, 0)]:
        table = envs.transition_table(doors)
        assert table.shape == (812, 4) and table.dtype == np.int32
        walls = np.flatnonzero(wall_mask(doors))
        assert (table[walls] == walls[:, None]).all()
        floor = np.flatnonzero(~wall_mask(doors))
        assert not wall_mask(doors).reshape(-1)[table[floor]].any()  # never step into a wall


@pytest.mark.parametrize("start, action", [((28, 26), RIGHT), ((27, 27), DOWN)])
def test_goal_reward_and_termination(jax_step_from, start, action):
    assert jax_step_from((3, 7), cell(*start), action) == (811, 100.0, True, False, 1)
    obs, reward, terminated, truncated, _ = gym_step_from((3, 7), cell(*start), action)
    assert (obs, reward, terminated, truncated) == (811, 100.0, True, False)


def test_truncation_at_exactly_500_steps(jax_step_from):
    assert jax_step_from((12, 12), 0, UP, time=498)[2:] == (False, False, 499)
    assert jax_step_from((12, 12), 0, UP, time=499)[2:] == (False, True, 500)
    # reaching the goal on step 500 is termination, not truncation
    assert jax_step_from((12, 12), cell(28, 26), RIGHT, time=499) == (811, 100.0, True, False, 500)


def test_gym_truncates_at_500_and_terminates_on_step_500():
    env = FiveRooms(doors=(12, 12))
    env.reset(seed=0)
    for t in range(1, MAX_STEPS + 1):
        obs, reward, terminated, truncated, info = env.step(UP)
        assert (obs, reward, terminated, info["bumped"]) == (0, -1.0, False, True)
        assert truncated == (t == MAX_STEPS)

    path = shortest_path((12, 12))
    actions = [next(a for a in range(4) if envs.transition_table((12, 12))[c, a] == n) for c, n in zip(path, path[1:])]
    env.reset()
    for _ in range(MAX_STEPS - len(actions)):
        assert env.step(UP)[3] is False
    outcomes = [env.step(a) for a in actions]
    assert all(not o[2] and not o[3] for o in outcomes[:-1])
    assert outcomes[-1][:4] == (811, 100.0, True, False)


# ---------------------------------------------------------------------------------------------
# Shortest paths


def test_optimal_returns_match_an_independent_bfs():
    rng = np.random.default_rng(1)
    picks = [tuple(int(v) for v in rng.integers(0, 26, size=2)) for _ in range(50)]
    picks += [(0, 0), (0, 25), (25, 0), (25, 25), (12, 12)]
    for i, j in picks:
        length = hand_bfs_length(i, j)
        assert shortest_path_length((i, j)) == length, (i, j)
        assert optimal_return((i, j)) == 101 - length


def test_path_lengths_over_all_configurations():
    lengths = {d: shortest_path_length(d) for d in door_configurations()}
    assert min(lengths.values()) == 55 and max(lengths.values()) == 109
    assert lengths[(12, 12)] == 55
    assert lengths[(25, 0)] == 109  # top door far right, bottom door far left
    returns = [optimal_return(d) for d in door_configurations()]
    assert min(returns) == -8.0 and max(returns) == 46.0


@pytest.mark.parametrize("doors", [(12, 12), (25, 0), (0, 25), (7, 19)])
def test_shortest_path_is_a_walk_of_the_right_length(doors):
    path = shortest_path(doors)
    table = envs.transition_table(doors)
    assert path[0] == 0 and path[-1] == 811
    assert len(path) == shortest_path_length(doors) + 1 == len(set(path))
    assert all(b in table[a] and b != a for a, b in zip(path, path[1:]))


def test_distances_and_optimal_policy():
    doors = (4, 21)
    distance = envs.distances_to_goal(doors)
    walls = wall_mask(doors).reshape(-1)
    assert distance.shape == (812,) and (distance[walls] == -1).all() and (distance[~walls] >= 0).all()
    assert distance[811] == 0 and distance[0] == shortest_path_length(doors)
    policy = envs.optimal_policy(doors)
    assert policy.shape == (812, 4) and policy.dtype == np.float32
    np.testing.assert_allclose(policy.sum(axis=1), 1.0, rtol=1e-6)
    assert (policy[walls] == 0.25).all() and (policy[811] == 0.25).all()
    assert policy[0].tolist() == [0.0, 0.5, 0.0, 0.5]  # from the start, down and right both help
    # every action with probability leads one step closer
    table = envs.transition_table(doors)
    floor = np.flatnonzero(~walls & (distance > 0))
    for c in floor[::7]:
        for a in np.flatnonzero(policy[c]):
            assert distance[table[c, a]] == distance[c] - 1


# ---------------------------------------------------------------------------------------------
# The Gymnasium shell


@pytest.mark.parametrize("doors", [(12, 12), (0, 0), (25, 0), (3, 17)])
def test_check_env(doors):
    for render_mode in (None, "rgb_array", "ansi"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            # through make, so the env has a spec and check_env also tries the other render modes
            env = gymnasium.make("multiadvisor/FiveRooms-v0", doors=doors, render_mode=render_mode)
            check_env(env.unwrapped, skip_render_check=False)


def test_gymnasium_make():
    env = gymnasium.make("multiadvisor/FiveRooms-v0", doors=(3, 20))
    assert isinstance(env.unwrapped, FiveRooms) and env.unwrapped.doors == (3, 20)
    assert env.observation_space == gymnasium.spaces.Discrete(812)
    assert env.action_space == gymnasium.spaces.Discrete(4)
    # no second time limit on top of the class's own
    wrapper = env
    while isinstance(wrapper, gymnasium.Wrapper):
        assert not isinstance(wrapper, gymnasium.wrappers.TimeLimit)
        wrapper = wrapper.env
    obs, info = env.reset(seed=3)
    assert obs == 0 and info == {"doors": (3, 20)}
    outcomes = [env.step(UP) for _ in range(MAX_STEPS)]
    assert [o[3] for o in outcomes] == [False] * (MAX_STEPS - 1) + [True]
    assert gymnasium.make("multiadvisor/FiveRooms-v0").unwrapped.doors == (12, 12)


def test_registration_is_idempotent():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        importlib.reload(envs)
    assert gymnasium.spec("multiadvisor/FiveRooms-v0").max_episode_steps is None
    assert multiadvisor.FiveRooms is FiveRooms
    for name in ("FiveRooms", "door_configurations", "shortest_path_length", "optimal_return"):
        assert name in multiadvisor.__all__


BAD_DOORS = [(26, 0), (0, 26), (-1, 3), (1,), (1, 2, 3), (1.5, 2), (True, 2), ("1", "2"), "12", 5, None, (1.0, 2.0)]


@pytest.mark.parametrize("doors", BAD_DOORS)
def test_bad_doors_are_rejected_with_the_valid_range(doors):
    for make in (validate_doors, make_params, door_id, wall_mask, shortest_path_length, lambda d: FiveRooms(doors=d)):
        with pytest.raises(ValueError, match=r"doors.*0\.\.25"):
            make(doors)
    with pytest.raises(ValueError, match=r"doors.*0\.\.25"):
        gymnasium.make("multiadvisor/FiveRooms-v0", doors=doors)


def test_numpy_and_jax_integers_are_accepted_as_doors():
    assert validate_doors((np.int64(3), np.int32(4))) == (3, 4)
    assert validate_doors(np.array([3, 4])) == (3, 4)
    assert validate_doors(jnp.array([3, 4])) == (3, 4)
    assert validate_doors([25, 0]) == (25, 0)
    assert envs.parse_doors(" 12, 3 ") == (12, 3)
    for text in ("12", "a,b", "12,3,4", "12,26", "1.5,2"):
        with pytest.raises(ValueError, match=r"doors.*0\.\.25"):
            envs.parse_doors(text)


@pytest.mark.parametrize("config_id", [-1, 676, 1.0, True, "3"])
def test_bad_config_id(config_id):
    with pytest.raises(ValueError, match=r"config_id.*0\.\.675"):
        doors_from_id(config_id)


@pytest.mark.parametrize("action", [-1, 4, 1.5, True, "1", None, np.float32(1)])
def test_bad_actions_are_rejected_with_the_valid_range(action):
    env = FiveRooms()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action.*0\.\.3"):
        env.step(action)


def test_numpy_actions_are_accepted():
    env = FiveRooms()
    env.reset(seed=0)
    assert env.step(np.int64(DOWN))[0] == 28
    assert env.step(np.array(RIGHT))[0] == 29


# ---------------------------------------------------------------------------------------------
# Batched JAX


def test_vmap_over_all_params():
    params = all_params()
    assert params.doors.shape == (676, 2) and params.transitions.shape == (676, 812, 4)
    assert params.doors.dtype == jnp.int32 and params.transitions.dtype == jnp.int32
    np.testing.assert_array_equal(params.doors, np.array(door_configurations()))
    # the jittable constructor builds the same tables as the NumPy one
    rebuilt = jax.jit(jax.vmap(params_from_doors))(params.doors)
    np.testing.assert_array_equal(rebuilt.transitions, params.transitions)
    np.testing.assert_array_equal(make_params((7, 19)).transitions, params.transitions[door_id((7, 19))])

    keys = jax.random.split(jax.random.key(0), 676)
    obs, state = jax.vmap(envs.reset)(keys, params)
    assert obs.shape == (676,) and obs.dtype == jnp.int32 and (obs == 0).all() and (state.time == 0).all()
    obs, state, reward, terminated, truncated = jax.vmap(envs.step)(keys, state, jnp.full(676, DOWN), params)
    assert (obs == 28).all() and (state.time == 1).all() and reward.dtype == jnp.float32
    assert (reward == -1.0).all() and not terminated.any() and not truncated.any()


def test_jax_core_and_gym_class_agree_on_all_configurations():
    """A 600-step action sequence on each of the 676 configurations: even ids act at random
    (they truncate at 500 and go on after the reset), odd ids follow the optimal policy with
    10 % noise (they reach the goal, several times). Both sides reset when an episode ends.
    The JAX side records its actions; the Gym side replays them, so any disagreement shows
    up as a different observation."""
    steps, n = 600, envs.N_CONFIGURATIONS
    params = all_params()
    greedy = jnp.asarray(np.stack([envs.optimal_policy(d).argmax(axis=1) for d in door_configurations()]))
    epsilon = jnp.where(jnp.arange(n) % 2 == 0, 1.0, 0.1)
    rng = np.random.default_rng(0)
    uniforms = jnp.asarray(rng.random((steps, n)), jnp.float32)
    random_actions = jnp.asarray(rng.integers(0, 4, (steps, n)), jnp.int32)
    key = jax.random.key(0)

    def body(state, xs):
        u, random_action = xs
        best = greedy[jnp.arange(n), state.cell]
        action = jnp.where(u < epsilon, random_action, best)
        obs, state, reward, terminated, truncated = jax.vmap(envs.step, in_axes=(None, 0, 0, 0))(key, state, action, params)
        done = terminated | truncated
        state = EnvState(cell=jnp.where(done, 0, state.cell), time=jnp.where(done, 0, state.time))
        return state, (action, obs, reward, terminated, truncated)

    _, start = jax.vmap(envs.reset, in_axes=(None, 0))(key, params)
    _, outputs = jax.jit(lambda s: jax.lax.scan(body, s, (uniforms, random_actions)))(start)
    actions, jax_obs, jax_reward, jax_terminated, jax_truncated = (np.asarray(o).T for o in outputs)

    gym_obs = np.empty((n, steps), np.int64)
    gym_reward = np.empty((n, steps), np.float64)
    gym_terminated = np.empty((n, steps), bool)
    gym_truncated = np.empty((n, steps), bool)
    for k, doors in enumerate(door_configurations()):
        env = FiveRooms(doors=doors)
        env.reset(seed=k)
        row_obs, row_reward, row_terminated, row_truncated = [], [], [], []
        for action in actions[k].tolist():
            obs, reward, terminated, truncated, _ = env.step(action)
            row_obs.append(obs)
            row_reward.append(reward)
            row_terminated.append(terminated)
            row_truncated.append(truncated)
            if terminated or truncated:
                env.reset()
        gym_obs[k], gym_reward[k], gym_terminated[k], gym_truncated[k] = row_obs, row_reward, row_terminated, row_truncated

    np.testing.assert_array_equal(jax_obs, gym_obs)
    np.testing.assert_array_equal(jax_reward, gym_reward)
    np.testing.assert_array_equal(jax_terminated, gym_terminated)
    np.testing.assert_array_equal(jax_truncated, gym_truncated)
    # the sequence covered what it was meant to cover
    assert (gym_terminated[1::2].sum(axis=1) >= 2).all()  # goal reached, and again after a reset
    assert (gym_truncated[0::2].sum(axis=1) == 1).mean() > 0.95  # truncated once, at step 500
    assert (gym_truncated[0::2, MAX_STEPS - 1]).mean() > 0.95
    assert not (gym_terminated & gym_truncated).any()
