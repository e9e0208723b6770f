"""Advice executed alone: the rows of a smoke study against rollouts computed here from the
advisors' checkpoints, the summary by hand, the command's files, and missing checkpoints."""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

from multiadvisor.cli import main
from multiadvisor.experiments import zero_shot
from multiadvisor.experiments.runner import StudyRunner, seed_for
from multiadvisor.experiments.store import ResultsStore
from multiadvisor.families import get_family
from multiadvisor.learner import equations, load_agent
from multiadvisor.learner.evaluation import executed_policy, rollout


@pytest.fixture(scope="module")
def store_path(tmp_path_factory):
    db = tmp_path_factory.mktemp("zero-shot") / "results.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False) as runner:
        runner.run("fig5")
        runner.run("growing")
    return db


def test_each_run_is_its_advice_executed_alone(store_path):
    family = get_family("five_rooms")
    with ResultsStore.open_existing(store_path) as store:
        rows = zero_shot.measure(store, episodes=3, seed=2, progress=False)
        runs = {r["run_key"]: r for r in store.runs()}
        agents = {a["run_id"]: store_path.parent / a["path"] for a in store.agents()}
        first = {key: float(store.episodes(run["id"])["return"][0]) for key, run in runs.items()}
    assert sorted(r["run_key"] for r in rows) == sorted(runs)  # every advised and pool run, once
    assert {r["curve"] for r in rows if r["kind"] == "pool"} == {zero_shot.AT_HOME}
    advised = next(r for r in rows if r["kind"] == "advised" and r["advisors"] == 4)
    run = runs[advised["run_key"]]
    ids = json.loads(run["advisor_ids_json"]) if isinstance(run["advisor_ids_json"], str) else run["advisor_ids_json"]
    tables = np.stack([load_agent(agents[i]).advice_table() for i in ids])
    policy = executed_policy(None, equations.combine_advisors(tables, run["rho"]))
    key = jax.random.PRNGKey(seed_for(2, "zero-shot", "fig5", run["run_key"]))
    out = rollout(family.jax_env(), policy, family.params(advised["member"]), key, 3)
    reached = family.episode_success(np.asarray(out["return"]), np.asarray(out["length"]))
    assert advised["goal"] == pytest.approx(float(np.mean(reached)))
    assert advised["return"] == pytest.approx(float(np.mean(out["return"])))
    assert advised["bumps"] == pytest.approx(float(np.mean(out["bumps"])))
    assert all(r["learned_first"] == first[r["run_key"]] for r in rows)
    grown = [r for r in rows if r["kind"] == "growing"]  # advised by the earlier agents of their chain
    assert grown and max(r["advisors"] for r in grown) > 0 and min(r["advisors"] for r in grown) == 0
    home = next(r for r in rows if r["kind"] == "pool")
    assert home["advisors"] == 0 and home["rho"] is None
    assert home["optimal"] == family.optimal_return(home["member"])


def test_the_summary_by_hand():
    rows = [{"study": s, "curve": c, "goal": g, "return": ret, "bumps": b, "optimal": 40.0, "learned_first": -500.0,
             "learned_jumpstart": None}
            for s, c, g, ret, b in [("fig5", "x", 0.5, -100.0, 2.0), ("pool", zero_shot.AT_HOME, 1.0, 40.0, 0.0),
                                    ("fig5", "x", 1.0, 0.0, 4.0), ("fig3", "y", 0.0, -500.0, 9.0)]]
    summary = zero_shot.summarise(rows)
    assert [(e["study"], e["curve"], e["runs"]) for e in summary] == [
        ("pool", zero_shot.AT_HOME, 1), ("fig3", "y", 1), ("fig5", "x", 2)]
    x = summary[2]
    assert x["goal"][0] == 0.75 and x["return"][0] == -50.0 and x["bumps"] == 3.0
    assert 0.5 <= x["goal"][1] <= 0.75 <= x["goal"][2] <= 1.0
    assert x["optimal"] == 40.0 and x["learned_first"] == -500.0 and x["learned_jumpstart"] is None
    text = zero_shot.markdown(summary, 3, 0, False, "r.sqlite")
    assert "| fig5 | x | 2 | 75.0 [" in text and "| 3.0 | 40.0 | -500.0 |  |" in text
    assert "actions drawn from the policy" in text


def test_the_command_writes_its_table_and_a_missing_checkpoint_is_named(store_path, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["zero-shot", "--db", str(store_path), "--episodes", "2", "--out", str(out), "--no-progress"]) == 0
    data = json.loads((out / "zero-shot.json").read_text())
    with ResultsStore.open_existing(store_path) as store:
        assert len(data["runs"]) == len(store.runs())
        path = store_path.parent / store.agents()[0]["path"]
    assert data["settings"]["episodes"] == 2
    assert "| pool | at home" in (out / "zero-shot.md").read_text()
    assert (out / "zero-shot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    path.rename(path.with_suffix(".away"))
    try:
        capsys.readouterr()
        assert main(["zero-shot", "--db", str(store_path), "--no-progress"]) == 2
        assert "advisor checkpoints are missing (first: " in capsys.readouterr().err
    finally:
        path.with_suffix(".away").rename(path)
    assert main(["zero-shot", "--db", str(tmp_path / "none.sqlite")]) == 2
    assert main(["zero-shot", "--db", str(store_path), "--episodes", "0"]) == 2
