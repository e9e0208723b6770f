"""The helpers of scripts/ that docs/results/ quote figures from."""

import importlib.util
import pathlib

import numpy as np
import pytest


def _script(name):
    path = pathlib.Path(__file__).parents[1] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_pool_sweep_counts_agents_that_hold_the_goal():
    sweep = _script("neural_pool_sweep")
    holds = np.array([-500.0] * 80 + [30.0] * 11 + [-500.0] * 9)  # last 20: median 30, exactly the bar
    misses = np.array([-500.0] * 80 + [29.0] * 11 + [-500.0] * 9)  # median 29
    never = np.full(100, -500.0)
    got = sweep.summary([holds, misses, never])
    assert got["agents"] == 3 and got["hold"] == 1
    assert got["episodes_at_goal"] == pytest.approx(22 / 300)
    assert got["median_last20"] == 29.0


def test_every_variant_of_the_pool_sweep_changes_the_profiles_learner():
    """The table in docs/results/neural/README.md: one baseline, each other row a real change
    of a field the profile sets (a variant equal to the baseline would measure nothing)."""
    sweep = _script("neural_pool_sweep")
    assert sweep.VARIANTS["base"] == {}
    for name, change in sweep.VARIANTS.items():
        if name != "base":
            assert change and set(change) <= set(sweep.PROFILE), name
            assert any(sweep.PROFILE[field] != value for field, value in change.items()), name
