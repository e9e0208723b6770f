"""Advice with every setting left at its default never traps the agent: one tabular advisor
from another door configuration, where rho = 1.0 exactly leaves the agent at the step limit."""

import dataclasses

import gymnasium
import numpy as np
import pytest

import multiadvisor
from multiadvisor.learner.advice import DEFAULT_RHO, advice_table


def _env(doors):
    return gymnasium.make("multiadvisor/FiveRooms-v0", doors=doors)


@pytest.fixture(scope="module")
def advisor():
    agent, log = multiadvisor.learn(_env((12, 12)), episodes=60, seed=0)
    assert log["return"][-10:].mean() > 0  # it solves its own configuration
    return agent


def _reached(log):
    return int(np.sum(log["return"] > -log["length"] + 0.5))  # only the goal step pays +100


@pytest.mark.slow
def test_defaults_learn_where_rho_one_traps(advisor):
    target = _env((3, 20))  # both doors far from the advisor's
    _, trapped = multiadvisor.learn(target, advisors=[advisor], rho=1.0, episodes=30, seed=1)
    assert _reached(trapped) == 0 and np.all(trapped["return"] == -500.0)  # the trap is real
    _, log = multiadvisor.learn(_env((3, 20)), advisors=[advisor], episodes=30, seed=1)
    assert _reached(log) >= 15
    assert log["return"][-5:].mean() > 0  # it ends on a short path to the goal


def test_every_default_rho_is_below_one(advisor):
    from multiadvisor.commands.train import Args

    assert 0.0 < DEFAULT_RHO < 1.0
    assert dataclasses.fields(Args)[[f.name for f in dataclasses.fields(Args)].index("rho")].default == DEFAULT_RHO
    table = np.asarray(advice_table([advisor]))
    raw = advisor.advice_table()
    assert raw.min() < 1e-30  # the advisor forbids actions in effect ...
    floor = (1 - DEFAULT_RHO) / (1 + raw.shape[1] * (1 - DEFAULT_RHO))
    assert table.min() >= floor * (1 - 1e-5)  # ... its default advice never does
    np.testing.assert_allclose(np.asarray(advice_table([advisor], rho=1.0)), raw / raw.sum(1, keepdims=True),
                               rtol=1e-5, atol=1e-7)
