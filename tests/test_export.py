"""`multiadvisor export`: one CSV row per episode with its run's fields."""

from __future__ import annotations

import csv
import sqlite3

import numpy as np
import pytest

from multiadvisor.cli import main
from multiadvisor.commands.export import COLUMNS
from multiadvisor.experiments.store import ResultsStore


def _episodes(returns):
    n = len(returns)
    length = np.arange(n) + 10
    return {"return": np.asarray(returns, float), "length": length, "env_steps": np.cumsum(length),
            "bumps": np.arange(n) * 2, "fallbacks": np.arange(n) % 2, "correction_fallbacks": np.ones(n, int)}


def _run(key, kind, curve, doors, advisors=(), rho=None, correction=True, n=3, **extra):
    return {"run_key": key, "kind": kind, "curve": curve, "backend": "tabular", "config_json": {}, "seed": 11,
            "member_i": doors[0], "member_j": doors[1], "advisor_ids_json": list(advisors), "rho": rho,
            "correction": correction, "episodes": n, "code_version": "v1", **extra}


@pytest.fixture
def db(tmp_path):
    path = tmp_path / "small.sqlite"
    prov = {"python": "3.11.7", "jax": "0.10.2", "jaxlib": "0.10.1", "numpy": "2.4.6", "platform": "cpu",
            "device": "cpu", "device_count": 1, "xla_flags": "", "jax_config_json": {}}
    with ResultsStore(path) as store:
        pool = store.ensure_study("pool", "smoke", "five_rooms", 0, {"size": 1})
        fig = store.ensure_study("fig5", "smoke", "five_rooms", 0, {"curves": 1})
        advisor = store.record_run(pool, _run("pool-000", "pool", "pool (no advice)", (3, 24)),
                                   _episodes([-500.0, -20.5, 0.1]))  # no member in curve_json: from the doors
        store.record_run(fig, _run("a-000", "advised", "1 advisors, rho=0.8", (1, 2), [advisor], 0.8, False,
                                   curve_json={"role": "4 advisors, rho=0.8", "member": 28}),
                         _episodes([-100.0, 1 / 3, 46.0]), provenance=prov)
        store.record_run(fig, _run("a-001", "advised", "1 advisors, rho=0.8", (2, 2), [advisor], 0.8,
                                   status="failed", error="boom", env_steps=0),
                         {k: v[:0] for k, v in _episodes([1.0]).items()})
    return path


def _read(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def test_one_row_per_episode_with_its_runs_fields(db, tmp_path):
    out = tmp_path / "episodes.csv"
    assert main(["export", "--db", str(db), "--out", str(out)]) == 0
    with open(out, newline="") as handle:
        assert tuple(next(csv.reader(handle))) == COLUMNS
    rows = _read(out)
    assert len(rows) == 6  # 3 + 3 episodes; the failed run has none
    pool, advised = rows[:3], rows[3:]
    assert [r["episode"] for r in pool] == ["1", "2", "3"]  # from 1, as train --log
    assert pool[1] == {**pool[1], "study": "pool", "family": "five_rooms", "run_key": "pool-000", "rho": "",
                       "n_advisors": "0", "member": str(26 * 3 + 24), "member_i": "3", "member_j": "24",
                       "return": "-20.5", "length": "11", "env_steps": "21", "bumps": "2", "jax": ""}
    assert advised[1] == {**advised[1], "study": "fig5", "curve": "1 advisors, rho=0.8", "role": "4 advisors, rho=0.8",
                          "rho": "0.8", "correction": "0", "n_advisors": "1", "member": "28", "seed": "11",
                          "status": "done", "jax": "0.10.2", "jaxlib": "0.10.1"}
    assert float(advised[1]["return"]) == 1 / 3  # exact
    pd = pytest.importorskip("pandas")
    frame = pd.read_csv(out)
    assert frame.shape == (6, len(COLUMNS))
    assert frame.groupby("study")["return"].sum().to_dict() == pytest.approx({"pool": -520.4, "fig5": -54.0 + 1 / 3})


def test_study_filter_and_refusals(db, tmp_path, capsys):
    out = tmp_path / "fig5.csv"
    assert main(["export", "--db", str(db), "--out", str(out), "--study", "fig5"]) == 0
    assert {r["study"] for r in _read(out)} == {"fig5"}
    before = out.read_bytes()
    assert main(["export", "--db", str(db), "--out", str(out)]) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err and out.read_bytes() == before
    assert main(["export", "--db", str(db), "--out", str(out), "--overwrite"]) == 0 and len(_read(out)) == 6
    assert main(["export", "--db", str(db), "--out", str(tmp_path / "x.csv"), "--study", "fig4"]) == 2
    assert "no study 'fig4'" in capsys.readouterr().err
    assert main(["export", "--db", str(tmp_path / "missing.sqlite"), "--out", str(tmp_path / "y.csv")]) == 2
    assert "no such results database" in capsys.readouterr().err
    foreign = tmp_path / "foreign.sqlite"
    with sqlite3.connect(foreign) as conn:
        conn.execute("CREATE TABLE t (x)")
    assert main(["export", "--db", str(foreign), "--out", str(tmp_path / "z.csv")]) == 2
    assert "not a multiadvisor results store" in capsys.readouterr().err
    assert not any((tmp_path / name).exists() for name in ("x.csv", "y.csv", "z.csv"))


def test_a_committed_store_of_the_first_schema_exports_every_episode(tmp_path):
    from pathlib import Path

    committed = Path(__file__).resolve().parents[1] / "docs" / "results" / "offices" / "offices.sqlite"
    out = tmp_path / "offices.csv"
    assert main(["export", "--db", str(committed), "--out", str(out)]) == 0
    rows = _read(out)
    with sqlite3.connect(committed) as conn:
        assert len(rows) == conn.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
        runs = conn.execute("SELECT COUNT(*) FROM runs WHERE episodes > 0 AND status = 'done'").fetchone()[0]
    assert len({r["run_id"] for r in rows}) == runs
    assert {r["family"] for r in rows} == {"offices"} and all(r["member"] == r["member_i"] for r in rows)
