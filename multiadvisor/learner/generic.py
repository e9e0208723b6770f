"""``learn``: (advised) BDPI on any Gymnasium environment with discrete actions.

The environment steps in Python; the per-step work is two compiled functions built once
per learner: ``act`` (Eq. 4, then a draw from the shaped policy) and ``observe_and_learn``
(store the transition, then one BDPI learning step). Both reuse the fused loop's pieces
(``bdpi.learn_step``, ``buffer_add``, ``train.sample_action``), so the update math exists
once. The buffer and agent state are donated to ``observe_and_learn``, so a step updates
them in place instead of copying the 20 000-transition buffer.

Observations: a ``Discrete`` space gives index inputs (tabular or neural backend); a 1-D
``Box`` gives float vectors (neural backend only).
"""

from __future__ import annotations

import functools
import time
import warnings
from typing import Sequence

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

from . import equations, gym_spaces
from .advice import DEFAULT_RHO, Advisor, advice_source, check_advisor_sequence, warn_of_other_families
from .agent import Agent
from .bdpi import Learner, init_agent, learn_step, make_learner
from .buffer import Transitions, buffer_add, buffer_init
from .config import BDPIConfig, check_flag, check_positive, check_seed
from .episodes import DTYPES, EPISODE_FIELDS, step_counts
from .gym_spaces import action_layout, observation_layout, observation_reader, opened, task_of, warn_without_step_limit
from .train import sample_action

_KEY_BLOCK = 4096  # per-step keys are drawn in blocks: one dispatch per block, not per step


# The per-step functions are cached per learner: a second ``learn`` with the same
# configuration and spaces compiles nothing.
@functools.lru_cache(maxsize=32)
def _act_function(learner: Learner):
    def act(agent, obs, advice, key):
        pi_learned = learner.actor_probabilities(agent, obs[None])[0]
        policy, fell_back = equations.shape_policy_safe(pi_learned, advice)  # Eq. 4
        return sample_action(key, policy), fell_back

    return jax.jit(act)


@functools.lru_cache(maxsize=32)
def _learn_function(learner: Learner, correction: bool):
    def observe_and_learn(agent, buffer, transition, terminated, fell_back, key, can_learn):
        buffer = buffer_add(buffer, transition)
        agent, correction_fallbacks = learn_step(learner, agent, buffer, key, can_learn, correction)
        # the environment's termination (the stored flag may mark a truncation as an end)
        counts = step_counts(transition.obs, transition.next_obs, terminated, fell_back)
        return agent, buffer, jnp.stack([counts.bumps, counts.fallbacks, correction_fallbacks.astype(jnp.int32)])

    return jax.jit(observe_and_learn, donate_argnums=(0, 1))  # buffer and agent updated in place


def _observation_layout(space, config: BDPIConfig) -> tuple[bool, int, int]:
    """``gym_spaces.observation_layout``, with the tabular backend's need of indices."""
    layout = observation_layout(space, "learn")
    if not layout[0] and config.backend == "tabular":
        raise ValueError(
            f"the tabular backend needs a Discrete observation space; this environment's is {space}: "
            "use BDPIConfig(backend='neural')"
        )
    return layout


def learn(
    env: gymnasium.Env | str,
    config: BDPIConfig | None = None,
    episodes: int = 100,
    seed: int = 0,
    advisors: Sequence[Advisor] | None = None,
    rho: float = DEFAULT_RHO,
    correction: bool = True,
    progress: bool = False,
) -> tuple[Agent, dict[str, np.ndarray]]:
    """Train a BDPI agent on ``env`` (an instance, or an id for ``gymnasium.make``), which must
    end its episodes (a time limit: a warning when it names none, ``gym_spaces.step_limit``).

    ``advisors``: ``Agent``s or callables obs -> probabilities, combined by Eq. 7 with
    ``rho`` (default ``DEFAULT_RHO`` = 0.99, below 1 so that advice never forbids an action;
    rho = 1.0 is the paper's plain average); for Discrete observations they are evaluated once into an advice table, for
    vectors at every step. ``correction`` switches the learning correction (Eq. 6).
    Returns the agent and a per-episode log: NumPy arrays ``return``, ``length``,
    ``env_steps`` (of the run, at the episode's end), ``bumps`` (steps where the
    observation did not change and the episode did not terminate), ``fallbacks`` (steps
    acted on the advice alone) and ``correction_fallbacks`` (actor rows where Eq. 6 fell
    back to Gamma(Q)).
    """
    episodes = check_positive(episodes, "episodes")
    if config is not None and not isinstance(config, BDPIConfig):
        raise TypeError(f"config must be a BDPIConfig, got {type(config).__name__}")
    seed = check_seed(seed)
    rho = equations.check_rho(rho)  # a Python float: Eq. 7 per step takes it as a static argument
    correction = check_flag(correction, "correction")
    progress = check_flag(progress, "progress")
    check_advisor_sequence(advisors)
    if advisors is None and rho != DEFAULT_RHO:  # Eq. 7's rho acts on advisors only (as `train` warns)
        warnings.warn(f"learn: rho={rho} has no effect without advisors (plain BDPI)", stacklevel=2)
    with opened(env) as env:
        return _learn(env, config or BDPIConfig(), episodes, seed, advisors, rho, correction, progress)


def _learn(env, config, episodes, seed, advisors, rho, correction, progress):
    from tqdm.auto import tqdm

    warn_without_step_limit(env, "learn")

    num_actions, action_start = action_layout(env.action_space, "learn")
    index_inputs, num_observations, obs_start = _observation_layout(env.observation_space, config)
    to_obs = observation_reader(index_inputs, num_observations, obs_start)

    learner = make_learner(config, num_observations, num_actions, index_inputs)
    act, observe_and_learn = _act_function(learner), _learn_function(learner, bool(correction))
    key_init, key_loop = jax.random.split(jax.random.PRNGKey(seed))
    agent = init_agent(learner, key_init)
    doors, family, member = task_of(env)  # the task the agent will be one of, checked before it trains
    Agent.from_training(learner, agent, doors=doors, seed=seed, episodes=episodes, family=family, member=member)
    if index_inputs:
        buffer = buffer_init(config.buffer_size, num_actions)
    else:
        buffer = buffer_init(config.buffer_size, num_actions, (num_observations,), np.float32)

    # Advice: one table for index observations, per-step Eq. 7 for vectors, uniform without.
    uniform = np.full(num_actions, 1.0 / num_actions, np.float32)
    advice_at = (lambda obs: uniform) if advisors is None else advice_source(  # noqa: E731
        advisors, rho, index_inputs, num_observations, num_actions)
    warn_of_other_families(advisors, family, "learn")  # after advice_source's check of their shapes

    log = {name: np.zeros(episodes, DTYPES[name]) for name in EPISODE_FIELDS}
    stored, env_steps, step_in_block, keys = 0, 0, _KEY_BLOCK, None
    bar = tqdm(total=episodes, disable=not progress, unit="episode", desc="learn")
    started = time.perf_counter()
    try:
        for episode in range(episodes):
            raw = gym_spaces.reset(env, seed if episode == 0 else None)
            obs = to_obs(raw)
            ep_return, length, counts = 0.0, 0, []
            done = False
            while not done:
                if step_in_block == _KEY_BLOCK:
                    key_loop, block = jax.random.split(key_loop)
                    keys, step_in_block = np.asarray(jax.random.split(block, (_KEY_BLOCK, 2))), 0
                step_keys = keys[step_in_block]
                step_in_block += 1

                advice = advice_at(obs)
                action, fell_back = jax.device_get(act(agent, obs, advice, step_keys[0]))
                raw, reward, terminated, truncated = gym_spaces.step(env, int(action) + action_start)
                next_obs = to_obs(raw)
                # V(s') = 0 after termination; after truncation too where the config says so
                ends = terminated or (truncated and config.truncation == "terminal")
                transition = Transitions(obs, np.int32(action), np.float32(reward), next_obs, np.bool_(ends), advice)
                stored = min(stored + 1, config.buffer_size)
                agent, buffer, step = observe_and_learn(
                    agent, buffer, transition, np.bool_(terminated), fell_back, step_keys[1],
                    np.bool_(stored >= config.batch_size)
                )
                counts.append(step)  # bumps, fallbacks, correction fallbacks: summed at the episode's end
                ep_return += float(reward)
                length += 1
                obs, done = next_obs, bool(terminated or truncated)
            env_steps += length
            bumps, fallbacks, corrections = np.sum(jax.device_get(counts), axis=0)
            row = dict(zip(EPISODE_FIELDS, (ep_return, length, env_steps, bumps, fallbacks, corrections)))
            for name, value in row.items():
                log[name][episode] = value
            bar.update(1)
            bar.set_postfix({"return": f"{ep_return:.1f}", "steps/s": f"{env_steps / (time.perf_counter() - started):.0f}"})
    finally:
        bar.close()

    return Agent.from_training(learner, agent, doors=doors, seed=seed, episodes=episodes, family=family,
                               member=member), log
