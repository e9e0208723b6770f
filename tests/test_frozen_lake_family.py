"""Gymnasium's FrozenLake maps as a task family: the maps, the environments, the family's
knowledge (optimal return, distance), its arguments, and one short real training run."""

from __future__ import annotations

import collections

import gymnasium
import numpy as np
import pytest
from gymnasium.envs.toy_text.frozen_lake import generate_random_map

from multiadvisor import learn
from multiadvisor.families import FrozenLakeFamily, family_names, get_family

# FrozenLake's own action numbers.
LEFT, DOWN, RIGHT, UP = 0, 1, 2, 3
MOVES = {LEFT: (0, -1), DOWN: (1, 0), RIGHT: (0, 1), UP: (-1, 0)}


def hand_path(rows: tuple[str, ...]) -> list[int]:
    """Actions of a shortest hole-free path from 'S' (0, 0) to 'G' (n-1, n-1), by BFS."""
    n = len(rows)
    previous = {(0, 0): None}
    queue = collections.deque([(0, 0)])
    while queue:
        here = queue.popleft()
        for action, (dy, dx) in MOVES.items():
            y, x = here[0] + dy, here[1] + dx
            if 0 <= y < n and 0 <= x < n and rows[y][x] != "H" and (y, x) not in previous:
                previous[(y, x)] = (here, action)
                queue.append((y, x))
    actions, cell = [], (n - 1, n - 1)
    while previous[cell] is not None:
        cell, action = previous[cell]
        actions.append(action)
    return actions[::-1]


def test_maps_are_gymnasiums_seeded_maps_cached_and_differ_across_members():
    family = FrozenLakeFamily()
    for member in (0, 1, 999):
        assert family.map(member) == tuple(generate_random_map(size=4, p=0.8, seed=member))
        assert family.map(member) is family.map(np.int64(member))  # cached
        assert FrozenLakeFamily().map(member) == family.map(member)  # deterministic
        assert family.describe(member) == "/".join(family.map(member))
    maps = {family.map(m) for m in range(100)}
    assert len(maps) >= 40  # 4 x 4 maps repeat now and then; most differ
    for rows in maps:
        assert rows[0][0] == "S" and rows[3][3] == "G" and all(len(r) == 4 for r in rows)
    assert len(FrozenLakeFamily(size=8).map(3)) == 8


def test_environments_step_through_gymnasium_and_reach_the_goal():
    family = FrozenLakeFamily()
    for member in (0, 4, 5):
        env = family.make_env(member)
        assert env.spec.id == "FrozenLake-v1" and env.spec.max_episode_steps == 100
        assert env.observation_space == gymnasium.spaces.Discrete(16) and env.action_space == gymnasium.spaces.Discrete(4)
        assert ["".join(c.decode() for c in row) for row in env.unwrapped.desc] == list(family.map(member))
        obs, _ = env.reset(seed=0)
        assert obs == 0
        actions = hand_path(family.map(member))
        assert len(actions) == family.shortest_path_length(member)
        for k, action in enumerate(actions):  # not slippery: the moves go where they are told
            obs, reward, terminated, truncated, _ = env.step(action)
            assert terminated == (k == len(actions) - 1) and not truncated
        assert obs == 15 and reward == 1.0
        assert family.optimal_return(member) == 1.0
    holes = [c for c in range(16) if family.map(0)[c // 4][c % 4] == "H"]
    env = family.make_env(0)
    env.reset(seed=0)
    assert holes[0] == 4 and env.step(DOWN)[:3] == (4, 0.0, True)  # map 0 has a hole below the start
    short = FrozenLakeFamily(max_episode_steps=3).make_env(0)
    short.reset(seed=0)
    assert [short.step(UP)[3] for _ in range(3)] == [False, False, True]
    assert family.make_env(0, render_mode="ansi").render_mode == "ansi"


def test_optimal_return_is_one_for_every_member_without_slipping():
    family = FrozenLakeFamily()
    assert all(family.optimal_return(m) == 1.0 for m in range(1000))
    assert FrozenLakeFamily(slippery=True).optimal_return(0) is None
    # 6 moves are needed on a 4 x 4 map: a shorter limit makes the goal unreachable in time.
    assert FrozenLakeFamily(max_episode_steps=5).optimal_return(0) == 0.0


def test_distance_counts_the_cells_whose_hole_differs():
    family = FrozenLakeFamily()
    members = [0, 1, 2, 3, 4, 5]
    for a in members:
        assert family.distance(a, a) == 0.0
        for b in members:
            hand = sum(ca != cb and "H" in (ca, cb) for ra, rb in zip(family.map(a), family.map(b)) for ca, cb in zip(ra, rb))
            assert family.distance(a, b) == family.distance(b, a) == hand
    assert family.map(2) == family.map(3) and family.distance(2, 3) == 0.0  # a repeated map
    assert family.distance(0, 1) > 0
    assert family.blocked_cells(0).shape == (4, 4) and not family.blocked_cells(0).any()


def test_the_registered_family_and_its_names():
    family = get_family("frozen_lake")
    assert isinstance(family, FrozenLakeFamily) and "frozen_lake" in family_names()
    assert (family.name, family.num_members, family.num_observations, family.num_actions) == ("frozen_lake", 1000, 16, 4)
    assert family.grid_shape == (4, 4) and family.jax_env() is None and not family.has_jax_core
    with pytest.raises(NotImplementedError):
        family.params(0)
    eight = FrozenLakeFamily(size=8, num_members=10)
    assert (eight.name, eight.num_members, eight.num_observations, eight.grid_shape) == ("frozen_lake8", 10, 64, (8, 8))
    assert eight.make_env(9).observation_space == gymnasium.spaces.Discrete(64)
    assert FrozenLakeFamily(p=0.9, slippery=True).name == "frozen_lake_p09_slippery"


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"size": 1}, "size"),
        ({"size": 0}, "size"),
        ({"size": 4.0}, "size"),
        ({"size": True}, "size"),
        ({"num_members": 0}, "num_members"),
        ({"num_members": 2.5}, "num_members"),
        ({"p": 0.0}, r"p .*\(0, 1\]"),
        ({"p": 1.5}, r"p .*\(0, 1\]"),
        ({"p": "0.8"}, r"p .*\(0, 1\]"),
        ({"p": True}, r"p .*\(0, 1\]"),
        ({"slippery": "yes"}, "slippery"),
        ({"slippery": 1}, "slippery"),
        ({"max_episode_steps": 0}, "max_episode_steps"),
        ({"max_episode_steps": None}, "max_episode_steps"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FrozenLakeFamily(**kwargs)


@pytest.mark.parametrize("member", [-1, 1000, 2.5, True, None])
def test_bad_members_raise(member):
    family = FrozenLakeFamily()
    for method in (family.map, family.make_env, family.optimal_return, family.describe, family.blocked_cells):
        with pytest.raises(ValueError, match=r"member.*0\.\.999"):
            method(member)
    with pytest.raises(ValueError, match=r"member.*0\.\.999"):
        family.distance(0, member)


def test_tabular_learns_a_family_member():
    """Member 0 (SFFF/HHFF/FHHF/HFFG) winds round five holes; seed 0 reaches its goal in
    47 of 100 episodes and in all of the last 10."""
    family = get_family("frozen_lake")
    agent, log = learn(family.make_env(0), episodes=100, seed=0)
    assert log["return"][-10:].sum() >= 8, log["return"]
    assert agent.advice_table().shape == (16, 4)
    assert (agent.family, agent.member) == ("frozen_lake", 0)  # the family's agent: the commands take it
    agent.check_task(family, 0)
    with pytest.raises(ValueError, match="member 1"):
        agent.check_task(family, 1)
    with pytest.raises(ValueError, match="its family is 'frozen_lake', not 'offices'"):
        agent.check_task(get_family("offices"))


def test_episode_success_is_a_return_of_one():
    family = FrozenLakeFamily()
    env = family.make_env(0)
    env.reset(seed=0)
    for action in hand_path(family.map(0)):
        _, goal_reward, terminated, _, _ = env.step(action)
    env.reset(seed=0)
    _, hole_reward, _, _, _ = env.step(DOWN)  # map 0 has a hole below the start
    returns = np.array([goal_reward, hole_reward, 0.0])
    np.testing.assert_array_equal(family.episode_success(returns, np.array([6, 1, 100])), [True, False, False])
    assert family.worst_return == 0.0
