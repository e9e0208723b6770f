"""Executing a policy without learning: an agent's actor, advice or both (Eq. 4).

What runs is the policy an advised agent executes, Eq. 4 of its actor pi_L and the advice
pi_E, with nothing learned on the way:

- an agent alone: Eq. 4 of its actor and uniform advice (as an agent without advice acts);
- advice alone: Eq. 4 of a uniform actor and the advice (as an advised tabular agent acts
  before it has learned anything: the advice executed zero-shot);
- both: Eq. 4 of the two; neither: the uniform random policy.

``greedy`` takes, in every state, the most probable action of that policy (ties drawn
uniformly). Actions are drawn as training draws them (``train.invert_cumulative``: an
action of probability 0 is never taken) from one uniform number a step: episode e's steps
read blocks of ``DRAW_BLOCK`` numbers, block b drawn with ``fold_in(fold_in(key, e), b)``
(``draw_block``).

``rollout`` runs a policy table on a ``JaxEnv`` (jittable, vmappable over tables, task
parameters and keys) for the env's ``max_episode_steps``; ``evaluate`` runs any Gymnasium
environment with Discrete actions until it ends its episodes, and ``run_table`` a policy table
on one with Discrete observations. On a Five Rooms member with its 500-step limit ``rollout``
with ``PRNGKey(seed)`` and the other two with ``seed`` give the same episodes.
"""

from __future__ import annotations

import warnings
from typing import Any, Callable, Sequence

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

from . import equations, gym_spaces
from .advice import DEFAULT_RHO, Advisor, advice_source, check_advice, check_advisor_sequence, warn_of_other_families
from .agent import Agent
from .config import check_flag, check_positive, check_seed
from .episodes import step_counts
from .gym_spaces import action_layout, observation_layout, observation_reader, opened, task_of, warn_without_step_limit
from .train import invert_cumulative, uniform_advice

#: uniform numbers per draw block (one block covers a 500-step Five Rooms episode)
DRAW_BLOCK = 512

#: the per-episode fields ``rollout`` and ``evaluate`` return; ``terminated``: the environment
#: ended the episode (in Five Rooms: the goal), not its step limit
FIELDS = ("return", "length", "bumps", "terminated")


def executed_policy(pi_learned: jax.Array | None, advice: jax.Array | None, greedy: bool = False) -> jax.Array:
    """The rows (..., A) an advised agent executes: Eq. 4 of ``pi_learned`` and ``advice``,
    either of them uniform when None; ``greedy``: the most probable actions only, equally."""
    if pi_learned is None and advice is None:
        raise ValueError("executed_policy needs an actor, advice or both (None and None given)")
    like = pi_learned if advice is None else advice
    uniform = jnp.full(jnp.shape(like), 1.0 / jnp.shape(like)[-1], jnp.float32)
    policy = equations.shape_policy_safe(uniform if pi_learned is None else jnp.asarray(pi_learned, jnp.float32),
                                         uniform if advice is None else jnp.asarray(advice, jnp.float32))[0]
    if greedy:
        best = (policy == jnp.max(policy, axis=-1, keepdims=True)).astype(jnp.float32)
        policy = best / jnp.sum(best, axis=-1, keepdims=True)
    return policy


def draw_block(key: jax.Array, episode, block) -> jax.Array:
    """The ``DRAW_BLOCK`` uniform numbers of block ``block`` of episode ``episode``."""
    return jax.random.uniform(jax.random.fold_in(jax.random.fold_in(key, episode), block), (DRAW_BLOCK,))


def episode_draws(key: jax.Array, episode, steps: int) -> jax.Array:
    """The uniform numbers of episode ``episode``'s first ``steps`` steps (the module's stream)."""
    return jnp.concatenate([draw_block(key, episode, b) for b in range(-(-steps // DRAW_BLOCK))])[:steps]


def rollout(env, policy: jax.Array, env_params: Any, key: jax.Array, episodes: int) -> dict[str, jax.Array]:
    """``episodes`` episodes of the (num_observations, A) ``policy`` table on a ``JaxEnv``.

    Returns ``FIELDS`` as arrays of length ``episodes``: the undiscounted return, the length,
    the bumps (``episodes.step_counts``: moves that left the observation unchanged without
    terminating) and whether the environment ended the episode rather than its step limit
    (``env.max_episode_steps``). Traceable.
    """
    steps = int(env.max_episode_steps)
    draw_key, env_key = jax.random.split(key)

    def episode(_, e):
        u = episode_draws(draw_key, e, steps)
        k_episode = jax.random.fold_in(env_key, e)
        obs, state = env.reset(jax.random.fold_in(k_episode, steps), env_params)

        def step(carry, t):
            obs, state, done, total, length, bumps, ended = carry
            action = invert_cumulative(u[t][None], policy[obs])
            next_obs, next_state, reward, terminated, truncated = env.step(
                jax.random.fold_in(k_episode, t), state, action, env_params)
            live = ~done
            total = total + jnp.where(live, reward, 0.0)
            length = length + live.astype(jnp.int32)
            bumps = bumps + jnp.where(live, step_counts(obs, next_obs, terminated, False).bumps, 0)
            ended = ended | (live & terminated)
            state = jax.tree_util.tree_map(lambda new, old: jnp.where(live, new, old), next_state, state)
            obs = jnp.where(live, next_obs, obs)
            return (obs, state, done | terminated | truncated, total, length, bumps, ended), None

        start = (obs, state, jnp.bool_(False), jnp.float32(0.0), jnp.int32(0), jnp.int32(0), jnp.bool_(False))
        (_, _, _, total, length, bumps, ended), _ = jax.lax.scan(step, start, jnp.arange(steps))
        return None, (total, length, bumps, ended)

    _, columns = jax.lax.scan(episode, None, jnp.arange(episodes))
    return dict(zip(FIELDS, columns))


@jax.jit
def _draw(u, row):
    return invert_cumulative(u[None], row)


_executed = jax.jit(executed_policy, static_argnames="greedy")


def evaluate(
    env: gymnasium.Env | str,
    agent: Agent | None = None,
    advisors: Sequence[Advisor] | None = None,
    rho: float = DEFAULT_RHO,
    episodes: int = 10,
    seed: int = 0,
    greedy: bool = False,
) -> dict[str, np.ndarray]:
    """Run ``agent`` (its actor), ``advisors`` (Eq. 7 with ``rho``) or both (Eq. 4) on
    ``env`` for ``episodes`` episodes, learning nothing. Neither: the uniform random policy.

    ``env``: an instance or a Gymnasium id; it must end its episodes (a time limit: a warning
    when it names none, ``gym_spaces.step_limit``).
    ``advisors`` as for ``learn``. Index observations (Discrete) evaluate the actor and the
    advice once on every state, vectors (1-D Box) at every step. Returns ``FIELDS`` as NumPy
    arrays, one entry per episode.
    """
    episodes = check_positive(episodes, "episodes")
    if agent is not None and not isinstance(agent, Agent):
        raise TypeError(f"agent must be an Agent (multiadvisor.load_agent) or None, got {type(agent).__name__}")
    greedy, seed, rho = check_flag(greedy, "greedy"), check_seed(seed), equations.check_rho(rho)
    check_advisor_sequence(advisors)
    if advisors is None and rho != DEFAULT_RHO:  # as learn warns: Eq. 7's rho acts on advisors only
        warnings.warn(f"evaluate: rho={rho} has no effect without advisors", stacklevel=2)
    with opened(env) as env:
        return _evaluate(env, agent, advisors, rho, episodes, seed, greedy)


def _evaluate(env, agent, advisors, rho, episodes, seed, greedy):
    num_actions, _ = action_layout(env.action_space, "evaluate")
    index_inputs, num_observations, _ = observation_layout(env.observation_space, "evaluate")
    if agent is not None and (agent.index_inputs, agent.num_observations, agent.num_actions) != (
            index_inputs, num_observations, num_actions):
        raise ValueError(
            f"the agent takes {'indices' if agent.index_inputs else 'vectors'} of {agent.num_observations} and "
            f"{agent.num_actions} actions; this environment gives {'indices' if index_inputs else 'vectors'} "
            f"of {num_observations} and {num_actions} actions")
    advice_at = None if advisors is None else advice_source(advisors, rho, index_inputs, num_observations, num_actions)
    warn_of_other_families(advisors, task_of(env)[1], "evaluate", agent=agent)  # after the shapes' checks
    if index_inputs:  # one table of executed rows
        actor = None if agent is None else check_advice(agent.advice_table(), "the agent's actor",
                                                         (num_observations, num_actions))
        advice = None if advice_at is None else advice_at.table
        if actor is None and advice is None:
            table = np.asarray(uniform_advice(num_observations, num_actions))
        else:
            table = np.asarray(_executed(actor, advice, greedy=greedy))
        return run_table(env, table, episodes, seed)
    uniform = np.asarray(uniform_advice(1, num_actions))[0]

    def row_at(obs):
        pi = None if agent is None else check_advice(agent.action_probabilities(obs)[None], "the agent's actor",
                                                      (1, num_actions))[0]
        advice = None if advice_at is None else advice_at(obs)
        return uniform if pi is None and advice is None else np.asarray(_executed(pi, advice, greedy=greedy))

    return _run(env, row_at, episodes, seed)


def run_table(env: gymnasium.Env, policy: np.ndarray, episodes: int, seed: int) -> dict[str, np.ndarray]:
    """``episodes`` episodes of the (num_observations, A) ``policy`` table on a Gymnasium
    environment with Discrete observations: ``rollout`` for an environment without a JAX core."""
    episodes, seed = check_positive(episodes, "episodes"), check_seed(seed)
    return _run(env, lambda obs: policy[obs], episodes, seed)


def _run(env, row_at: Callable, episodes: int, seed: int) -> dict[str, np.ndarray]:
    """The Gymnasium loop: ``row_at(obs)`` gives the executed row of an observation."""
    warn_without_step_limit(env, "evaluate")
    _, action_start = action_layout(env.action_space, "evaluate")
    to_obs = observation_reader(*observation_layout(env.observation_space, "evaluate"))
    draw_key = jax.random.split(jax.random.PRNGKey(seed))[0]  # rollout's stream for the same key
    log = {name: np.zeros(episodes, np.float32 if name == "return" else bool if name == "terminated" else np.int32)
           for name in FIELDS}
    for episode in range(episodes):
        raw = gym_spaces.reset(env, seed if episode == 0 else None)
        obs, done, t, block = to_obs(raw), False, 0, (None, None)
        while not done:
            if block[0] != t // DRAW_BLOCK:
                block = (t // DRAW_BLOCK, np.asarray(draw_block(draw_key, episode, t // DRAW_BLOCK)))
            action = int(_draw(block[1][t % DRAW_BLOCK], row_at(obs)))
            raw, reward, terminated, truncated = gym_spaces.step(env, action + action_start)
            next_obs = to_obs(raw)
            log["return"][episode] += np.float32(reward)
            log["length"][episode] += 1
            log["bumps"][episode] += int(step_counts(obs, next_obs, terminated, False, np).bumps)
            log["terminated"][episode] |= bool(terminated)
            obs, done, t = next_obs, bool(terminated or truncated), t + 1
    return log
