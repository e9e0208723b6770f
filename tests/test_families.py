"""Task families: one defined here, outside the package, trains, pools and advises, with its
JAX core (fused loop) and without one (stepping through Gymnasium); the registry refuses
bad names; Five Rooms as a family plans exactly what it planned before families existed."""

import dataclasses
import pathlib
import sqlite3
from typing import NamedTuple

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium import spaces

from multiadvisor.experiments.definitions import PROFILES
from multiadvisor.learner import BDPIConfig
from multiadvisor.experiments.runner import StudyRunner, plan_figure, plan_pool
from multiadvisor.families import FrozenLakeFamily, TaskFamily, get_family, register_family

SIZE = 5  # a 5 x 5 room; member k puts the goal on cell GOALS[k]
GOALS = tuple(range(SIZE, SIZE * SIZE))  # every cell but the top row (the start is cell 0)
MAX_STEPS = 60
DELTAS = ((-1, 0), (1, 0), (0, -1), (0, 1))  # up, down, left, right


def _table() -> np.ndarray:
    cells = np.arange(SIZE * SIZE)
    y, x = cells // SIZE, cells % SIZE
    columns = [np.where((0 <= y + dy) & (y + dy < SIZE) & (0 <= x + dx) & (x + dx < SIZE),
                        (y + dy) * SIZE + x + dx, cells) for dy, dx in DELTAS]
    return np.stack(columns, axis=1).astype(np.int32)


class Params(NamedTuple):
    transitions: jnp.ndarray
    goal: jnp.ndarray


class State(NamedTuple):
    cell: jnp.ndarray
    time: jnp.ndarray


def _reset(key, params):
    state = State(jnp.int32(0), jnp.int32(0))
    return state.cell, state


def _step(key, state, action, params):
    cell = params.transitions[state.cell, action]
    time = state.time + 1
    terminated = cell == params.goal
    truncated = (time >= MAX_STEPS) & ~terminated
    return cell, State(cell, time), jnp.where(terminated, 10.0, -1.0).astype(jnp.float32), terminated, truncated


class GoalRoom(gymnasium.Env):
    max_episode_steps = MAX_STEPS  # it truncates itself (learn warns of an environment that names no limit)

    def __init__(self, goal: int):
        self.goal, self.table = goal, _table()
        self.observation_space, self.action_space = spaces.Discrete(SIZE * SIZE), spaces.Discrete(4)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.cell, self.time = 0, 0
        return self.cell, {}

    def step(self, action):
        self.cell, self.time = int(self.table[self.cell, int(action)]), self.time + 1
        terminated = self.cell == self.goal
        return self.cell, 10.0 if terminated else -1.0, terminated, self.time >= MAX_STEPS and not terminated, {}


class GoalRooms(TaskFamily):
    """A family written by a user: the goal moves, the room stays."""

    name = "goal_rooms"
    num_members = len(GOALS)
    num_observations = SIZE * SIZE
    num_actions = 4
    grid_shape = (SIZE, SIZE)

    def make_env(self, member, render_mode=None):
        return GoalRoom(GOALS[self.check_member(member)])

    def jax_env(self):
        from multiadvisor.envs.jax_env import JaxEnv

        return JaxEnv(_reset, _step, SIZE * SIZE, 4, MAX_STEPS)

    def params(self, member):
        return Params(jnp.asarray(_table()), jnp.int32(GOALS[self.check_member(member)]))

    def optimal_return(self, member):
        y, x = divmod(GOALS[self.check_member(member)], SIZE)
        return 10.0 - (y + x - 1)

    def distance(self, a, b):
        (ya, xa), (yb, xb) = divmod(GOALS[a], SIZE), divmod(GOALS[b], SIZE)
        return float(abs(ya - yb) + abs(xa - xb))


class GoalRoomsInGymnasium(GoalRooms):
    """The same tasks without a JAX core: the runner steps them through Gymnasium."""

    name = "goal_rooms_gym"

    def jax_env(self):
        return None


def _mean_return(db, study, curve):
    with sqlite3.connect(db) as conn:
        return conn.execute(
            "SELECT AVG(e.return) FROM episodes e JOIN runs r ON r.id = e.run_id JOIN studies s ON s.id = r.study_id "
            "WHERE s.name = ? AND r.curve = ?", (study, curve)).fetchone()[0]


@pytest.mark.parametrize("family", [GoalRooms(), GoalRoomsInGymnasium()], ids=["jax-core", "gymnasium"])
def test_a_family_of_ones_own_trains_pools_and_advises(tmp_path, family):
    db = tmp_path / "results.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False, family=family) as runner:
        runner.run("fig5")
        # advice really reaches the agent: the table of an advised run is its advisors' Eq. 7
        spec = next(s for s in runner.plan_figure("fig5") if s.advisors)
        table = runner.advice_for(spec)
        assert table.shape == (SIZE * SIZE, 4)
        assert not np.allclose(table, 0.25)
        from multiadvisor.commands.study import write_study_report

        report = write_study_report(runner, "fig5", tmp_path / "out")
    with sqlite3.connect(db) as conn:
        families = {r[0] for r in conn.execute("SELECT family FROM studies")}
        assert families == {family.name}
        statuses = conn.execute("SELECT status, COUNT(*) FROM runs GROUP BY status").fetchall()
        assert statuses == [("done", PROFILES["smoke"].pool_size + 2 * 6)]
        members = conn.execute("SELECT kind, member_i, member_j FROM runs").fetchall()
        assert all(0 <= i < family.num_members and j == 0 for _, i, j in members)
        pool = {i for kind, i, _ in members if kind == "pool"}
        assert not pool & {i for kind, i, _ in members if kind == "advised"}
    # the family's episodes end at their goals and the store records it: a plumbing check, not
    # one of learning (4 episodes; a uniform policy reaches these goals too), which would fail
    # were every episode cut off at the step limit (a return of -MAX_STEPS)
    assert _mean_return(db, "pool", "pool (no advice)") > -MAX_STEPS
    text = report.read_text()
    assert "goal_rooms" in text and "fig5" in text
    assert (tmp_path / "out" / "fig5_advice_map_many.png").exists()


def test_five_rooms_as_a_family_plans_what_it_planned_before():
    """The plans are those of the paper-profile results in docs/results (members = door ids)."""
    pool = plan_pool(PROFILES["paper"], seed=0)
    five_rooms = get_family("five_rooms")
    store = pathlib.Path(__file__).resolve().parents[1] / "docs" / "results" / "paper.sqlite"
    with sqlite3.connect(f"file:{store}?mode=ro", uri=True) as conn:
        recorded = dict(((key, (i, j)) for key, i, j in conn.execute(
            "SELECT r.run_key, r.doors_i, r.doors_j FROM runs r JOIN studies s ON s.id = r.study_id "
            "WHERE s.name = 'pool' AND s.profile = 'paper'")))
    assert len(recorded) == len(pool) == 100
    assert {p.run_key: five_rooms.doors(p.member) for p in pool} == recorded
    specs = plan_figure("fig7", PROFILES["paper"], 0, pool)
    best = [s for s in specs if s.role.startswith("best")]
    for spec in best:
        advisor = next(p for p in pool if p.run_key == spec.advisors[0])
        distances = [five_rooms.distance(spec.member, p.member) for p in pool]
        assert five_rooms.distance(spec.member, advisor.member) == min(distances)


def test_registry_refuses_unknown_and_bad_names():
    with pytest.raises(ValueError, match="unknown task family 'nope'; known: .*five_rooms"):
        get_family("nope")
    with pytest.raises(ValueError, match="already registered"):
        register_family(get_family("five_rooms"))
    with pytest.raises(ValueError, match="family name"):
        register_family(GoalRooms(), name="has space")
    register_family(GoalRooms(), replace=True)
    assert get_family("goal_rooms").num_members == len(GOALS)


def test_registering_a_name_a_class_or_a_family_without_a_name_says_what_to_give():
    with pytest.raises(TypeError, match=r"a TaskFamily instance or a factory, not a name \('goal_rooms'\)"):
        register_family("goal_rooms")
    with pytest.raises(ValueError, match=r"needs a name for a TaskFamily class \(or pass an instance: register_family\(GoalRooms\(\)\)\)"):
        register_family(GoalRooms)

    class Unnamed(GoalRooms):
        name = None

    with pytest.raises(ValueError, match="the task family Unnamed declares no name"):
        register_family(Unnamed())


def test_check_task_takes_a_family_or_its_name():
    from multiadvisor.learner.agent import Agent
    from multiadvisor.learner.bdpi import init_agent, make_learner

    learner = make_learner(BDPIConfig(), 812, 4)
    agent = Agent.from_training(learner, init_agent(learner, jax.random.key(0)), doors=(3, 20))
    agent.check_task("five_rooms")
    agent.check_task(get_family("five_rooms"))
    with pytest.raises(ValueError, match="not an agent of the offices family"):
        agent.check_task("offices")
    # its doors name its member where no member is recorded: (3, 20) is not member 0
    member = get_family("five_rooms").member_from_doors((3, 20))
    agent.check_task("five_rooms", member)
    with pytest.raises(ValueError, match=rf"not an agent of the five_rooms family, member 0 .* of member {member}"):
        agent.check_task("five_rooms", 0)
    with pytest.raises(TypeError, match="check_task takes a task family or its name, got 5"):
        agent.check_task(5)


def test_a_family_of_ones_own_named_as_a_known_one_is_refused(tmp_path, monkeypatch):
    """A family module's class that takes a known family's name would stand in for it (its runs
    stored under that name): refused, naming both; the same class imported again is the same
    family."""
    (tmp_path / "own_families.py").write_text(
        "from test_families import GoalRooms\n"
        "class Impostor(GoalRooms):\n    name = 'five_rooms'\n"
        "class Twin(GoalRooms):\n    name = 'goal_rooms_twin'\n"
        "class OtherTwin(GoalRooms):\n    name = 'goal_rooms_twin'\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ValueError, match=r"'own_families:Impostor' is named 'five_rooms', the name of the family "
                                         r"FiveRoomsFamily already known here"):
        get_family("own_families:Impostor")
    assert get_family("five_rooms").num_observations == 812
    twin = get_family("own_families:Twin")
    assert get_family("own_families:Twin") is twin
    with pytest.raises(ValueError, match="'own_families:OtherTwin' is named 'goal_rooms_twin'.*Twin already known"):
        get_family("own_families:OtherTwin")


def test_a_broken_family_module_is_named(tmp_path, monkeypatch, capsys):
    """A module that does not compile, a constructor that raises and a family without a name
    give an error naming the family and the cause, on the command line without a traceback."""
    from multiadvisor.cli import main

    (tmp_path / "broken_syntax.py").write_text("def oops(:\n")
    (tmp_path / "broken_family.py").write_text(
        "from multiadvisor.families import TaskFamily\n"
        "from test_families import GoalRooms\n"
        "class Raises(GoalRooms):\n    def __init__(self):\n        raise RuntimeError('no room today')\n"
        "class Nameless(GoalRooms):\n    name = None\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ValueError, match=r"cannot load task family 'broken_syntax:X': SyntaxError"):
        get_family("broken_syntax:X")
    with pytest.raises(ValueError, match=r"cannot make task family 'broken_family:Raises': RuntimeError: no room today"):
        get_family("broken_family:Raises")
    with pytest.raises(ValueError, match=r"task family 'broken_family:Nameless' declares no name"):
        get_family("broken_family:Nameless")
    assert main(["train", "--family", "broken_syntax:X", "--member", "1", "--out", str(tmp_path / "a.npz")]) == 2
    err = capsys.readouterr().err
    assert "cannot load task family 'broken_syntax:X': SyntaxError" in err and "Traceback" not in err


def test_a_family_module_in_the_current_folder_is_found(tmp_path, monkeypatch):
    """As ``python -m`` would: a module beside the user, not on sys.path, is imported from the
    current folder; a module found nowhere is named with where it was looked for, and the
    folder is not left on sys.path."""
    import sys

    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    monkeypatch.chdir(tmp_path)
    (tmp_path / "family_here.py").write_text("from test_families import GoalRooms\nclass Here(GoalRooms):\n    name = 'rooms_here'\n")
    with pytest.raises(ValueError, match=r"'nowhere_here:X': ModuleNotFoundError: .*installed, on PYTHONPATH or in "
                                         r"the current folder"):
        get_family("nowhere_here:X")
    assert str(tmp_path) not in sys.path
    # a module found that lacks a package of its own: that package is named, without the hint
    (tmp_path / "needs_more.py").write_text("import no_such_dependency_here\n")
    with pytest.raises(ValueError, match=r"No module named 'no_such_dependency_here'$"):
        get_family("needs_more:X")
    assert str(tmp_path) not in sys.path
    assert get_family("family_here:Here").name == "rooms_here"
    assert sys.path[-1] == str(tmp_path)


def test_a_relative_module_name_is_refused(tmp_path, capsys):
    from multiadvisor.cli import main

    with pytest.raises(ValueError, match=r"absolute module name, got the relative '\.foo:Bar'"):
        get_family(".foo:Bar")  # import_module would raise a TypeError
    assert main(["train", "--family", "..foo:Bar", "--member", "1", "--out", str(tmp_path / "a.npz")]) == 2
    assert "got the relative '..foo:Bar'" in capsys.readouterr().err


def test_an_agent_learned_on_a_family_of_ones_own_is_that_familys(tmp_path, capsys):
    """make_env's environments say their family and member though GoalRoom says nothing of its
    task, so the agent learn trains is one of goal_rooms, member 3, for the command line too."""
    import multiadvisor
    from multiadvisor.cli import main

    family = GoalRooms()
    env = family.make_env(np.int64(3))
    assert (env.unwrapped.task_family, env.unwrapped.task_member) == ("goal_rooms", 3)
    agent, _ = multiadvisor.learn(env, episodes=2, seed=0)
    assert (agent.family, agent.member) == ("goal_rooms", 3)
    agent.check_task(family, 3)
    path = tmp_path / "goal.npz"
    agent.save(path)
    main(["evaluate", "--family", "test_families:GoalRooms", "--member", "4", "--advisors", str(path),
          "--episodes", "2"])
    assert "goal_rooms member 4" in capsys.readouterr().out
    with pytest.raises(ValueError, match="must be an integer in 0..19"):
        family.make_env(len(GOALS))


def test_members_are_checked():
    family = GoalRooms()
    for bad in (-1, len(GOALS), 2.5, True, "3"):
        with pytest.raises(ValueError, match=r"a member of the goal_rooms family must be an integer in 0\.\.19"):
            family.check_member(bad)


def test_a_pool_as_large_as_the_family_is_refused(tmp_path, capsys):
    from multiadvisor.cli import main

    with pytest.raises(ValueError, match="pool size must lie in 1..19"):
        StudyRunner(tmp_path / "r.sqlite", "smoke", pool_size=20, family=GoalRooms())
    assert not (tmp_path / "r.sqlite").exists()
    # the pool command's default size, the profile's, is checked as a given one is: before the store
    assert main(["pool", "--profile", "quick", "--family", "test_families:GoalRooms", "--db",
                 str(tmp_path / "p.sqlite"), "--no-progress"]) == 2
    assert ("--size must be at most 20 (the goal_rooms family's members), the quick profile's pool is 30"
            in capsys.readouterr().err)
    assert not (tmp_path / "p.sqlite").exists()


def test_the_command_line_takes_a_family_by_import_path(tmp_path, capsys):
    from multiadvisor.cli import main

    db = tmp_path / "cli.sqlite"
    args = ["study", "fig5", "--profile", "smoke", "--db", str(db), "--out", str(tmp_path / "out"), "--no-progress"]
    assert main(args + ["--family", "nope"]) == 2
    assert "unknown task family 'nope'" in capsys.readouterr().err
    assert main(args + ["--family", "test_families:NoSuchThing"]) == 2
    assert "cannot load task family" in capsys.readouterr().err
    assert not db.exists()
    assert main(args + ["--family", "test_families:GoalRooms", "--no-report"]) == 0
    with sqlite3.connect(db) as conn:
        assert {r[0] for r in conn.execute("SELECT family FROM studies")} == {"goal_rooms"}


def test_offices_fig5_runs_end_to_end_and_reports(tmp_path):
    """The issue's command at the smoke scale (the quick profile takes about 100 s here)."""
    from multiadvisor.cli import main

    db, out = tmp_path / "offices.sqlite", tmp_path / "out"
    assert main(["study", "fig5", "--family", "offices", "--profile", "smoke", "--db", str(db), "--out", str(out),
                 "--no-progress"]) == 0
    text = (out / "report.md").read_text()
    assert text.startswith("# Advised BDPI on offices")
    claim3 = text.split("## Claim 3")[1].split("## Claim 4")[0]
    assert "6 advisors, rho=1.0 > 4 advisors, rho=1.0" in claim3 and "Verdict:" in claim3
    for name in ("fig5_return.png", "fig5_normalised.png", "fig5_advice_map_many.png"):
        assert (out / name).exists(), name
    with sqlite3.connect(db) as conn:
        rows = conn.execute("SELECT member_i, member_j, status FROM runs").fetchall()
    assert len(rows) == PROFILES["smoke"].pool_size + 12 and all(j == 0 and s == "done" for _, j, s in rows)


class FlakyGoalRooms(GoalRooms):
    """Member 13 fails while ``broken`` is set: a run that fails for its own reason."""

    name = "flaky_goal_rooms"
    broken = True

    def params(self, member):
        if self.broken and member == 13:
            raise RuntimeError("member 13 fails on purpose")
        return super().params(member)


def test_a_failing_run_is_recorded_failed_the_rest_go_on_and_retry_failed_reruns_it(tmp_path):
    family = FlakyGoalRooms()
    members = [s.member for s in plan_pool(PROFILES["smoke"], 0, family=family)]
    assert 13 in members  # the plan is deterministic: the pool holds the failing member
    db = tmp_path / "flaky.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False, family=family) as runner:
        runner.run_pool()
    with sqlite3.connect(db) as conn:
        rows = dict(((i, (s, e)) for i, s, e in conn.execute("SELECT member_i, status, error FROM runs")))
    assert rows.pop(13)[0] == "failed" and {s for s, _ in rows.values()} == {"done"}
    with sqlite3.connect(db) as conn:
        assert "member 13 fails on purpose" in conn.execute("SELECT error FROM runs WHERE status = 'failed'").fetchone()[0]
    family.broken = False
    with StudyRunner(db, "smoke", seed=0, progress=False, family=family) as runner:
        runner.run_pool()  # a failed run is a result: it stays until asked for again
        with sqlite3.connect(db) as conn:
            assert conn.execute("SELECT COUNT(*) FROM runs WHERE status = 'failed'").fetchone()[0] == 1
        assert runner.discard_failed("fig5") == 1
        runner.run_pool()
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT status, COUNT(*) FROM runs GROUP BY status").fetchall() == [
            ("done", PROFILES["smoke"].pool_size)]


def test_a_study_with_failed_runs_says_so_and_exits_1(tmp_path, capsys, monkeypatch):
    """The study once printed "done" and exited 0 whatever had failed."""
    from multiadvisor.cli import main

    args = ["study", "fig5", "--profile", "smoke", "--db", str(tmp_path / "f.sqlite"), "--no-report", "--no-progress",
            "--family", "test_families:FlakyGoalRooms"]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "failed, recorded with their errors" in err and "the first, pool-" in err
    assert "of study 'pool': RuntimeError: member 13 fails on purpose. --retry-failed computes them again" in err
    monkeypatch.setattr(FlakyGoalRooms, "broken", False)
    assert main(args + ["--retry-failed"]) == 0
    assert "failed" not in capsys.readouterr().err
    # the pool command says so too, and its --retry-failed (which it lacked) computes them again
    monkeypatch.setattr(FlakyGoalRooms, "broken", True)
    pool = ["pool", "--profile", "smoke", "--size", "19", "--episodes", "2", "--db", str(tmp_path / "p.sqlite"),
            "--no-progress", "--family", "test_families:FlakyGoalRooms"]
    assert main(pool) == 1
    assert "1 run failed, recorded with its error" in capsys.readouterr().err
    assert main(pool) == 1  # a failed run stays until asked for again
    monkeypatch.setattr(FlakyGoalRooms, "broken", False)
    assert main(pool + ["--retry-failed"]) == 0


def _play(env, actions):
    """(return, length) of one episode that plays ``actions`` until it ends."""
    env.reset(seed=0)
    total, length = 0.0, 0
    for action in actions:
        _, reward, terminated, truncated, _ = env.step(int(action))
        total, length = total + float(reward), length + 1
        if terminated or truncated:
            break
    return total, length


@pytest.mark.parametrize("name, member", [("five_rooms", 26 * 3 + 20), ("offices", 24)])
def test_episode_success_reads_the_goal_from_return_and_length(name, member):
    """An episode along the shortest path reaches the goal, one that only pushes against the
    top wall never does; the family tells them apart from (return, length) alone."""
    family = get_family(name)
    env = family.make_env(member)
    if name == "five_rooms":
        from multiadvisor.envs import five_rooms, paths

        doors = family.doors(member)
        distance, table, cell = paths.distances_to_goal(doors), five_rooms.transition_table(doors), five_rooms.START_CELL
    else:
        from multiadvisor.envs import offices

        distance, table, cell = offices._distances(member), offices.transition_table(member), offices.START_CELL
    distance, table, path = np.asarray(distance).reshape(-1), np.asarray(table), []
    while distance[cell] > 0:  # greedy descent of the distance to the goal: a shortest path
        action = int(np.argmin([distance[table[cell, a]] if distance[table[cell, a]] >= 0 else 1e9 for a in range(4)]))
        path.append(action)
        cell = int(table[cell, action])
    success = _play(env, path)
    failure = _play(env, [0] * 1000)  # up, forever: truncated at the step limit
    returns, lengths = np.array([success[0], failure[0]]), np.array([success[1], failure[1]])
    np.testing.assert_array_equal(family.episode_success(returns, lengths), [True, False])
    assert failure == (family.worst_return, -family.worst_return)  # -1 on each step of the limit
    # a goal reached on the very last allowed step is still a success
    limit = int(-family.worst_return)
    assert family.episode_success(np.array([100.0 - (limit - 1)]), np.array([limit])).tolist() == [True]
    with pytest.raises(ValueError, match="same shape"):
        family.episode_success(returns, lengths[:1])


def test_five_rooms_marks_its_doors_and_other_families_nothing():
    from multiadvisor.envs.five_rooms import wall_mask

    family = get_family("five_rooms")
    cells = family.marked_cells(family.member((3, 20)))
    assert cells == [(9, 3), (19, 22)]  # door columns skip the vertical walls at x = 9 and 18
    walls = np.asarray(wall_mask((3, 20)))
    assert not any(walls[y, x] for y, x in cells) and walls[9, 4] and walls[19, 21]
    assert family.door_pair(family.member((3, 20))) == (3, 20) and family.member_from_doors((3, 20)) == 98
    offices = get_family("offices")
    assert offices.marked_cells(5) == [] and offices.door_pair(5) is None
    with pytest.raises(NotImplementedError):
        offices.member_from_doors((1, 2))
    assert GoalRooms().episode_success(np.zeros(2), np.ones(2)) is None  # a family that cannot tell


class DoorGoalRooms(GoalRooms):
    """A user's family that names its members by a door pair, with ``door_pair`` alone (the
    optional ``member_from_doors`` left out)."""

    name = "door_goal_rooms"

    def door_pair(self, member):
        return (int(GOALS[self.check_member(member)]), 0)


def test_an_agent_of_a_family_with_door_pairs_only_loads(tmp_path):
    from multiadvisor.learner import load_agent
    from multiadvisor.learner.agent import Agent
    from multiadvisor.learner.bdpi import init_agent, make_learner

    family = DoorGoalRooms()
    register_family(family, replace=True)
    learner = make_learner(BDPIConfig(), family.num_observations, family.num_actions)
    state = init_agent(learner, jax.random.key(0))
    member = 2
    agent = Agent.from_training(learner, state, doors=family.door_pair(member), seed=1, episodes=3,
                                family=family.name, member=member)
    agent.save(tmp_path / "a.npz")
    loaded = load_agent(tmp_path / "a.npz")
    assert (loaded.family, loaded.member, loaded.doors) == (family.name, member, family.door_pair(member))
    # doors of another member: refused before a file exists that load_agent would refuse
    with pytest.raises(ValueError, match=r"^Agent.from_training: doors \[8, 0\] disagrees with member 2 "):
        Agent.from_training(learner, state, doors=family.door_pair(3), family=family.name, member=member)
    with pytest.raises(ValueError, match=r"b.npz: not saved: doors \[8, 0\] disagrees with member 2 "):
        dataclasses.replace(agent, doors=family.door_pair(3)).save(tmp_path / "b.npz")
    assert not (tmp_path / "b.npz").exists()


class SmallLakes(FrozenLakeFamily):
    """A family of one's own with goal shares (FrozenLake maps of 3 x 3: "frozen_lake3")."""

    def __init__(self):
        super().__init__(size=3, num_members=40)


def test_report_and_zero_shot_take_a_family_of_your_own(tmp_path, capsys, monkeypatch):
    """A store records a family by its name: a later process that has not imported it is told
    so (the report goes on without the family's goal shares, zero-shot stops), and --family
    brings it in."""
    from multiadvisor.cli import main
    from multiadvisor.families import base

    db, out = tmp_path / "own.sqlite", tmp_path / "out"
    assert main(["study", "fig5", "--profile", "smoke", "--db", str(db), "--out", str(out), "--no-progress",
                 "--no-zero-shot", "--family", "test_families:SmallLakes"]) == 0
    full = (out / "report.md").read_text()
    monkeypatch.delitem(base._FACTORIES, "frozen_lake3")  # a fresh process: the family is not registered
    monkeypatch.delitem(base._INSTANCES, "frozen_lake3")
    capsys.readouterr()
    assert main(["report", "--db", str(db), "--out", str(tmp_path / "bare")]) == 0
    assert "task family 'frozen_lake3' not known to this process" in capsys.readouterr().err
    assert "n/a" in (tmp_path / "bare" / "report.md").read_text() and "n/a" not in full
    assert main(["zero-shot", "--db", str(db), "--no-progress"]) == 2
    assert "--family package.module:Class" in capsys.readouterr().err
    assert main(["report", "--db", str(db), "--out", str(out), "--family", "test_families:SmallLakes"]) == 0
    assert "not known" not in capsys.readouterr().err
    assert (out / "report.md").read_text().split("\n", 3)[3] == full.split("\n", 3)[3]  # all but its time
    assert main(["zero-shot", "--db", str(db), "--no-progress", "--family", "test_families:SmallLakes"]) == 0
    assert main(["zero-shot", "--db", str(db), "--family", "frozen_lake3"]) == 2
    assert "give a family of your own as package.module:Class" in capsys.readouterr().err
    # a family of one's own that no study of the store uses: said, and the report goes on
    assert main(["report", "--db", str(db), "--out", str(out), "--family", "test_families:SmallLakes",
                 "--family", "test_families:GoalRoomsInGymnasium"]) == 0
    err = capsys.readouterr().err
    assert (f"report: warning: no study of {db} is of --family test_families:GoalRoomsInGymnasium (the "
            "'goal_rooms_gym' family)") in err and "SmallLakes" not in err


def test_a_trainer_refuses_the_parameters_of_another_familys_environment():
    """Offices parameters in a Five Rooms trainer (and the reverse) once ran, their cells
    clamped into the other table, and gave numbers of neither task."""
    import multiadvisor
    from multiadvisor import envs

    config = BDPIConfig(num_critics=2, batch_size=16, buffer_size=64)
    offices = get_family("offices")
    five_rooms = multiadvisor.make_trainer(config, 1)
    in_offices = multiadvisor.make_trainer(config, 1, env=offices.jax_env())
    with pytest.raises(ValueError, match=r"env_params are not this environment's: EnvParams\(\.member int32\[\]"):
        five_rooms.train(jax.random.PRNGKey(0), offices.params(3), jnp.full((812, 4), 0.25))
    with pytest.raises(ValueError, match=r"it takes EnvParams\(\.member int32\[\], \.transitions int32\[256, 4\]\)"):
        in_offices.train(jax.random.PRNGKey(0), envs.make_params((3, 20)), jnp.full((256, 4), 0.25))
    stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), offices.params(3), offices.params(4))
    with pytest.raises(ValueError, match="env_params are not this environment's"):
        five_rooms.train_batch(jax.random.split(jax.random.PRNGKey(0)), stacked, jnp.full((2, 812, 4), 0.25))
    agent, log = in_offices.train(jax.random.PRNGKey(0), offices.params(3), jnp.full((256, 4), 0.25))
    assert log.returns.shape == (1,)


class MisdeclaredRooms(GoalRoomsInGymnasium):
    """Declares 24 observations where its rooms have 25."""

    name = "misdeclared_rooms"
    num_observations = SIZE * SIZE - 1


def test_a_family_whose_environments_are_not_what_it_declares_is_refused_by_name(tmp_path):
    """The study once failed later with a message about an actor's shapes."""
    with pytest.raises(ValueError, match=r"the misdeclared_rooms family declares Discrete\(24\) observations and "
                                         r"Discrete\(4\) actions; its make_env\(3\) gives Discrete\(25\) and Discrete\(4\)"):
        MisdeclaredRooms().make_env(3)
    with StudyRunner(tmp_path / "r.sqlite", "smoke", seed=0, progress=False, family=MisdeclaredRooms()) as runner:
        runner.run_pool()
        errors = [r[0] for r in sqlite3.connect(tmp_path / "r.sqlite").execute("SELECT error FROM runs")]
    assert errors and all("declares Discrete(24) observations" in e for e in errors)


def test_a_family_that_declares_no_members_is_refused_when_registered(monkeypatch):
    from multiadvisor.families import base

    monkeypatch.setattr(base, "_FACTORIES", dict(base._FACTORIES))  # the registry as it was, after
    monkeypatch.setattr(base, "_INSTANCES", dict(base._INSTANCES))

    class Empty(GoalRooms):
        name = "empty_rooms"
        num_members = 0

    with pytest.raises(ValueError, match=r"the task family 'empty_rooms' declares num_members = 0; it must be a "
                                         r"positive integer"):
        register_family(Empty())
    register_family(Empty, name="empty_rooms")  # a factory: checked when first made
    with pytest.raises(ValueError, match="declares num_members = 0"):
        get_family("empty_rooms")


def test_a_gymnasium_family_without_a_step_limit_is_refused_before_anything_is_written(tmp_path):
    """Trained through Gymnasium, an environment that never cuts an episode off could hold a
    study for ever: its family is checked on one member before a run is stored."""

    class Endless(GoalRoom):
        max_episode_steps = None

    class EndlessRooms(GoalRoomsInGymnasium):
        name = "endless_rooms"

        def make_env(self, member, render_mode=None):
            return Endless(GOALS[self.check_member(member)])

    with StudyRunner(tmp_path / "r.sqlite", "smoke", seed=0, progress=False, family=EndlessRooms()) as runner:
        with pytest.raises(ValueError, match=r"the endless_rooms family's make_env\(0\) gives an environment that "
                                             r"names no step limit .* gymnasium.wrappers.TimeLimit"):
            runner.run("fig5")
    with sqlite3.connect(tmp_path / "r.sqlite") as conn:
        assert conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 0
