"""The paper's equations, each one small pure function (last axis = actions).

Every function broadcasts over leading axes and takes and returns JAX arrays. The
``*_safe`` variants add the documented fallbacks for exact zeros (docs/design.md
section 7) and report where they fired, so the training loop can count them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .config import check_rho  # light: also used where JAX is not imported


def _validate_rho(rho) -> None:
    if not isinstance(rho, jax.core.Tracer):  # traced inside jit: checked where it was a number
        check_rho(rho)


def check_finite_probabilities(values, what: str) -> None:
    """ValueError naming ``what`` unless every entry of ``values`` is finite and non-negative."""
    values = np.asarray(values)
    if not np.all(np.isfinite(values)) or np.any(values < 0.0):
        raise ValueError(f"{what} must hold finite, non-negative probabilities")


#: how far a row of probabilities may sum from 1: float32 actors stay within about 1e-6 of it
PROBABILITY_SUM_TOLERANCE = 1e-3


def check_sums_to_one(totals: np.ndarray, what: str) -> None:
    """ValueError naming ``what`` unless every row total is 1 within ``PROBABILITY_SUM_TOLERANCE``."""
    off = np.abs(np.asarray(totals, np.float64) - 1.0) > PROBABILITY_SUM_TOLERANCE
    if np.any(off):
        row = np.unravel_index(int(np.argmax(off)), off.shape)
        raise ValueError(f"{what} is not a probability distribution at row {row[0] if len(row) == 1 else row}: "
                         f"its probabilities sum to {float(np.asarray(totals)[row]):.6g}, not 1 (Eq. 7 averages "
                         "distributions; normalise each row first)")


def shape_policy(pi_learned: jax.Array, advice: jax.Array) -> jax.Array:
    """Eq. 4: pi(a|s) = pi_L(a|s) pi_E(a|s) / sum_a' pi_L(a'|s) pi_E(a'|s).

    Where the product vanishes for every action (a deterministic actor and advice that
    forbids its only action), the advice alone is used; see ``shape_policy_safe``.
    """
    return shape_policy_safe(pi_learned, advice)[0]


def shape_policy_safe(pi_learned: jax.Array, advice: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Eq. 4 with its fallback; returns (policy, fell_back).

    Fallback when sum_a pi_L pi_E == 0: act on the advice alone (normalised), and on the
    uniform distribution if the advice is all zeros too. ``fell_back`` is a boolean per state.
    """
    product = pi_learned * advice
    total = jnp.sum(product, axis=-1, keepdims=True)
    fell_back = total[..., 0] <= 0.0
    advice_total = jnp.sum(advice, axis=-1, keepdims=True)
    uniform = jnp.full_like(advice, 1.0 / advice.shape[-1])
    advice_alone = jnp.where(advice_total > 0.0, advice / jnp.where(advice_total > 0.0, advice_total, 1.0), uniform)
    policy = jnp.where(total > 0.0, product / jnp.where(total > 0.0, total, 1.0), advice_alone)
    return policy, fell_back


def combine_advisors(advisor_policies: jax.Array, rho: float = 1.0) -> jax.Array:
    """Eq. 7: pi_E(s) = (1/N) sum_i (pi_i(s) + 1 - rho), normalised to sum to 1.

    ``advisor_policies`` has shape (N, ..., A): axis 0 indexes the advisors. rho = 1 is the
    plain average; rho < 1 raises the entropy of the advice. Raises ValueError for N = 0 or
    rho outside [0, 1] (NaN included), TypeError for a rho that is a bool or a string.
    """
    advisor_policies = jnp.asarray(advisor_policies)
    if advisor_policies.ndim >= 1 and advisor_policies.shape[0] == 0:
        raise ValueError("combine_advisors needs at least one advisor (N = 0 given)")
    if advisor_policies.ndim < 2:
        raise ValueError(f"combine_advisors takes advisor_policies of shape (N, ..., A), axis 0 the advisors; got "
                         f"shape {advisor_policies.shape} (one advisor's policy: add the advisors' axis, x[None])")
    _validate_rho(rho)
    if not isinstance(advisor_policies, jax.core.Tracer):  # values given, not traced: checked here
        values = np.asarray(advisor_policies)
        check_finite_probabilities(values, "advisor_policies")
        if not isinstance(rho, jax.core.Tracer) and rho == 1.0 and np.any(np.sum(values, axis=(0, -1)) <= 0.0):
            raise ValueError("advisor_policies: every advisor gives probability 0 to every action somewhere; "
                             "at rho = 1 their average there is 0 / 0")
    mixed = jnp.mean(advisor_policies + (1.0 - rho), axis=0)
    return mixed / jnp.sum(mixed, axis=-1, keepdims=True)


def corrected_actor_target(
    pi_learned: jax.Array, greedy: jax.Array, advice: jax.Array, eps: float = 1e-6
) -> jax.Array:
    """Eq. 6: Gamma(Q(s)) * (pi_L(s) . pi_E(s)) / (pi_E(s) + eps), element-wise."""
    agreement = jnp.sum(pi_learned * advice, axis=-1, keepdims=True)
    return greedy * agreement / (advice + eps)


def corrected_actor_target_safe(
    pi_learned: jax.Array, greedy: jax.Array, advice: jax.Array, eps: float = 1e-6
) -> tuple[jax.Array, jax.Array]:
    """Eq. 6 with its fallback; returns (target, fell_back).

    Where pi_L . pi_E == 0 the corrected target is all zeros, which would freeze the actor
    on a policy the advice forbids: the plain greedy target Gamma(Q(s)) is used instead.
    """
    agreement = jnp.sum(pi_learned * advice, axis=-1, keepdims=True)
    fell_back = agreement[..., 0] <= 0.0
    corrected = greedy * agreement / (advice + eps)
    return jnp.where(agreement > 0.0, corrected, greedy), fell_back


_UNROLLED_ARGMAX_MAX_ACTIONS = 16


def argmax_actions(values: jax.Array) -> jax.Array:
    """argmax over the last axis, the first maximum winning (as ``jnp.argmax``).

    For the few actions of a grid world this is a chain of element-wise comparisons: XLA's
    CPU argmax is a variadic reduction that costs more than the rest of a tabular update.
    """
    num_actions = values.shape[-1]
    if num_actions > _UNROLLED_ARGMAX_MAX_ACTIONS:
        return jnp.argmax(values, axis=-1).astype(jnp.int32)
    best_value = values[..., 0]
    best = jnp.zeros(values.shape[:-1], jnp.int32)
    for a in range(1, num_actions):
        better = values[..., a] > best_value
        best = jnp.where(better, a, best)
        best_value = jnp.where(better, values[..., a], best_value)
    return best


def pick_actions(values: jax.Array, action: jax.Array) -> jax.Array:
    """values[..., action] for an integer ``action`` per row (a select, not a gather)."""
    taken = action[..., None] == jnp.arange(values.shape[-1])
    return jnp.sum(jnp.where(taken, values, 0.0), axis=-1)


def greedy_policy(q_values: jax.Array) -> jax.Array:
    """Gamma(Q): one-hot of argmax_a Q(s, a).

    Ties go to the lowest action; the tabular backend starts from tiny random Q-values so
    exact ties do not occur in practice (docs/design.md section 5).
    """
    best = argmax_actions(q_values)
    return (best[..., None] == jnp.arange(q_values.shape[-1])).astype(q_values.dtype)


def clipped_dqn_value(q_a_next: jax.Array, q_b_next: jax.Array, terminated: jax.Array) -> jax.Array:
    """V(s') of Eq. 1: min over l in {A, B} of Q^l(s', argmax_a' Q^A(s', a')); 0 where terminated."""
    best = argmax_actions(q_a_next)
    return clipped_value(pick_actions(q_a_next, best), pick_actions(q_b_next, best), terminated)


def clipped_value(q_a_best: jax.Array, q_b_best: jax.Array, terminated: jax.Array) -> jax.Array:
    """V(s') of Eq. 1 from Q^A(s', a*) and Q^B(s', a*), a* = argmax_a' Q^A(s', a'): their
    minimum, 0 where terminated."""
    return jnp.where(terminated, 0.0, jnp.minimum(q_a_best, q_b_best))


def critic_target(
    q_a_sa: jax.Array, reward: jax.Array, next_value: jax.Array, alpha: float, gamma: float
) -> jax.Array:
    """Eq. 1: Q^A(s, a) + alpha (r + gamma V(s') - Q^A(s, a)) for the taken action."""
    return q_a_sa + alpha * (reward + gamma * next_value - q_a_sa)


def critic_target_rows(
    q_a_s: jax.Array,
    action: jax.Array,
    reward: jax.Array,
    q_a_next: jax.Array,
    q_b_next: jax.Array,
    terminated: jax.Array,
    alpha: float,
    gamma: float,
) -> jax.Array:
    """Full regression targets for Q^A(s, .): Eq. 1 for the taken action, the current
    values for the other actions (docs/design.md section 3)."""
    next_value = clipped_dqn_value(q_a_next, q_b_next, terminated)
    target = critic_target(pick_actions(q_a_s, action), reward, next_value, alpha, gamma)
    taken = action[..., None] == jnp.arange(q_a_s.shape[-1])
    return jnp.where(taken, target[..., None], q_a_s)


def actor_target(pi_learned: jax.Array, greedy_target: jax.Array, lam: float) -> jax.Array:
    """Eq. 2: (1 - lambda) pi(s) + lambda Gamma(Q^{A,i}(s, .)) (Gamma possibly corrected by Eq. 6)."""
    return (1.0 - lam) * pi_learned + lam * greedy_target
