"""Advisor entropy: the statistics of a hand-made advice table computed by hand, the free
cells of Five Rooms, the rows a pool run writes to the store, their backfill from
checkpoints, and the table and figure drawn from them."""

from __future__ import annotations

import math
import re
import sqlite3

import numpy as np
import pytest

from multiadvisor.cli import main
from multiadvisor.envs.five_rooms import START_CELL, wall_mask
from multiadvisor.experiments import entropy
from multiadvisor.experiments.entropy import QUANTILES, advisor_entropy, free_cells
from multiadvisor.experiments.runner import StudyRunner
from multiadvisor.experiments.store import ADVISOR_ENTROPY_COLUMNS, ResultsStore
from multiadvisor.families import get_family

TABLE = np.array([
    [0.25, 0.25, 0.25, 0.25],  # uniform: smallest 0.25, 2 bits
    [0.5, 0.5, 0.0, 0.0],  # two actions forbidden: smallest 0, 1 bit
    [0.7, 0.1, 0.1, 0.1],
    [1 - 3e-7, 1e-7, 1e-7, 1e-7],
    [1.0, 0.0, 0.0, 0.0],  # a wall cell, left out below
])


def _bits(row):
    return -sum(p * math.log2(p) for p in row if p > 0)


def test_statistics_of_a_hand_made_table():
    stats = advisor_entropy(TABLE, cells=[0, 1, 2, 3])
    assert stats.cells == 4
    # smallest probabilities sorted: 0, 1e-7, 0.1, 0.25; quantile q at position 3q, linearly interpolated
    smallest = [0.0, 1e-7, 0.1, 0.25]
    expected = [0.0, 0.15 * 1e-7, 0.75 * 1e-7, (1e-7 + 0.1) / 2, 0.1 + 0.25 * 0.15, 0.1 + 0.85 * 0.15, 0.25]
    np.testing.assert_allclose(stats.min_prob, expected, rtol=1e-9, atol=1e-15)
    assert stats.min_prob == tuple(float(np.quantile(smallest, q)) for q in QUANTILES)
    assert stats.share_below == (0.5, 0.5)  # 0 and 1e-7 are below 1e-6 and 1e-3
    h = sorted([2.0, 1.0, _bits(TABLE[2]), _bits(TABLE[3])])
    assert h[0] == pytest.approx(_bits(TABLE[3])) and h[0] < 1e-4  # 3e-7 of mass: almost no entropy
    assert stats.entropy_bits[0] == pytest.approx(h[0]) and stats.entropy_bits[-1] == 2.0
    assert stats.entropy_bits[3] == pytest.approx((h[1] + h[2]) / 2)
    with_wall = advisor_entropy(TABLE)
    assert with_wall.cells == 5 and with_wall.entropy_bits[0] == 0.0
    row = stats.as_row()
    assert set(row) == set(ADVISOR_ENTROPY_COLUMNS) and row["min_prob_share_below_1e_6"] == 0.5
    assert entropy.AdvisorEntropy.from_row(row) == stats


def test_bad_tables_are_refused():
    with pytest.raises(ValueError, match="at least 2 actions"):
        advisor_entropy(np.ones(4))
    with pytest.raises(ValueError, match="non-negative"):
        advisor_entropy(np.array([[1.5, -0.5]]))
    with pytest.raises(ValueError, match="no cells"):
        advisor_entropy(TABLE, cells=[])


def test_the_free_cells_of_five_rooms_are_its_non_wall_cells():
    family = get_family("five_rooms")
    member = family.member((3, 20))
    cells = free_cells(family, member)
    walls = np.asarray(wall_mask((3, 20))).reshape(-1)
    assert len(cells) == int((~walls).sum()) and START_CELL in cells
    assert not walls[cells].any() and walls[np.setdiff1d(np.arange(812), cells)].all()


def test_a_pool_run_records_its_entropy_and_a_backfill_recomputes_it(tmp_path):
    db = tmp_path / "r.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False) as runner:
        _, specs = runner.run_pool(size=2, episodes=2)
    with ResultsStore.open_existing(db) as store:
        rows = store.advisor_entropy()
        runs = store.runs()
        agents = store.agents()
    assert len(rows) == 2 and {r["run_id"] for r in rows} == {r["id"] for r in runs}
    family = get_family("five_rooms")
    from multiadvisor.learner import load_agent

    for row, spec, agent_row in zip(rows, specs, agents):
        table = load_agent(db.parent / agent_row["path"]).advice_table()
        want = advisor_entropy(table, free_cells(family, spec.member)).as_row()
        assert {k: row[k] for k in want} == pytest.approx(want)
        assert row["cells"] == int((~np.asarray(family.blocked_cells(spec.member))).sum())
    with sqlite3.connect(db) as conn:  # a store written before the table existed
        conn.execute("DROP TABLE advisor_entropy")
    with ResultsStore.open_existing(db) as store:
        assert store.advisor_entropy() == []
    moved = db.parent / agents[0]["path"]
    moved.rename(moved.with_suffix(".away"))
    with ResultsStore(db) as store:  # a checkpoint that is not there is skipped and named
        assert entropy.backfill(store) == (1, [str(moved)])
    moved.with_suffix(".away").rename(moved)
    assert main(["entropy", "--db", str(db), "--out", str(tmp_path / "out")]) == 0
    with ResultsStore.open_existing(db) as store:
        again = store.advisor_entropy()
    assert again == rows
    text = (tmp_path / "out" / "entropy.md").read_text()
    assert "| tabular (2 advisors) |" in text and "smallest action probability, quantile 0.5" in text
    assert (tmp_path / "out" / "advisor_entropy.png").stat().st_size > 0
    with ResultsStore(db) as store:
        with pytest.raises(ValueError, match="needs exactly"):
            store.record_advisor_entropy(rows[0]["run_id"], {"cells": 3})
        # a run and its row are one write: a bad row records neither
        run = {k: runs[0][k] for k in ("kind", "curve", "backend", "config_json", "seed", "episodes",
                                       "code_version", "member_i", "member_j")}
        log = {f: np.zeros(2) for f in ("return", "length", "env_steps", "bumps", "fallbacks")}
        with pytest.raises(ValueError, match="needs exactly"):
            store.record_run(runs[0]["study_id"], {**run, "run_key": "extra"}, log, advisor_entropy={"cells": 3})
        assert "extra" not in store.completed_run_keys(runs[0]["study_id"])
        good = {k: rows[0][k] for k in ADVISOR_ENTROPY_COLUMNS}
        run_id = store.record_run(runs[0]["study_id"], {**run, "run_key": "extra"}, log, advisor_entropy=good)
        assert [r for r in store.advisor_entropy() if r["run_id"] == run_id] == [{**good, "run_id": run_id}]


def test_the_table_sets_backends_side_by_side():
    uniform = advisor_entropy(np.full((3, 4), 0.25))
    sharp = advisor_entropy(np.array([[1.0, 0.0, 0.0, 0.0]] * 3))
    groups = [entropy._Group("tabular", [sharp, sharp]), entropy._Group("neural", [uniform])]
    text = entropy.entropy_table(groups)
    assert text.splitlines()[0] == ("| per advisor, over its free cells | tabular (2 advisors) | "
                                    "neural (1 advisor) |")
    assert "| smallest action probability, quantile 0.5 | 0 | 0.25 |" in text
    assert "| share of cells with a smallest probability below 1e-06 | 1.00 | 0.00 |" in text
    assert "| entropy (bits), quantile 1 | 0.00 | 2.00 |" in text


def _pool(tmp_path):
    """A store of a pool of 2 Five Rooms agents, with their checkpoints and rows."""
    db = tmp_path / "r.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False) as runner:
        runner.run_pool(size=2, episodes=2)
    return db


def _forget_rows(db):
    with sqlite3.connect(db) as conn:
        conn.execute("DELETE FROM advisor_entropy")


def test_backfill_refuses_a_checkpoint_of_another_task(tmp_path):
    import jax

    from multiadvisor.learner import Agent, BDPIConfig, load_agent
    from multiadvisor.learner.bdpi import init_agent, make_learner

    db = _pool(tmp_path)
    with ResultsStore.open_existing(db) as store:
        agents = store.agents()
        runs = {r["id"]: r for r in store.runs()}
    first, run = db.parent / agents[0]["path"], runs[agents[0]["run_id"]]
    offices = make_learner(BDPIConfig(), 256, 4)
    impostors = {  # an Offices agent (an IndexError), a Five Rooms agent of another member (a bogus row)
        "offices agent of member 24 with 256 observations": Agent.from_training(
            offices, init_agent(offices, jax.random.PRNGKey(0)), family="offices", member=24),
        f"five_rooms agent of member {agents[1]['member_i'] * 26 + agents[1]['member_j']}":
            load_agent(db.parent / agents[1]["path"]),
    }
    member = agents[0]["member_i"] * 26 + agents[0]["member_j"]
    for have, impostor in impostors.items():
        impostor.save(first)
        _forget_rows(db)
        with ResultsStore(db) as store:
            with pytest.raises(ValueError, match=re.escape(f"{first}: the checkpoint of run {run['id']} ({run['run_key']})")
                               + f".*not an agent of the five_rooms family, member {member} "
                               r"\(812 observations, 4 actions\): it is an? " + have):
                entropy.backfill(store)
            assert store.advisor_entropy() == []  # nothing written for it


def test_every_store_is_checked_before_any_is_backfilled(tmp_path, capsys):
    db = _pool(tmp_path)
    _forget_rows(db)
    missing, empty = tmp_path / "missing.sqlite", tmp_path / "empty.sqlite"
    empty.touch()
    for other, message in ((missing, "no such results database"), (empty, "an empty SQLite database")):
        assert main(["entropy", "--db", str(db), str(other)]) == 2
        assert f"{other}: {message}" in capsys.readouterr().err
        with ResultsStore.open_existing(db) as store:
            assert store.advisor_entropy() == []  # the first store was not backfilled
    assert empty.stat().st_size == 0  # not made into a store


def test_a_store_without_its_checkpoints_is_not_written(tmp_path, capsys):
    import hashlib
    import shutil

    db = _pool(tmp_path)
    conn = sqlite3.connect(db, isolation_level=None)  # a version-2 store: opening it for writing would migrate it
    conn.execute("DROP TABLE advisor_entropy")
    for table in ("runs", "agents"):  # migration 3 undone
        for c in "ij":
            conn.execute(f"ALTER TABLE {table} RENAME COLUMN member_{c} TO doors_{c}")
    conn.execute("UPDATE meta SET value = '2' WHERE key = 'schema_version'")
    conn.execute("PRAGMA journal_mode = DELETE")  # one file, its bytes the whole store
    conn.close()
    shutil.rmtree(tmp_path / "r-agents")
    before = hashlib.sha256(db.read_bytes()).hexdigest()
    capsys.readouterr()
    assert main(["entropy", "--db", str(db)]) == 0
    out = capsys.readouterr().out
    assert "0 advisor-entropy rows computed" in out and "2 advisor checkpoints not found" in out
    assert "their 2 pool and growing-pool checkpoints are missing" in out
    assert hashlib.sha256(db.read_bytes()).hexdigest() == before  # neither migrated nor written
    with ResultsStore.open_existing(db) as store:
        assert store.schema_version == 2


def test_a_failed_write_of_the_out_files_leaves_the_earlier_ones_whole(tmp_path, capsys, monkeypatch):
    import matplotlib.figure

    from test_render import broken_savefig

    db, out = _pool(tmp_path), tmp_path / "out"
    argv = ["entropy", "--db", str(db), "--no-backfill", "--out", str(out)]
    assert main(argv) == 0
    names = ["advisor_entropy.png", "entropy.md"]
    before = {name: (out / name).read_bytes() for name in names}
    with monkeypatch.context() as patch:  # the figure fails halfway
        patch.setattr(matplotlib.figure.Figure, "savefig", broken_savefig)
        assert main(argv) == 2
        assert f"No space left on device: '{out / 'advisor_entropy.png'}'" in capsys.readouterr().err
    with monkeypatch.context() as patch:  # the markdown fails: a character UTF-8 cannot encode
        patch.setattr(entropy, "entropy_section", lambda groups, folder: "## Advisor entropy \udc80\n")
        assert main(argv) == 2
        assert "surrogates not allowed" in capsys.readouterr().err
    assert {name: (out / name).read_bytes() for name in names} == before
    assert sorted(p.name for p in out.iterdir()) == names  # no temporary file left
