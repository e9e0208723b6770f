"""Each equation against a hand computation on small arrays (docs/design.md sections 3, 6 and 7)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from multiadvisor.learner import equations as eq


def test_shape_policy_eq4_by_hand():
    pi = jnp.array([0.1, 0.2, 0.3, 0.4])
    advice = jnp.array([0.4, 0.3, 0.2, 0.1])
    # products 0.04 0.06 0.06 0.04, sum 0.2
    np.testing.assert_allclose(eq.shape_policy(pi, advice), [0.2, 0.3, 0.3, 0.2], rtol=1e-6)


def test_shape_policy_uniform_advice_is_identity():
    pi = jnp.array([[0.7, 0.1, 0.1, 0.1], [0.0, 0.0, 1.0, 0.0]])
    np.testing.assert_allclose(eq.shape_policy(pi, jnp.full((2, 4), 0.25)), pi, rtol=1e-6)


def test_shape_policy_fallback_when_product_vanishes():
    pi = jnp.array([1.0, 0.0, 0.0, 0.0])
    advice = jnp.array([0.0, 0.5, 0.5, 0.0])
    policy, fell_back = eq.shape_policy_safe(pi, advice)
    np.testing.assert_allclose(policy, [0.0, 0.5, 0.5, 0.0])
    assert bool(fell_back)
    # advice all zeros too: uniform
    policy, fell_back = eq.shape_policy_safe(pi, jnp.zeros(4))
    np.testing.assert_allclose(policy, [0.25] * 4)
    assert bool(fell_back)
    _, fell_back = eq.shape_policy_safe(jnp.full(4, 0.25), jnp.full(4, 0.25))
    assert not bool(fell_back)


def test_combine_advisors_eq7_by_hand():
    advisors = jnp.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    np.testing.assert_allclose(eq.combine_advisors(advisors, 1.0), [0.5, 0.5, 0.0, 0.0])
    # rho = 0.8: (1/2) sum (pi_i + 0.2) = [0.7, 0.7, 0.2, 0.2], normalised by 1.8
    np.testing.assert_allclose(
        eq.combine_advisors(advisors, 0.8), np.array([0.7, 0.7, 0.2, 0.2]) / 1.8, rtol=1e-6
    )
    # rho = 0: every advisor becomes pi_i + 1, much closer to uniform
    combined = eq.combine_advisors(advisors, 0.0)
    np.testing.assert_allclose(combined, np.array([1.5, 1.5, 1.0, 1.0]) / 5.0, rtol=1e-6)


def test_combine_advisors_broadcasts_over_states():
    advisors = jnp.stack([jnp.eye(4), jnp.eye(4)[::-1]])  # (N=2, S=4, A=4)
    combined = eq.combine_advisors(advisors, 1.0)
    assert combined.shape == (4, 4)
    np.testing.assert_allclose(combined.sum(-1), 1.0, rtol=1e-6)
    np.testing.assert_allclose(combined[0], [0.5, 0.0, 0.0, 0.5])


@pytest.mark.parametrize("rho", [-0.1, 1.01, 2.0, float("nan"), 10**400])
def test_combine_advisors_rejects_rho_outside_unit_interval(rho):
    with pytest.raises(ValueError, match="rho"):
        eq.combine_advisors(jnp.full((2, 4), 0.25), rho)


@pytest.mark.parametrize("rho", [True, "0.8", np.bool_(True), None, jnp.array([0.5, 0.5]), np.array("0.5"),
                                 np.complex64(0.5), 0.5j, jnp.array(True),
                                 np.timedelta64(1, "s"), np.datetime64("2026-01-01")])
def test_combine_advisors_rejects_rho_that_is_not_a_number(rho):
    with pytest.raises(TypeError, match="rho must be a number"):
        eq.combine_advisors(jnp.full((2, 4), 0.25), rho)


@pytest.mark.parametrize("rho", [0.8, np.float32(0.8), jnp.float32(0.8), 1])
def test_combine_advisors_takes_python_numpy_and_jax_numbers(rho):
    np.testing.assert_allclose(eq.combine_advisors(jnp.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]]), rho),
                               np.array([1 + 2 * (1 - rho), 1 + 2 * (1 - rho), 2 * (1 - rho), 2 * (1 - rho)])
                               / (2 + 8 * (1 - rho)), rtol=1e-6)


@pytest.mark.parametrize("rho", [0.25, np.float32(0.25), jnp.float32(0.25), jnp.array(0.25), 0, 1,
                                 jnp.bfloat16(0.25), jnp.array(0.25, jnp.bfloat16), np.uint8(1)])
def test_check_rho_gives_one_python_float(rho):
    value = eq.check_rho(rho)
    assert type(value) is float and value == float(rho)


def test_combine_advisors_rejects_empty_set():
    with pytest.raises(ValueError, match="at least one advisor"):
        eq.combine_advisors(jnp.zeros((0, 812, 4)), 1.0)


def test_corrected_actor_target_eq6_by_hand():
    pi = jnp.array([0.5, 0.5, 0.0, 0.0])
    greedy = jnp.array([0.0, 1.0, 0.0, 0.0])
    advice = jnp.array([0.25, 0.25, 0.25, 0.25])
    # pi . advice = 0.25; weight on action 1 = 0.25 / (0.25 + eps)
    out = eq.corrected_actor_target(pi, greedy, advice, eps=1e-6)
    np.testing.assert_allclose(out, [0.0, 0.25 / (0.25 + 1e-6), 0.0, 0.0], rtol=1e-6)
    advice = jnp.array([0.7, 0.1, 0.1, 0.1])
    # pi . advice = 0.4; weight on action 1 = 0.4 / 0.1 = 4: the actor is pulled away from the advice
    np.testing.assert_allclose(eq.corrected_actor_target(pi, greedy, advice, eps=0.0), [0, 4.0, 0, 0], rtol=1e-6)


def test_uniform_advice_reduces_eq6_to_greedy():
    pi = jnp.array([[0.1, 0.2, 0.3, 0.4], [0.9, 0.05, 0.05, 0.0]])
    greedy = jnp.array([[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
    uniform = jnp.full((2, 4), 0.25)
    np.testing.assert_allclose(eq.corrected_actor_target(pi, greedy, uniform, eps=0.0), greedy, rtol=1e-6)
    np.testing.assert_allclose(eq.corrected_actor_target(pi, greedy, uniform), greedy, rtol=1e-5)


def test_corrected_target_fallback_when_agreement_is_zero():
    pi = jnp.array([1.0, 0.0, 0.0, 0.0])
    advice = jnp.array([0.0, 0.0, 1.0, 0.0])
    greedy = jnp.array([0.0, 0.0, 0.0, 1.0])
    target, fell_back = eq.corrected_actor_target_safe(pi, greedy, advice)
    np.testing.assert_allclose(target, greedy)
    assert bool(fell_back)
    assert np.all(np.isfinite(np.asarray(target)))


def test_greedy_policy_and_argmax_first_maximum():
    q = jnp.array([[1.0, 3.0, 3.0, 0.0], [-1.0, -2.0, -3.0, -0.5], [0.0, 0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(eq.argmax_actions(q), [1, 3, 0])
    np.testing.assert_array_equal(eq.greedy_policy(q), [[0, 1, 0, 0], [0, 0, 0, 1], [1, 0, 0, 0]])
    wide = jnp.arange(20.0)[::-1]
    assert int(eq.argmax_actions(wide)) == 0


def test_clipped_dqn_value_and_critic_target_eq1_by_hand():
    q_a_next = jnp.array([[1.0, 5.0, 2.0, 0.0], [1.0, 5.0, 2.0, 0.0]])
    q_b_next = jnp.array([[9.0, 3.0, 9.0, 9.0], [9.0, 7.0, 9.0, 9.0]])
    terminated = jnp.array([False, False])
    # argmax Q^A = action 1; min(5, 3) = 3 and min(5, 7) = 5
    np.testing.assert_allclose(eq.clipped_dqn_value(q_a_next, q_b_next, terminated), [3.0, 5.0])
    np.testing.assert_allclose(eq.clipped_dqn_value(q_a_next, q_b_next, jnp.array([True, False])), [0.0, 5.0])
    # Eq. 1: 2 + 0.2 (-1 + 0.9 * 3 - 2) = 2 - 0.06
    np.testing.assert_allclose(eq.critic_target(2.0, -1.0, 3.0, alpha=0.2, gamma=0.9), 1.94, rtol=1e-6)


def test_critic_target_rows_only_change_the_taken_action():
    q_s = jnp.array([[0.0, 1.0, 2.0, 3.0]])
    rows = eq.critic_target_rows(
        q_s,
        action=jnp.array([2]),
        reward=jnp.array([100.0]),
        q_a_next=jnp.zeros((1, 4)),
        q_b_next=jnp.zeros((1, 4)),
        terminated=jnp.array([True]),
        alpha=0.5,
        gamma=0.999,
    )
    np.testing.assert_allclose(rows, [[0.0, 1.0, 2.0 + 0.5 * (100.0 - 2.0), 3.0]])


def test_actor_target_eq2_by_hand():
    pi = jnp.array([0.25, 0.25, 0.25, 0.25])
    greedy = jnp.array([0.0, 1.0, 0.0, 0.0])
    np.testing.assert_allclose(eq.actor_target(pi, greedy, 0.05), [0.2375, 0.2875, 0.2375, 0.2375], rtol=1e-6)


@pytest.mark.parametrize("policies, message", [
    (np.full(4, 0.25), r"shape \(N, \.\.\., A\), axis 0 the advisors; got shape \(4,\)"),
    (np.array([[np.nan, 0, 0, 1.0]]), "advisor_policies must hold finite, non-negative probabilities"),
    (np.array([[-1.0, 0, 0, 2.0]]), "advisor_policies must hold finite, non-negative probabilities"),
    (np.zeros((2, 4)), r"every advisor gives probability 0 to every action somewhere; at rho = 1"),
])
def test_combine_advisors_refuses_what_is_not_advisors_policies(policies, message):
    """Given as values, Eq. 7's inputs are checked: NaN, negative or all-zero advice would give
    NaN or negative 'probabilities' (under jit they are checked where they were values)."""
    with pytest.raises(ValueError, match=message):
        eq.combine_advisors(policies, 1.0)


def test_combine_advisors_takes_all_zero_policies_below_rho_one_and_traced_values():
    np.testing.assert_allclose(eq.combine_advisors(np.zeros((2, 4)), 0.5), np.full(4, 0.25))
    traced = jax.jit(lambda p: eq.combine_advisors(p, 1.0))(np.array([[0.5, 0.5, 0, 0], [0, 0, 1.0, 0]]))
    np.testing.assert_allclose(traced, [0.25, 0.25, 0.5, 0.0])
