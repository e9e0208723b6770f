"""Bootstrapped Dual Policy Iteration with advice: the agent state and one learning step.

Critics (paper 3.2, Eq. 1): each of the N_c critics gets its own batch, then for N_t
iterations swaps Q^A and Q^B and fits Q^A to the Clipped-DQN targets. Actor (Eq. 2, with
the learning correction of Eq. 6 when enabled): after the critics, one update per critic in
turn, on that critic's batch, toward its greedy policy. Critics are unchanged by advice.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from multiadvisor._xla import unroll_threefry_on_cpu

from . import equations
from .backends import make_approximators
from .buffer import ReplayBuffer, Transitions, buffer_sample
from .config import BDPIConfig

unroll_threefry_on_cpu()  # same random bits, faster on the CPU (before any learner code compiles)


class CriticState(NamedTuple):
    """N_c critics, each a pair (Q^A, Q^B) with its optimiser states; leading axis = critic."""

    q_a: object
    q_b: object
    opt_a: object
    opt_b: object


class AgentState(NamedTuple):
    critics: CriticState
    actor: object
    actor_opt: object


class Learner(NamedTuple):
    """The static part of an agent: its configuration and approximators."""

    config: BDPIConfig
    critic: object
    actor: object
    num_observations: int
    num_actions: int

    def actor_probabilities(self, agent: AgentState, obs: jax.Array) -> jax.Array:
        """pi_L(.|obs) for a batch of observations."""
        return self.actor.apply(agent.actor, obs)


def make_learner(config: BDPIConfig, num_observations: int, num_actions: int, index_inputs: bool = True) -> Learner:
    critic, actor = make_approximators(config, num_observations, num_actions, index_inputs)
    return Learner(config, critic, actor, num_observations, num_actions)


def init_agent(learner: Learner, key: jax.Array) -> AgentState:
    n = learner.config.num_critics
    k_a, k_b, k_actor = jax.random.split(key, 3)
    q_a, opt_a = jax.vmap(learner.critic.init)(jax.random.split(k_a, n))
    q_b, opt_b = jax.vmap(learner.critic.init)(jax.random.split(k_b, n))
    actor, actor_opt = learner.actor.init(k_actor)
    return AgentState(CriticState(q_a, q_b, opt_a, opt_b), actor, actor_opt)


def prepare_batches(learner: Learner, batches: Transitions):
    """Networks: each batch's ``prepare`` (its distinct observations), computed once for
    both the critic's and the actor's fits on it (the same function of the batch; leading
    axis = critic). Tables: None (their critics and actor prepare their own)."""
    if hasattr(learner.critic, "stacked"):
        return None
    return jax.vmap(learner.critic.prepare)(batches.obs, batches.action)


def update_critics(learner: Learner, critics: CriticState, batches: Transitions, active, prepared) -> CriticState:
    """N_t Clipped-DQN iterations (Eq. 1) for every critic on its own batch.

    Tables (a critic with ``stacked``): all critics as one stacked table, and only the
    entries Eq. 1 needs are read and written (``_update_stacked_tables``). Networks: vmapped
    over the critics, each fitting full target rows (the current values for the actions not
    taken, docs/design.md section 3); ``prepared``: ``prepare_batches``'."""
    cfg, critic = learner.config, learner.critic
    if hasattr(critic, "stacked"):
        return _update_stacked_tables(cfg, critic.stacked(cfg.num_critics), critics, batches, active)

    def one_critic(q_a, q_b, opt_a, opt_b, batch, prepared):
        b_next = None
        for _ in range(cfg.critic_iterations):  # unrolled at trace time: the swap is free
            q_a, q_b, opt_a, opt_b = q_b, q_a, opt_b, opt_a
            # This Q^A is the previous iteration's Q^B, which that iteration did not fit:
            # its values at s' are the ones computed there (same numbers, one lookup less).
            a_next = critic.apply(q_a, batch.next_obs) if b_next is None else b_next
            b_next = critic.apply(q_b, batch.next_obs)
            q_a_s = critic.apply(q_a, batch.obs)
            targets = equations.critic_target_rows(
                q_a_s, batch.action, batch.reward, a_next, b_next, batch.terminated, cfg.critic_lr, cfg.discount
            )
            q_a, opt_a = critic.fit(q_a, opt_a, batch.obs, batch.action, targets, active, prepared)
        return CriticState(q_a, q_b, opt_a, opt_b)

    return jax.vmap(one_critic)(critics.q_a, critics.q_b, critics.opt_a, critics.opt_b, batches, prepared)


def _update_stacked_tables(cfg: BDPIConfig, critic, critics: CriticState, batch: Transitions, active) -> CriticState:
    """``update_critics`` for the N_c tables as one (``StackedTabularCritic``), entry by entry:
    Q^A(s, a), and in the last iteration Q^B(s', argmax Q^A(s', .)), not whole rows."""
    q_a, q_b, opt_a, opt_b = critics
    prepared = critic.prepare(batch.obs, batch.action)
    b_next = None
    for iteration in range(cfg.critic_iterations):  # unrolled at trace time: the swap is free
        q_a, q_b, opt_a, opt_b = q_b, q_a, opt_b, opt_a
        # Q^A(s', .) as in update_critics: the previous iteration's Q^B(s', .) when it has one
        a_next = critic.apply(q_a, batch.next_obs) if b_next is None else b_next
        best = equations.argmax_actions(a_next)
        if iteration == cfg.critic_iterations - 1:  # no next iteration needs Q^B(s', .)
            b_best = critic.entries(q_b, batch.next_obs, best)
        else:
            b_next = critic.apply(q_b, batch.next_obs)
            b_best = equations.pick_actions(b_next, best)
        next_value = equations.clipped_value(equations.pick_actions(a_next, best), b_best, batch.terminated)
        q_sa = critic.entries(q_a, batch.obs, batch.action)
        target = equations.critic_target(q_sa, batch.reward, next_value, cfg.critic_lr, cfg.discount)
        q_a, opt_a = critic.fit_entries(q_a, opt_a, target, q_sa, active, prepared)
    return CriticState(q_a, q_b, opt_a, opt_b)


def update_actor(
    learner: Learner, agent: AgentState, batches: Transitions, active, correction: bool, prepared
) -> tuple[AgentState, jax.Array]:
    """Eq. 2 once per critic in turn, on that critic's batch; Eq. 6 when ``correction``.
    ``prepared``: ``prepare_batches``' (networks; tables prepare their own here).

    Returns the new agent and how many batch rows fell back to the plain greedy target
    because pi_L . pi_E was 0 (see ``equations.corrected_actor_target_safe``).
    """
    cfg, critic, actor = learner.config, learner.critic, learner.actor
    if hasattr(critic, "stacked"):
        # Tables: the actor's fits change neither the critics nor the batches, so every
        # critic's greedy policy and duplicate weights are computed at once, outside the
        # sequential updates (fewer, larger operations; the same numbers).
        greedy_all = equations.greedy_policy(critic.stacked(cfg.num_critics).apply(agent.critics.q_a, batches.obs))
        prepared_all = actor.prepare_stacked(batches.obs)
    else:
        greedy_all, prepared_all = None, prepared

    def one_update(carry, per_critic):
        params, opt = carry
        q_a, greedy, prepared, batch = per_critic
        if greedy is None:
            greedy = equations.greedy_policy(critic.apply(q_a, batch.obs))
        pi = actor.apply(params, batch.obs)
        if correction:
            greedy, fell_back = equations.corrected_actor_target_safe(pi, greedy, batch.advice, cfg.correction_eps)
            fallbacks = jnp.sum(fell_back, dtype=jnp.int32)
        else:
            fallbacks = jnp.int32(0)
        targets = equations.actor_target(pi, greedy, cfg.actor_lr)
        params, opt = actor.fit(params, opt, batch.obs, batch.action, targets, active, prepared)
        return (params, opt), fallbacks

    # Unrolled for tables (1.06-1.28x in the fused loop, same numbers); a network's fit is
    # large enough that unrolling would only multiply its compile time.
    unroll = cfg.backend == "tabular"
    per_critic = (agent.critics.q_a, greedy_all, prepared_all, batches)
    (params, opt), fallbacks = jax.lax.scan(one_update, (agent.actor, agent.actor_opt), per_critic, unroll=unroll)
    return agent._replace(actor=params, actor_opt=opt), jnp.where(active, jnp.sum(fallbacks), 0)


def learn_step(
    learner: Learner, agent: AgentState, buffer: ReplayBuffer, key: jax.Array, active, correction: bool
) -> tuple[AgentState, jax.Array]:
    """One BDPI training epoch: fresh batches, critics, then actor. No-op when not ``active``."""
    cfg = learner.config
    batches = buffer_sample(buffer, key, (cfg.num_critics, cfg.batch_size))
    prepared = prepare_batches(learner, batches)
    critics = update_critics(learner, agent.critics, batches, active, prepared)
    return update_actor(learner, agent._replace(critics=critics), batches, active, correction, prepared)
