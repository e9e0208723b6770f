"""``learn`` on Gymnasium environments (real, short training runs that must learn), the
advice inputs it accepts, and the errors for spaces it does not support."""

from __future__ import annotations

import dataclasses

import gymnasium
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium import spaces

from multiadvisor.envs import FiveRooms
from multiadvisor.learner import BDPIConfig, advice_table, best_advisor, combine_advisors, evaluate, learn
from multiadvisor.learner.episodes import EPISODE_FIELDS

SMALL_NEURAL = BDPIConfig(backend="neural", num_critics=2, hidden_units=16, batch_size=32, buffer_size=256, gradient_steps=2)


def frozen_lake(map_name: str = "4x4"):
    return gymnasium.make("FrozenLake-v1", is_slippery=False, map_name=map_name)


def oracle_table(env) -> np.ndarray:
    """(S, A): 0.97 on an action of a shortest hole-free path to the goal, 0.01 elsewhere,
    from the environment's own transition model (relaxation of distances to the goal)."""
    model, desc = env.unwrapped.P, env.unwrapped.desc.reshape(-1)
    n, num_actions = len(model), len(model[0])
    following = np.array([[model[s][a][0][1] for a in range(num_actions)] for s in range(n)])
    distance = np.where(desc == b"G", 0.0, np.inf)
    for _ in range(n):
        through = np.where(desc[following] == b"H", np.inf, distance[following])
        distance = np.where(desc == b"G", 0.0, np.where(desc == b"H", np.inf, 1.0 + through.min(axis=1)))
    best = np.where(desc[following] == b"H", np.inf, distance[following]).argmin(axis=1)
    table = np.full((n, num_actions), 0.01, np.float32)
    table[np.arange(n), best] = 0.97
    return table


def test_tabular_learns_frozen_lake_4x4():
    agent, log = learn(frozen_lake(), episodes=100, seed=0)
    assert set(log) == set(EPISODE_FIELDS) and all(v.shape == (100,) for v in log.values())
    np.testing.assert_array_equal(log["env_steps"], np.cumsum(log["length"]))
    assert np.all(log["bumps"] <= log["length"])
    assert log["return"][-10:].sum() >= 8, log["return"]
    assert agent.family == "FrozenLake-v1" and agent.episodes == 100 and agent.seed == 0
    assert agent.advice_table().shape == (16, 4)


def test_tabular_finds_the_sparse_reward_of_frozen_lake_8x8():
    """docs/design.md section 5 (ties): with zero tables and argmax-to-first every greedy target would
    be action 0 (left) until a reward differs, and the agent would never reach the goal.
    The tiny random initial Q-values break the ties; with them BDPI also learns to avoid
    the holes (their value goes to 0 while the others keep their small positive noise),
    finds the goal and keeps reaching it. Seed 0 reaches it 71 times in 80 episodes; seeds
    1-4 first reach it by episode 53 and at least 27 times in 80; seed 5 not within 80."""
    _, log = learn(frozen_lake("8x8"), episodes=80, seed=0)
    assert (log["return"] > 0).sum() >= 10, log["return"]



def test_callable_advisor_guides_the_agent_from_the_first_episode():
    env = frozen_lake()
    table = oracle_table(env)
    _, advised = learn(env, episodes=20, seed=1, advisors=[lambda s: table[s]])
    _, plain = learn(frozen_lake(), episodes=20, seed=1)
    assert advised["return"].mean() >= 0.6, advised["return"]
    assert advised["return"].mean() > plain["return"].mean() + 0.4
    assert advised["fallbacks"].sum() == 0  # the oracle never zeroes an action


def test_learn_records_bumps_and_doors_on_five_rooms():
    """Bumps = steps where the observation did not change and the episode did not end: on
    Five Rooms exactly the environment's own ``bumped`` flag."""

    class CountBumps(gymnasium.Wrapper):
        bumps = 0

        def step(self, action):
            result = super().step(action)
            CountBumps.bumps += bool(result[4]["bumped"])
            return result

    agent, log = learn(CountBumps(FiveRooms((3, 20))), config=BDPIConfig(num_critics=2, batch_size=32), episodes=2, seed=0)
    assert log["bumps"].sum() == CountBumps.bumps > 0
    assert (agent.doors, agent.family) == ((3, 20), "five_rooms")
    assert list(log["length"]) == [500, 500] and list(log["return"]) == [-500.0, -500.0]


class OneStep(gymnasium.Env):
    """One state, two actions, reward 1; every episode ends after one step, by termination
    or by truncation."""

    observation_space = spaces.Discrete(1)
    action_space = spaces.Discrete(2)
    max_episode_steps = 1

    def __init__(self, terminate: bool):
        self.terminate = terminate

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 0, {}

    def step(self, action):
        return 0, 1.0, self.terminate, not self.terminate, {}


def test_truncation_bootstraps_and_termination_does_not():
    config = BDPIConfig(num_critics=2, batch_size=8, buffer_size=64)
    terminated, log = learn(OneStep(terminate=True), config=config, episodes=100, seed=0)
    truncated, _ = learn(OneStep(terminate=False), config=config, episodes=100, seed=0)
    np.testing.assert_allclose(np.asarray(terminated.state.critics.q_a), 1.0, atol=1e-3)  # r, and V(s') = 0
    assert np.asarray(truncated.state.critics.q_a).min() > 2.0  # r + gamma V(s'): values keep growing
    assert log["bumps"].sum() == 0 and log["length"].sum() == 100  # a terminating step is no bump
    # truncation="terminal" (the original BDPI's): the cut-off step ends the episode for the
    # critics too, and stays a bump (the observation did not change; the task did not end)
    ended, ended_log = learn(OneStep(terminate=False), config=dataclasses.replace(config, truncation="terminal"),
                             episodes=100, seed=0)
    np.testing.assert_allclose(np.asarray(ended.state.critics.q_a), 1.0, atol=1e-3)
    assert ended_log["bumps"].sum() == 100


def test_an_environment_without_a_step_limit_is_warned_of():
    """Unlimited names no limit (its episodes end, but learn cannot know they will); a TimeLimit
    around it, or the project's own environments, name one and get no warning."""
    import warnings

    from multiadvisor.learner.gym_spaces import step_limit

    class Unlimited(OneStep):
        max_episode_steps = None

    config = BDPIConfig(num_critics=2, batch_size=8, buffer_size=64)
    with pytest.warns(UserWarning, match="learn: this environment names no step limit"):
        learn(Unlimited(terminate=True), config=config, episodes=1, seed=0)
    with pytest.warns(UserWarning, match="evaluate: this environment names no step limit"):
        evaluate(Unlimited(terminate=True), episodes=1)
    limited = gymnasium.wrappers.TimeLimit(Unlimited(terminate=True), 5)
    assert (step_limit(limited), step_limit(FiveRooms((3, 20))), step_limit(gymnasium.make("FrozenLake-v1"))) == (
        5, 500, 100)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        learn(limited, config=config, episodes=1, seed=0)
        evaluate(gymnasium.make("multiadvisor/FiveRooms-v0", doors=(3, 20)), episodes=1)


def test_an_observation_outside_its_space_is_refused():
    """An index beyond the Discrete space (its updates dropped, its row clamped) and a NaN
    vector (it would reach every network) stop learn and evaluate, naming the observation."""

    class Escapes(OneStep):
        def step(self, action):
            return 7, 1.0, True, False, {}

    class Vanishes(gymnasium.Env):
        observation_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        action_space = spaces.Discrete(2)
        max_episode_steps = 3

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return np.zeros(2, np.float32), {}

        def step(self, action):
            return np.array([0.0, np.nan], np.float32), 0.0, True, False, {}

    config = BDPIConfig(num_critics=2, batch_size=8, buffer_size=64)
    outside = r"observation 7, outside its observation space Discrete\(1, start=0\)"
    with pytest.raises(ValueError, match=outside):
        learn(Escapes(terminate=True), config=config, episodes=2, seed=0)
    with pytest.raises(ValueError, match=outside):
        evaluate(Escapes(terminate=True), episodes=1)
    with pytest.raises(ValueError, match="an observation that is not finite"):
        learn(Vanishes(), config=SMALL_NEURAL, episodes=1, seed=0)


def test_box_observations_with_the_neural_backend():
    agent, log = learn("CartPole-v1", config=SMALL_NEURAL, episodes=3, seed=0)
    assert all(v.shape == (3,) for v in log.values())
    assert np.all(log["length"] >= 1) and np.all(log["return"] == log["length"])
    assert not agent.index_inputs and agent.num_observations == 4 and agent.num_actions == 2
    probabilities = agent.action_probabilities(np.zeros(4, np.float32))
    assert probabilities.shape == (2,) and np.isclose(probabilities.sum(), 1.0)
    assert agent.action_probabilities(np.zeros((5, 4), np.float32)).shape == (5, 2)
    with pytest.raises(ValueError, match="Discrete observation space"):
        agent.advice_table()
    # Vector observations: advisors (an agent and a callable) are evaluated at every step, on
    # the step's observation.
    seen = []
    _, advised = learn("CartPole-v1", config=SMALL_NEURAL, episodes=2, seed=1,
                       advisors=[agent, lambda obs: seen.append(np.array(obs)) or [0.5, 0.5]], rho=0.8)
    assert len(seen) == advised["env_steps"][-1] == advised["length"].sum()
    assert all(obs.shape == (4,) and obs.dtype == np.float32 for obs in seen)
    assert len({obs.tobytes() for obs in seen}) > 1  # the observations move: one call a step


@pytest.mark.filterwarnings("ignore:learn. this environment names no step limit")  # Blackjack-v1: tested above
def test_unsupported_spaces_raise():
    with pytest.raises(ValueError, match="tabular backend needs a Discrete observation space"):
        learn("CartPole-v1", episodes=1)
    with pytest.raises(ValueError, match="Discrete action space"):
        learn("Pendulum-v1", config=SMALL_NEURAL, episodes=1)
    with pytest.raises(ValueError, match="Discrete or 1-D Box observation spaces"):
        learn("Blackjack-v1", config=SMALL_NEURAL, episodes=1)
    from gymnasium import spaces
    from gymnasium.wrappers import TimeLimit

    empty = gymnasium.make("CartPole-v1")
    empty.observation_space = spaces.Box(0.0, 1.0, (0,), np.float32)  # a network of no inputs, before any step
    with pytest.raises(ValueError, match=r"learn needs observations of at least one number; this environment's are Box"):
        learn(TimeLimit(empty, 10), config=SMALL_NEURAL, episodes=1)
    with pytest.raises(ValueError, match="at least one advisor"):
        learn("CartPole-v1", config=SMALL_NEURAL, episodes=1, advisors=[])
    with pytest.raises(ValueError, match="rho"):
        learn("CartPole-v1", config=SMALL_NEURAL, episodes=1, advisors=[lambda obs: [0.5, 0.5]], rho=-0.1)
    with pytest.raises(ValueError, match="episodes must be a positive integer"):
        learn(frozen_lake(), episodes=0)
    for run in (learn, evaluate):
        with pytest.raises(TypeError, match="env must be a Gymnasium environment or a registered id, got NoneType"):
            run(None)
        with pytest.raises(ValueError, match=r"episodes must be at most 2\*\*31 - 1, got 3000000000"):
            run(frozen_lake(), episodes=3_000_000_000)  # once a 24 GB log, then an overflow


@pytest.mark.parametrize("arguments, error, message", [
    ({"config": {"backend": "tabular"}}, TypeError, "config must be a BDPIConfig, got dict"),
    ({"seed": -1}, ValueError, r"seed must be an integer in 0 \.\. 2\*\*32 - 1, got -1"),
    ({"seed": 2**70}, ValueError, r"seed must be an integer in 0 \.\. 2\*\*32 - 1"),
    ({"seed": "x"}, ValueError, "seed must be an integer"),
    ({"rho": "0.5", "advisors": [lambda s: [0.25] * 4]}, TypeError, "rho must be a number in"),
    ({"rho": True, "advisors": [lambda s: [0.25] * 4]}, TypeError, "rho must be a number in"),
    ({"correction": "no"}, TypeError, "correction must be True or False, got 'no'"),
    ({"advisors": lambda s: [0.25] * 4}, TypeError, r"advisors must be a sequence of advisors .* got one function"),
    ({"advisors": np.full((16, 4), 0.25)}, TypeError, r"advisors must be a sequence .* got one ndarray: wrap it"),
])
def test_learn_refuses_arguments_of_the_wrong_kind_before_it_trains(arguments, error, message):
    with pytest.raises(error, match=message):
        learn(frozen_lake(), **{"episodes": 1, **arguments})


def test_learn_takes_rho_as_a_jax_or_numpy_number_and_checks_it_without_advisors():
    oracle = oracle_table(frozen_lake())
    runs = [learn(frozen_lake(), episodes=2, seed=3, advisors=[oracle], rho=rho)[1]
            for rho in (float(np.float32(0.9)), np.float32(0.9), jnp.float32(0.9))]
    for log in runs[1:]:
        for name in EPISODE_FIELDS:
            np.testing.assert_array_equal(log[name], runs[0][name])
    with pytest.raises(ValueError, match=r"rho must lie in \[0, 1\]"):
        learn(frozen_lake(), episodes=1, rho=1.5)  # no advisors: still a bad argument


def test_advice_table_accepts_agents_callables_and_arrays():
    agent, _ = learn(frozen_lake(), episodes=3, seed=0)
    oracle = oracle_table(frozen_lake())
    combined = advice_table([agent, lambda s: oracle[s], oracle], rho=0.8)
    expected = combine_advisors(np.stack([agent.advice_table(), oracle, oracle]), 0.8)
    np.testing.assert_allclose(np.asarray(combined), np.asarray(expected), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(combined).sum(axis=1), 1.0, rtol=1e-5)
    with pytest.raises(ValueError, match="at least one advisor"):
        advice_table([])
    with pytest.raises(ValueError, match="rho"):
        advice_table([oracle], rho=1.5)
    with pytest.raises(ValueError, match="num_observations"):
        advice_table([lambda s: oracle[s]])
    with pytest.raises(ValueError, match=r"advisor 1's advice has shape \(16, 3\)"):
        advice_table([oracle, oracle[:, :3]])
    from multiadvisor.families import get_family

    office, _ = learn(get_family("offices").make_env(3), episodes=1, seed=0)  # an agent that says its family
    with pytest.raises(ValueError, match=r"advisor 1 \(an agent of the offices family\)'s advice has shape \(256, 4\)"):
        advice_table([oracle, office])
    with pytest.raises(ValueError, match=r"^b\.npz's advice must hold finite, non-negative probabilities"):
        advice_table([oracle, -oracle], names=["a.npz", "b.npz"])  # named as the caller knows them
    with pytest.raises(ValueError, match="1 names for 2 advisors"):
        advice_table([oracle, oracle], names=["a.npz"])


def test_best_advisor_is_the_nearest_door_configuration_ties_to_the_lower_index():
    assert best_advisor((5, 5), [(0, 0), (5, 7), (6, 4), (4, 6)]) == 1  # the last three all at distance 2
    assert best_advisor((5, 5), [(0, 0), (9, 9), (5, 4)]) == 2
    assert best_advisor((12, 12), [(12, 12)]) == 0
    with pytest.raises(ValueError, match="at least one advisor"):
        best_advisor((5, 5), [])
    with pytest.raises(ValueError, match="doors"):
        best_advisor((5, 5), [(30, 0)])


def test_the_agent_records_the_task_its_environment_names():
    """A Five Rooms or Offices environment says which family and member it is
    (``task_family``, ``task_member``); an environment that does not is named by its id."""
    from multiadvisor.envs.offices_gym import Offices

    agent, _ = learn(FiveRooms((3, 20)), episodes=1, seed=0)
    assert (agent.family, agent.member, agent.doors) == ("five_rooms", 26 * 3 + 20, (3, 20))
    agent, _ = learn(Offices(7), episodes=1, seed=0)
    assert (agent.family, agent.member, agent.doors) == ("offices", 7, None)
    agent, _ = learn(frozen_lake(), episodes=1, seed=0)
    assert (agent.family, agent.member, agent.doors) == ("FrozenLake-v1", None, None)


def test_an_advisor_that_is_no_advisor_is_named_and_one_of_another_family_is_warned_of(tmp_path):
    """A path, None or a dict once reached NumPy's conversion ("could not convert string to
    float"); an Offices agent advising on a FrozenLake map of as many cells ran without a word."""
    import warnings

    from multiadvisor.families import get_family

    config = BDPIConfig(num_critics=2, batch_size=16, buffer_size=64)
    env = gymnasium.make("FrozenLake-v1", desc=["S" + "F" * 15] + ["F" * 16] * 14 + ["F" * 15 + "G"])
    for advisors, message in ((["advisor.npz"], r"advisor 0 is str 'advisor.npz': an advisor is an Agent "
                                                r"\(multiadvisor.load_agent reads a checkpoint\)"),
                              ([np.full((256, 4), 0.25), None], "advisor 1 is NoneType None"),
                              ({"a": np.full((256, 4), 0.25)}, "got a mapping: give a list of its values")):
        for run in (lambda: learn(env, config=config, episodes=1, advisors=advisors),
                    lambda: evaluate(env, advisors=advisors), lambda: advice_table(advisors)):
            with pytest.raises(TypeError, match=message):
                run()
    with pytest.raises(ValueError, match="num_observations must be a positive integer, got 0"):  # once NumPy's
        advice_table([lambda s: [0.5, 0.5]], num_observations=0)  # "need at least one array to stack"
    table = np.full((256, 4), 0.25)
    for advisors in ((t for t in [table]), np.stack([table, table])):  # a generator, one stacked array: taken
        assert learn(env, config=config, episodes=1, advisors=advisors)[1]["return"].shape == (1,)
    assert evaluate(env, advisors=(t for t in [table]), episodes=1)["return"].shape == (1,)
    assert evaluate(env, advisors=np.stack([table, table]), episodes=1)["return"].shape == (1,)
    office, _ = learn(get_family("offices").make_env(3), config=config, episodes=1)
    with pytest.warns(UserWarning, match=r"learn: agents of other task families \(offices\) advise on an "
                                         r"environment of the FrozenLake-v1 family"):
        learn(env, config=config, episodes=1, advisors=[office])
    rooms, _ = learn(gymnasium.make("multiadvisor/FiveRooms-v0"), config=config, episodes=1)
    with warnings.catch_warnings():  # other sizes: refused, with no warning that says they match
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=r"advice has shape \(812, 4\), expected \(256, 4\)"):
            learn(env, config=config, episodes=1, advisors=[rooms])
        with pytest.raises(ValueError, match=r"advice has shape \(812, 4\), expected \(256, 4\)"):
            evaluate(env, advisors=[rooms], episodes=1)
    with pytest.warns(UserWarning, match=r"evaluate: agents of other task families \(offices\)"):
        evaluate(env, agent=office)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        evaluate(get_family("offices").make_env(4), agent=office, advisors=[office, np.full((256, 4), 0.25)])


def test_an_agent_of_a_family_behind_a_vector_wrapper_saves_and_loads(tmp_path):
    """The family's name comes from the environment under the wrapper; its inputs are vectors,
    which the check of a checkpoint against its family's sizes must let be."""
    from multiadvisor.families import get_family
    from multiadvisor.learner import load_agent

    class OneHot(gymnasium.ObservationWrapper):
        def __init__(self, env):
            super().__init__(env)
            self.observation_space = spaces.Box(0.0, 1.0, (16,), np.float32)

        def observation(self, observation):
            return np.eye(16, dtype=np.float32)[observation]

    agent, _ = learn(OneHot(get_family("frozen_lake").make_env(3)), config=SMALL_NEURAL, episodes=1, seed=0)
    assert (agent.family, agent.member, agent.index_inputs) == ("frozen_lake", 3, False)
    agent.save(tmp_path / "vector.npz")
    again = load_agent(tmp_path / "vector.npz")
    assert (again.family, again.member, again.index_inputs, again.num_observations) == ("frozen_lake", 3, False, 16)


def test_rho_without_advisors_warns():
    """Eq. 7's rho acts on advisors only: given without them it changes nothing, which learn
    says, as `multiadvisor train` does (the correction is left alone: with uniform advice its
    factor is 1 - 4e-6, not 1)."""
    with pytest.warns(UserWarning, match="learn: rho=0.5 has no effect without advisors"):
        learn(gymnasium.make("FrozenLake-v1"), BDPIConfig(num_critics=1, batch_size=8, buffer_size=64), episodes=1,
              rho=0.5)


def test_advice_too_small_to_normalise_is_refused():
    """Subnormal probabilities pass a sum > 0 in NumPy but are flushed to 0 by XLA's CPU code,
    where Eq. 7 would then divide 0 by 0."""
    with pytest.raises(ValueError, match="below float32's smallest normal number"):
        advice_table([np.full((16, 4), 1e-45, np.float32)], rho=1.0)
    with pytest.raises(ValueError, match="not a probability distribution at row 0: its probabilities sum to 4e-30"):
        advice_table([np.full((16, 4), 1e-30, np.float32)], rho=1.0)


def test_advice_that_is_not_a_distribution_is_refused_naming_its_row():
    """Eq. 7 averages distributions: a row of counts or scores would outweigh the other
    advisors (100 against 1 here), so each row must sum to 1 within float32's drift."""
    with pytest.raises(ValueError, match=r"advisor 1's advice is not a probability distribution at row 0: its "
                                         r"probabilities sum to 100, not 1"):
        advice_table([[[1.0, 0.0]] * 2, [[0.0, 100.0]] * 2], rho=1.0)
    with pytest.raises(ValueError, match="at row 2: its probabilities sum to 1.01"):
        advice_table([[[0.5, 0.5]] * 2 + [[0.5, 0.51]]], rho=1.0)
    drift = np.array([[0.25, 0.25, 0.25, 0.2505]] * 3, np.float32)  # within the tolerance: averaged as given
    np.testing.assert_allclose(advice_table([drift], rho=1.0), drift / drift.sum(axis=1, keepdims=True), rtol=1e-6)
    with pytest.raises(ValueError, match="not a probability distribution"):
        advice_table([lambda obs: np.array([2.0, 2.0])], rho=1.0, num_observations=3)


class Line(gymnasium.Env):
    """Five cells in a row, action 1 steps right, the goal at the end: each test breaks one
    part of Gymnasium's contract through ``reward``, ``obs`` or the methods it replaces."""

    observation_space, action_space, max_episode_steps = gymnasium.spaces.Discrete(5), gymnasium.spaces.Discrete(2), 30

    def __init__(self, reward=None, obs=int):
        self.reward_at, self.obs = reward, obs

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.cell = self.time = 0
        return self.obs(0), {}

    def step(self, action):
        self.time += 1
        self.cell = min(self.cell + 1, 4) if action == 1 else max(self.cell - 1, 0)
        reward = float(self.cell == 4) if self.reward_at is None else self.reward_at(self)
        return self.obs(self.cell), reward, self.cell == 4, self.time >= 30, {}


TINY = BDPIConfig(num_critics=2, critic_iterations=1, batch_size=4, buffer_size=64)


@pytest.mark.parametrize("reward, message", [
    (lambda env: float("nan") if env.time == 3 else 0.0, r"the reward nan, not finite in float32"),
    (lambda env: 1e39, r"the reward 1e\+39, not finite in float32"),
    (lambda env: None, r"the reward None, not one real number"),
    (lambda env: "1", r"the reward '1', not one real number"),
    (lambda env: np.array([1.0]), r"the reward array\(\[1\.\]\), not one real number"),
])
def test_a_reward_that_is_not_a_finite_number_is_refused(reward, message):
    """One NaN reward once made every critic NaN and the actor learn one action everywhere,
    and the agent still saved; a string was read as a number."""
    with pytest.raises(ValueError, match=message):
        learn(Line(reward=reward), config=TINY, episodes=2)
    assert np.isfinite(learn(Line(reward=lambda env: np.float32(-1.0)), config=TINY, episodes=1)[1]["return"]).all()


def test_observations_and_the_old_gym_api_are_named_not_read_wrongly():
    """A Discrete observation of 2.7 was read as 2, "3" as 3; an old-gym environment (reset
    without info, four values a step) and a task family without a member failed deep inside."""
    with pytest.raises(ValueError, match=r"the observation 0\.7, not one whole number of its observation space"):
        learn(Line(obs=lambda s: s + 0.7), config=TINY, episodes=1)
    for obs in (str, lambda s: np.array([s])):
        with pytest.raises(ValueError, match=r"not one whole number of its observation space Discrete\(5, start=0\)"):
            learn(Line(obs=obs), config=TINY, episodes=1)
    learn(Line(obs=lambda s: np.float64(s)), config=TINY, episodes=1)  # a whole number as a float is one

    class OldReset(Line):
        def reset(self, seed=None, options=None):
            return super().reset(seed=seed)[0]

    class OldStep(Line):
        def step(self, action):
            return super().step(action)[:4]

    with pytest.raises(ValueError, match=r"reset returned 0, not Gymnasium's \(observation, info\)"):
        learn(OldReset(), config=TINY, episodes=1)
    with pytest.raises(ValueError, match=r"step returned .* not Gymnasium's \(observation, reward, terminated"):
        learn(OldStep(), config=TINY, episodes=1)

    class Unnumbered(Line):
        task_family = "mine"

    class OutOfRange(Line):
        task_family, task_member = "offices", 5000

    with pytest.raises(ValueError, match=r"names its task family 'mine' but its task_member is None"):
        learn(Unnumbered(), config=TINY, episodes=1, progress=False)
    with pytest.raises(ValueError, match=r"Agent.from_training: the agent of the offices family declares 5 "
                                         r"observations"):  # before it trains, not after
        learn(OutOfRange(), config=TINY, episodes=1)
    with pytest.raises(TypeError, match="progress must be True or False"):
        learn(Line(), config=TINY, episodes=1, progress="no")


def test_a_config_beyond_float32_is_refused_when_built():
    """Finite in Python's float64 but inf or 0 on the device: 1e39 made every critic NaN, an
    epsilon of 1e-46 a division by 0 after the whole run."""
    for name, value in (("tabular_init_offset", 1e39), ("tabular_init_scale", 1e39), ("adam_lr", 1e39),
                        ("correction_eps", 1e-46), ("adam_eps", 1e-50)):
        with pytest.raises(ValueError, match=rf"{name} must .*float32"):
            BDPIConfig(**{name: value})
    BDPIConfig(correction_eps=1e-30, tabular_init_offset=-1e30)  # within its range


def test_smaller_api_mistakes_are_named():
    """A string of names is not one name each; an abstract family class cannot be registered;
    NaN observations give no NaN probabilities; rho without advisors is said to do nothing."""
    from multiadvisor.families import TaskFamily, register_family
    from multiadvisor.learner import evaluate

    with pytest.raises(TypeError, match="names: one name per advisor, a list; got the string 'ab'"):
        advice_table([[[0.5, 0.5]], [[0.5, 0.5]]], rho=1.0, names="ab")
    with pytest.raises(TypeError, match=r"TaskFamily is abstract \(its make_env not written\)"):
        register_family(TaskFamily, "abstract_one")
    agent, _ = learn("CartPole-v1", config=SMALL_NEURAL, episodes=1, progress=False)
    with pytest.raises(ValueError, match="observations must be finite"):
        agent.action_probabilities([np.nan, 0.0, 0.0, 0.0])
    with pytest.warns(UserWarning, match="evaluate: rho=0.5 has no effect without advisors"):
        evaluate(Line(), agent=learn(Line(), config=TINY, episodes=1, progress=False)[0], rho=0.5, episodes=1)
