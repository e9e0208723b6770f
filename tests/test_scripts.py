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


def test_the_pool_sweep_starts_from_the_neural_profile():
    from multiadvisor.experiments.definitions import PROFILES

    sweep = _script("neural_pool_sweep")
    assert sweep.PROFILE == dict(PROFILES["neural"].config_overrides)
    assert sweep.VARIANTS["base"] == {} and all(set(v) <= set(sweep.PROFILE) for v in sweep.VARIANTS.values())
