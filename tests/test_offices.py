"""Offices (the paper's motivating example): the furniture generator, the dynamics, the
shortest paths, the Gymnasium shell, the pictures and the task family.

The room's rules are written out by hand here (a 16 x 16 grid, start (0, 0), exit (15, 8),
moves into furniture or off the grid stay put) and checked against the package, not
derived from it.
"""

from __future__ import annotations

import collections

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import multiadvisor
from multiadvisor.envs import offices
from multiadvisor.envs.offices import (
    DOWN,
    LEFT,
    MAX_STEPS,
    RIGHT,
    UP,
    distances_to_exit,
    furniture_mask,
    make_params,
    optimal_policy,
    optimal_return,
    shortest_path,
    shortest_path_length,
    transition_table,
    validate_member,
)
from multiadvisor.envs.offices_gym import Offices
from multiadvisor.envs.offices_render import ansi, plot_office, rgb_array
from multiadvisor.families import OfficesFamily, family_names, get_family

SIZE = 16
HAND_START, HAND_EXIT = (0, 0), (15, 8)
MOVES = {UP: (-1, 0), DOWN: (1, 0), LEFT: (0, -1), RIGHT: (0, 1)}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# Office 0 as the generator placed it when it was written: a regression guard on the
# layout's derivation from np.random.default_rng(0) (a change here changes every study).
OFFICE_0 = """
S.###...#.......
..###...#.......
........#.......
........#.......
###.....#.......
###.............
##............##
##.......##...##
#......####.....
#......##..####.
#......##..####.
#............##.
#.......#####...
....#######.....
....##..........
....##..E.......
"""


def hand_bfs(furniture: np.ndarray) -> dict[tuple[int, int], int]:
    """Steps from the exit to every reachable free cell, by a plain BFS over the grid rules
    (moves are reversible, so these are also the steps *to* the exit)."""
    seen = {HAND_EXIT: 0}
    queue = collections.deque([HAND_EXIT])
    while queue:
        y, x = queue.popleft()
        for dy, dx in MOVES.values():
            ny, nx = y + dy, x + dx
            if 0 <= ny < SIZE and 0 <= nx < SIZE and not furniture[ny, nx] and (ny, nx) not in seen:
                seen[(ny, nx)] = seen[(y, x)] + 1
                queue.append((ny, nx))
    return seen


def hand_next(furniture: np.ndarray, y: int, x: int, action: int) -> tuple[int, int]:
    dy, dx = MOVES[action]
    ny, nx = y + dy, x + dx
    if 0 <= ny < SIZE and 0 <= nx < SIZE and not furniture[ny, nx]:
        return ny, nx
    return y, x


def test_every_member_is_solvable_and_its_optimal_return_is_the_hand_bfs():
    lengths = []
    for member in range(1000):
        furniture = furniture_mask(member)
        assert furniture.shape == (SIZE, SIZE) and furniture.dtype == bool
        assert not furniture[HAND_START] and not furniture[HAND_EXIT]
        assert furniture.sum() == 66  # the same pieces in every office, never overlapping
        reached = hand_bfs(furniture)
        # The whole room stays connected: every free cell can reach the exit.
        assert len(reached) == SIZE * SIZE - furniture.sum(), member
        length = reached[HAND_START]
        assert shortest_path_length(member) == length
        assert optimal_return(member) == 101.0 - length  # -1 a step, +100 on the last
        assert length < MAX_STEPS
        lengths.append(length)
    # The empty room's 23 steps is the floor; furniture makes some offices much longer.
    assert min(lengths) == 23 and max(lengths) >= 35
    assert 50 <= sum(n > 23 for n in lengths) <= 500


def test_members_differ_only_in_their_furniture():
    masks = np.stack([furniture_mask(m) for m in range(1000)])
    assert len({m.tobytes() for m in masks}) == 1000  # every office its own
    for member in (0, 1, 500, 999):
        furniture, table = furniture_mask(member), transition_table(member)
        assert table.shape == (256, 4) and table.dtype == np.int32
        for cell in range(256):
            y, x = divmod(cell, SIZE)
            for action in MOVES:
                expected = (y, x) if furniture[y, x] else hand_next(furniture, y, x, action)
                assert divmod(int(table[cell, action]), SIZE) == expected
        env = Offices(member)
        assert env.reset(seed=0)[0] == 0 and env.observation_space == gymnasium.spaces.Discrete(256)


def test_layouts_are_deterministic_cached_and_read_only():
    rows = OFFICE_0.split()
    assert ansi(0, agent_cell=None).split() == rows
    np.testing.assert_array_equal(offices._place_furniture(7), furniture_mask(7))  # rebuilt, same
    assert furniture_mask(7) is furniture_mask(np.int64(7))
    with pytest.raises(ValueError):
        furniture_mask(3)[5, 5] = True
    with pytest.raises(ValueError):
        transition_table(3)[0, 0] = 1


def test_the_free_ring_shortcut_changes_no_layout(monkeypatch):
    """The generator skips the connectivity search for a piece with free floor all round it;
    without the shortcut every search runs, and the offices come out the same."""
    shortcut = [offices._place_furniture(m) for m in range(20)]
    monkeypatch.setattr(offices, "_free_all_round", lambda *args: False)
    for member, expected in enumerate(shortcut):
        np.testing.assert_array_equal(offices._place_furniture(member), expected)


def test_distances_and_the_optimal_policy():
    for member in (0, 24, 999):
        distance, furniture = distances_to_exit(member), furniture_mask(member)
        assert np.array_equal(distance == -1, furniture.reshape(-1))
        reached = hand_bfs(furniture)
        assert all(distance[y * SIZE + x] == d for (y, x), d in reached.items())
        policy = optimal_policy(member)
        assert policy.shape == (256, 4) and policy.dtype == np.float32
        np.testing.assert_allclose(policy.sum(axis=1), 1.0, rtol=1e-6)
        path = shortest_path(member)
        assert path[0] == 0 and path[-1] == 15 * SIZE + 8 and len(path) == shortest_path_length(member) + 1
        # every step of the path is one move of the hand rules
        for a, b in zip(path, path[1:]):
            assert divmod(b, SIZE) in {hand_next(furniture, *divmod(a, SIZE), act) for act in MOVES}


@pytest.fixture(scope="module")
def jit_step():
    return jax.jit(offices.step)


def test_jax_core_and_gymnasium_class_step_identically(jit_step):
    rng = np.random.default_rng(0)
    key = jax.random.PRNGKey(0)
    for member in (0, 24, 500, 999):
        params, env = make_params(member), Offices(member)
        policy = optimal_policy(member)
        # Random episodes (which hit furniture and the time limit), then one greedy optimal
        # episode (which reaches the exit).
        actions = list(rng.integers(0, 4, size=300)) + [None] * 100
        obs, _ = env.reset(seed=0)
        _, state = offices.reset(key, params)
        total, greedy_started = 0.0, False
        for action in actions:
            if action is None:
                if not greedy_started:  # start the optimal episode from a fresh reset
                    obs, _ = env.reset()
                    _, state = offices.reset(key, params)
                    total, greedy_started = 0.0, True
                action = int(np.argmax(policy[obs]))
            g_obs, g_reward, g_term, g_trunc, info = env.step(int(action))
            j_obs, state, j_reward, j_term, j_trunc = jit_step(key, state, jnp.int32(action), params)
            assert (g_obs, g_reward, g_term, g_trunc) == (int(j_obs), float(j_reward), bool(j_term), bool(j_trunc))
            assert info["member"] == member and info["bumped"] == (g_obs == obs)
            obs, total = g_obs, total + g_reward
            if g_term or g_trunc:
                if greedy_started:
                    break
                obs, _ = env.reset()
                _, state = offices.reset(key, params)
        assert g_term and total == optimal_return(member)


def test_step_vmaps_over_stacked_members():
    members = [0, 1, 2, 24]
    stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[make_params(m) for m in members])
    assert stacked.transitions.shape == (4, 256, 4) and stacked.member.tolist() == members
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    _, states = jax.vmap(offices.reset)(keys, stacked)
    for action in (DOWN, RIGHT, RIGHT, DOWN):
        obs, states, reward, terminated, truncated = jax.vmap(offices.step)(
            keys, states, jnp.full(4, action, jnp.int32), stacked
        )
    expected = []
    for member in members:
        yx = HAND_START
        for action in (DOWN, RIGHT, RIGHT, DOWN):
            yx = hand_next(furniture_mask(member), *yx, action)
        expected.append(yx[0] * SIZE + yx[1])
    assert obs.tolist() == expected and states.time.tolist() == [4] * 4
    assert reward.tolist() == [-1.0] * 4 and not terminated.any() and not truncated.any()


BAD_MEMBERS = [-1, 1000, 2.5, True, "3", None, np.bool_(False)]


@pytest.mark.parametrize("member", BAD_MEMBERS)
def test_bad_members_are_rejected_with_the_valid_range(member):
    makers = (validate_member, furniture_mask, transition_table, make_params, shortest_path_length,
              optimal_return, optimal_policy, ansi, lambda m: Offices(member=m),
              lambda m: gymnasium.make("multiadvisor/Offices-v0", member=m), get_family("offices").params)
    for make in makers:
        with pytest.raises(ValueError, match=r"member.*0\.\.999"):
            make(member)


def test_numpy_integers_are_members():
    assert validate_member(np.int32(999)) == 999 and validate_member(np.int64(0)) == 0


def test_gymnasium_class():
    env = gymnasium.make("multiadvisor/Offices-v0", member=24)
    wrapper = env
    while isinstance(wrapper, gymnasium.Wrapper):  # no second time limit on the class's own
        assert not isinstance(wrapper, gymnasium.wrappers.TimeLimit)
        wrapper = wrapper.env
    assert gymnasium.spec("multiadvisor/Offices-v0").max_episode_steps is None
    assert multiadvisor.Offices is Offices and "Offices" in multiadvisor.__all__
    check_env(Offices(24), skip_render_check=True)
    obs, info = env.reset(seed=1)
    assert obs == 0 and info == {"member": 24}
    outcomes = [env.step(UP) for _ in range(MAX_STEPS)]  # up from the top row: a bump each time
    assert all(o[0] == 0 and o[1] == -1.0 and o[4]["bumped"] for o in outcomes)
    assert [o[3] for o in outcomes] == [False] * (MAX_STEPS - 1) + [True]
    short = Offices(0, max_episode_steps=3)
    short.reset()
    assert [short.step(DOWN)[3] for _ in range(3)] == [False, False, True]
    for bad in (0, -5, 2.0, True):
        with pytest.raises(ValueError, match="max_episode_steps"):
            Offices(0, max_episode_steps=bad)
    with pytest.raises(ValueError, match="action"):
        Offices(0).step(4)


def test_rendering(tmp_path):
    env = Offices(0, render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.shape == (16 * 12, 16 * 12, 3) and image.dtype == np.uint8

    def colour(img, y, x):  # read inside the cell, clear of the grid line
        return tuple(int(v) for v in img[y * 12 + 1, x * 12 + 1])

    furniture, floor, exit_ = colour(image, 0, 2), colour(image, 0, 5), colour(image, 15, 8)
    agent = colour(image, 0, 0)  # the agent stands on the start
    assert len({furniture, floor, exit_, agent}) == 4
    env.step(DOWN)
    assert colour(env.render(), 1, 0) == agent and colour(env.render(), 0, 0) not in {agent, floor}

    text_env = Offices(0, render_mode="ansi")
    text_env.reset()
    rows = text_env.render().splitlines()
    assert len(rows) == 16 and all(len(r) == 16 for r in rows)
    assert rows[0][0] == "A" and rows[15][8] == "E" and "".join(rows).count("#") == 66
    assert Offices(0).render() is None
    with pytest.raises(ValueError, match="render_mode"):
        Offices(0, render_mode="human")
    assert rgb_array(3, cell_px=2).shape == (32, 32, 3)

    out = plot_office(24, tmp_path / "sub" / "office.png", show_path=True)
    assert out.read_bytes()[:8] == PNG_MAGIC
    assert plot_office(1, tmp_path / "plain.png").read_bytes()[:8] == PNG_MAGIC


def test_the_offices_family():
    family = get_family("offices")
    assert isinstance(family, OfficesFamily) and "offices" in family_names()
    assert (family.name, family.num_members, family.num_observations, family.num_actions) == ("offices", 1000, 256, 4)
    assert family.grid_shape == (16, 16) and family.has_jax_core
    jax_env = family.jax_env()
    assert (jax_env.num_observations, jax_env.num_actions, jax_env.max_episode_steps) == (256, 4, MAX_STEPS)
    assert jax_env.reset is offices.reset and jax_env.step is offices.step
    shapes = [jax.tree_util.tree_map(lambda a: (a.shape, a.dtype), family.params(m)) for m in (0, 7, 999)]
    assert shapes[0] == shapes[1] == shapes[2]
    members = [0, 1, 24, 999]
    for a in members:
        assert family.distance(a, a) == 0.0
        assert family.optimal_return(a) == optimal_return(a)
        np.testing.assert_array_equal(family.blocked_cells(a), furniture_mask(a))
        for b in members:
            hand = int(sum(furniture_mask(a)[y, x] != furniture_mask(b)[y, x] for y in range(16) for x in range(16)))
            assert family.distance(a, b) == family.distance(b, a) == hand
    assert family.distance(0, 1) > 0
    env = family.make_env(24, render_mode="ansi")
    assert isinstance(env, Offices) and env.member == 24 and env.render_mode == "ansi"
    assert family.describe(24) == f"office 24 (shortest path {shortest_path_length(24)} steps)"
    assert family.member_from_columns(*family.member_columns(24)) == 24
