"""Advice executed alone: the rows of a smoke study (Five Rooms, and FrozenLake without a JAX
core) against the Gymnasium loop of ``evaluate`` on the advisors' checkpoints, drawn and
greedy, the summary by hand, the command's files, and missing checkpoints."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from multiadvisor.cli import main
from multiadvisor.experiments import zero_shot
from multiadvisor.experiments.runner import StudyRunner, seed_for
from multiadvisor.experiments.store import ResultsStore
from multiadvisor.families import get_family
from multiadvisor.learner.advice import DEFAULT_RHO
from multiadvisor.experiments.stats import metric_window
from multiadvisor.learner import evaluate, load_agent


@pytest.fixture(scope="module")
def store_path(tmp_path_factory):
    db = tmp_path_factory.mktemp("zero-shot") / "results.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False) as runner:
        runner.run("fig5")
        runner.run("growing")
    return db


def _independently(store_path, rows, family_name="five_rooms", greedy=False):
    """Each row's episodes again through ``evaluate`` on the family's Gymnasium environment,
    from the checkpoints: the advisors (Eq. 7 at the run's rho), the pool agent at home, or
    neither."""
    family = get_family(family_name)
    with ResultsStore.open_existing(store_path) as store:
        runs = {r["id"]: r for r in store.runs()}
        paths = {a["run_id"]: store_path.parent / a["path"] for a in store.agents()}
    for row in rows:
        run = runs[row["run_id"]]
        advisors = [load_agent(paths[i]) for i in run["advisor_ids_json"] or []]
        agent = load_agent(paths[run["id"]]) if run["kind"] == "pool" else None
        out = evaluate(family.make_env(row["member"]), agent, advisors or None, run["rho"] if advisors else DEFAULT_RHO,
                       episodes=3, seed=seed_for(2, "zero-shot", row["study"], row["run_key"]), greedy=greedy)
        reached = family.episode_success(out["return"], out["length"])
        assert row["goal"] == float(np.mean(out["terminated"] if reached is None else reached)), row
        assert (row["return"], row["bumps"]) == (float(np.mean(out["return"])), float(np.mean(out["bumps"]))), row
        learned = store_returns(store_path, run["id"])
        assert row["learned_first"] == float(learned[0])
        assert row["learned_jumpstart"] == pytest.approx(float(np.mean(learned[:metric_window(len(learned))])))


def store_returns(store_path, run_id):
    with ResultsStore.open_existing(store_path) as store:
        return store.episodes(run_id)["return"]


def test_each_run_is_its_advice_executed_alone(store_path):
    with ResultsStore.open_existing(store_path) as store:
        runs = store.runs()
        rows = zero_shot.measure(store, episodes=3, seed=2, progress=False)
        greedy = zero_shot.measure(store, episodes=3, seed=2, greedy=True, progress=False)
    assert sorted(r["run_id"] for r in rows) == sorted(r["id"] for r in runs)  # every advised and pool run, once
    assert {r["curve"] for r in rows if r["kind"] == "pool"} == {zero_shot.AT_HOME}
    grown = [r for r in rows if r["kind"] == "growing"]  # advised by the earlier agents of their chain
    assert grown and max(r["advisors"] for r in grown) > 0 and min(r["advisors"] for r in grown) == 0
    home = next(r for r in rows if r["kind"] == "pool")
    assert home["advisors"] == 0 and home["rho"] is None
    assert home["optimal"] == get_family("five_rooms").optimal_return(home["member"])
    assert {r["advisors"] for r in rows} >= {0, 1, 4}  # uniform, single and averaged advice
    _independently(store_path, rows)
    _independently(store_path, greedy, greedy=True)
    assert rows != greedy


def test_a_family_without_a_jax_core_runs_through_its_environment(tmp_path):
    db = tmp_path / "lake.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False, family="frozen_lake") as runner:
        runner.run("fig5")
    with ResultsStore.open_existing(db) as store:
        rows = zero_shot.measure(store, episodes=3, seed=2, progress=False)
        assert len(rows) == len(store.runs())
    _independently(db, rows, "frozen_lake")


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
        with ResultsStore.open_existing(store_path) as store:  # the runs that need it: its own and those it advised
            gone = zero_shot.unmeasurable(store)
            needing = {r["id"] for r in store.runs() if store.agents()[0]["run_id"] in
                       ([r["id"]] if r["kind"] == "pool" else r["advisor_ids_json"] or [])}
        assert {g["run_id"] for g in gone} == needing and gone[0]["missing"] == str(path)
        partial = tmp_path / "partial"
        assert main(["zero-shot", "--db", str(store_path), "--episodes", "2", "--out", str(partial),
                     "--skip-missing", "--no-progress"]) == 0
        kept = json.loads((partial / "zero-shot.json").read_text())
        assert len(kept["runs"]) == len(data["runs"]) - len(needing) and kept["skipped"] == gone
        assert {r["run_id"] for r in kept["runs"]} == {r["run_id"] for r in data["runs"]} - needing
        by_id = {r["run_id"]: r for r in data["runs"]}
        assert all(r == by_id[r["run_id"]] for r in kept["runs"])  # the others measured as before
        line = f"Not measured: {len(needing)} runs, whose checkpoints"
        assert line in (partial / "zero-shot.md").read_text() and line in capsys.readouterr().out
    finally:
        path.with_suffix(".away").rename(path)
    hidden = [store_path.parent / a["path"] for a in ResultsStore.open_existing(store_path).agents()]
    for p in hidden:  # no checkpoint at all: nothing to measure, so --skip-missing stops too
        p.rename(p.with_suffix(".away"))
    try:
        assert main(["zero-shot", "--db", str(store_path), "--skip-missing", "--no-progress"]) == 2
        assert "advisor checkpoints are missing" in capsys.readouterr().err
    finally:
        for p in hidden:
            p.with_suffix(".away").rename(p)
    assert main(["zero-shot", "--db", str(tmp_path / "none.sqlite")]) == 2
    assert "none.sqlite: no such results database" in capsys.readouterr().err
    assert main(["zero-shot", "--db", str(tmp_path)]) == 2
    assert "is a directory, not a results database" in capsys.readouterr().err
    assert main(["zero-shot", "--db", str(store_path), "--episodes", "0"]) == 2
    empty = tmp_path / "empty.sqlite"
    ResultsStore(empty).close()
    capsys.readouterr()
    assert main(["zero-shot", "--db", str(empty), "--out", str(tmp_path / "none")]) == 0
    assert "nothing written to --out" in capsys.readouterr().out


def test_a_study_that_needs_a_missing_advisor_says_how_to_restore_it(store_path, tmp_path, capsys):
    """A pool agent's checkpoint gone from a copy of the store: the study that would be advised by
    it stops before it trains, naming the file and how to put it back (its run is done, so
    the study does not train it again)."""
    copy = tmp_path / store_path.name
    shutil.copy(store_path, copy)
    agents = store_path.parent / f"{store_path.stem}-agents"
    shutil.copytree(agents, tmp_path / agents.name)
    with ResultsStore.open_existing(copy) as store:
        pool_id = {r["id"] for r in store.runs() if r["kind"] == "pool"}
        gone = tmp_path / next(a["path"] for a in store.agents() if a["run_id"] in pool_id)
        done = len(store.runs(status="done"))
    gone.unlink()
    assert main(["study", "fig3", "--profile", "smoke", "--db", str(copy), "--out", str(tmp_path / "o"),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"{gone}: no such checkpoint file: advisor run" in err and "is recorded done" in err
    assert "train the same pool into another store and copy its agents there" in err
    with ResultsStore.open_existing(copy) as store:
        assert len(store.runs(status="done")) == done  # nothing recorded, nothing lost


def test_a_study_report_carries_the_table_of_its_own_store(tmp_path, capsys):
    db, out = tmp_path / "r.sqlite", tmp_path / "out"
    assert main(["study", "fig5", "--profile", "smoke", "--db", str(db), "--out", str(out), "--no-progress"]) == 0
    report = (out / "report.md").read_text()
    section = report[report.index("## Advice executed alone"):]
    assert (out / "zero-shot.md").read_text().strip() in section and "![zero-shot.png](zero-shot.png)" in section
    with ResultsStore.open_existing(db) as store:
        assert len(json.loads((out / "zero-shot.json").read_text())["runs"]) == len(store.runs())
        path = db.parent / store.agents()[0]["path"]
    assert json.loads((out / "zero-shot.json").read_text())["settings"]["db"] == "../r.sqlite"
    moved = tmp_path / "moved"  # the store and its folder moved together (a clone elsewhere): still its table
    moved.mkdir()
    shutil.copy(db, moved / db.name)
    shutil.copytree(out, moved / "out")
    assert main(["report", "--db", str(moved / db.name), "--out", str(moved / "out")]) == 0
    assert (out / "zero-shot.md").read_text().strip() in (moved / "out" / "report.md").read_text()
    assert main(["report", "--db", str(db), "--out", str(tmp_path / "elsewhere")]) == 0  # no table there: none
    assert "## Advice executed alone" not in (tmp_path / "elsewhere" / "report.md").read_text()
    other = tmp_path / "other.sqlite"
    with StudyRunner(other, "smoke", seed=1, progress=False) as runner:
        runner.run_pool(size=2, episodes=1)
    assert main(["report", "--db", str(other), "--out", str(out)]) == 0  # the folder's table is another store's
    assert "## Advice executed alone" not in (out / "report.md").read_text()
    assert main(["study", "fig3", "--profile", "smoke", "--db", str(db), "--no-report", "--no-progress"]) == 0
    assert main(["report", "--db", str(db), "--out", str(out)]) == 0  # the store has runs the table has not
    assert "`zero-shot.json` is out of date" in (out / "report.md").read_text()
    path.rename(path.with_suffix(".away"))  # one agent missing: the others measured, the missing ones said
    assert main(["study", "fig5", "--profile", "smoke", "--db", str(db), "--out", str(tmp_path / "again"),
                 "--no-progress"]) == 0
    section = (tmp_path / "again" / "report.md").read_text().split("## Advice executed alone")[1]
    assert "Not measured: " in section and str(path) in section
    with ResultsStore.open_existing(db) as store:
        hidden = [db.parent / a["path"] for a in store.agents() if db.parent / a["path"] != path]
    for p in hidden:  # a store without its agents: the report goes on without the table
        p.rename(p.with_suffix(".away"))
    capsys.readouterr()
    assert main(["study", "fig5", "--profile", "smoke", "--db", str(db), "--out", str(tmp_path / "again"),
                 "--no-progress"]) == 0
    assert "the advice executed alone is not measured" in capsys.readouterr().err
    assert "## Advice executed alone" not in (tmp_path / "again" / "report.md").read_text()
    for p in hidden + [path]:
        p.with_suffix(".away").rename(p)
    saved = path.read_bytes()
    path.write_bytes(b"not a checkpoint")  # unreadable: the study's report goes on, the table is left out
    assert main(["study", "fig5", "--profile", "smoke", "--db", str(db), "--out", str(out), "--no-progress"]) == 0
    assert "the advice executed alone is not measured" in capsys.readouterr().err
    assert "## Advice executed alone" not in (out / "report.md").read_text()
    assert not (out / "zero-shot.json").exists()  # the earlier table is not left beside it
    path.write_bytes(saved)
    assert main(["study", "fig5", "--profile", "smoke", "--db", str(db), "--out", str(tmp_path / "none"),
                 "--no-zero-shot", "--no-progress"]) == 0
    assert not (tmp_path / "none" / "zero-shot.json").exists()


def test_a_store_made_again_at_the_same_path_does_not_take_the_old_table(tmp_path):
    db, out = tmp_path / "r.sqlite", tmp_path / "out"
    assert main(["study", "fig5", "--profile", "smoke", "--db", str(db), "--out", str(out), "--no-progress"]) == 0
    for leftover in tmp_path.glob("r.sqlite*"):
        shutil.rmtree(leftover) if leftover.is_dir() else leftover.unlink()
    with StudyRunner(db, "smoke", seed=7, progress=False) as runner:  # the same run ids, other runs
        runner.run("fig5")
    assert main(["report", "--db", str(db), "--out", str(out)]) == 0
    assert "`zero-shot.json` is out of date" in (out / "report.md").read_text()


def test_studies_of_one_name_are_told_apart():
    rows = [{"study": label, "study_name": "pool", "curve": zero_shot.AT_HOME, "goal": 1.0, "return": 0.0,
             "bumps": 0.0, "optimal": None, "learned_first": None, "learned_jumpstart": None}
            for label in zero_shot._study_labels([
                {"id": 1, "name": "pool", "profile": "paper", "family": "five_rooms", "seed": 0},
                {"id": 2, "name": "pool", "profile": "quick", "family": "five_rooms", "seed": 0}]).values()]
    assert [e["study"] for e in zero_shot.summarise(rows)] == ["pool (paper, five_rooms, seed 0)",
                                                               "pool (quick, five_rooms, seed 0)"]
