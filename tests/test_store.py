"""The results store: schema, refusal of files that are not ours, atomic runs, crash safety."""

from __future__ import annotations

import os
import re
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from multiadvisor.experiments.store import EPISODE_FIELDS, SCHEMA_VERSION, ResultsStore

REPO = Path(__file__).resolve().parents[1]
DEFINITION = {"episodes": 5, "curves": ["no advice"], "runs_per_curve": 2}


def make_run(key: str, n: int = 5, **overrides) -> dict:
    run = {
        "run_key": key, "kind": "advised", "curve": "4 advisors, rho=1.0",
        "curve_json": {"n_advisors": 4, "rho": 1.0}, "backend": "tabular",
        "config_json": {"critics": 8, "gamma": 0.999}, "seed": 3, "member_i": 4, "member_j": 20,
        "advisor_ids_json": [1, 2, 3, 4], "rho": 1.0, "correction": True, "episodes": n,
        "code_version": "abc123", "wall_s": 1.5,
    }
    run.update(overrides)
    return run


def make_episodes(n: int = 5, offset: float = 0.0) -> dict[str, np.ndarray]:
    length = np.arange(n) + 100
    return {
        "return": -np.arange(n, dtype=float) - offset, "length": length,
        "env_steps": np.cumsum(length), "bumps": np.arange(n) % 3, "fallbacks": np.zeros(n, int),
        "correction_fallbacks": np.arange(n) % 2,
    }


@pytest.fixture
def store(tmp_path):
    with ResultsStore(tmp_path / "results.db") as s:
        yield s


def test_schema_created_with_marker_and_wal(tmp_path):
    path = tmp_path / "new.db"
    ResultsStore(path).close()
    conn = sqlite3.connect(path)
    tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert {"meta", "studies", "runs", "episodes", "agents"} <= tables
    meta = dict(conn.execute("SELECT key, value FROM meta"))
    assert meta["application"] == "multiadvisor"
    assert meta["schema_version"] == str(SCHEMA_VERSION)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.close()
    ResultsStore(path).close()  # reopening our own store is fine


def test_foreign_sqlite_and_non_sqlite_files_are_refused_untouched(tmp_path):
    foreign = tmp_path / "foreign.db"
    conn = sqlite3.connect(foreign)
    conn.execute("CREATE TABLE customers (name TEXT)")
    conn.execute("INSERT INTO customers VALUES ('ada')")
    conn.commit()
    conn.close()
    text = tmp_path / "notes.db"
    text.write_text("these are my notes, not a database\n" * 10)
    for path in (foreign, text):
        before = path.read_bytes()
        with pytest.raises(ValueError, match=str(path.name)):
            ResultsStore(path)
        with pytest.raises(ValueError, match=f"{path.name}: .*(not a multiadvisor results store|not an SQLite database)"):
            ResultsStore.open_existing(path)
        assert path.read_bytes() == before
    with pytest.raises(ValueError, match="not a multiadvisor results store .*refusing to modify someone else's"):
        ResultsStore(foreign)
    with pytest.raises(ValueError, match=r"not a multiadvisor results store .*\); not reading it as one$"):
        ResultsStore.open_existing(foreign)  # a reader modifies nothing: it says so
    with pytest.raises(ValueError, match="not an SQLite database"):
        ResultsStore(text)
    damaged = tmp_path / "damaged.db"  # SQLite's header, then noise: sqlite3's DatabaseError, named
    damaged.write_bytes(b"SQLite format 3\x00" + np.random.default_rng(0).bytes(8192))
    for read_only in (True, False):
        with pytest.raises(ValueError, match=r"damaged.db: unreadable as an SQLite database \(file is not a database\)"):
            ResultsStore(damaged, read_only=read_only)


def test_newer_schema_is_refused(tmp_path):
    path = tmp_path / "future.db"
    ResultsStore(path).close()
    conn = sqlite3.connect(path)
    conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION + 1),))
    conn.commit()
    conn.close()
    with pytest.raises(ValueError, match=rf"newer multiadvisor.*schema {SCHEMA_VERSION + 1} > {SCHEMA_VERSION}"):
        ResultsStore(path)


@pytest.mark.parametrize("edited", ["1", "2"])
def test_a_schema_version_row_that_disagrees_with_the_tables_is_refused_untouched(tmp_path, edited):
    """A version-3 store whose schema_version row was set back: reading it would misread its
    tables and migrating it would add columns it has; both are refused, the file unchanged."""
    path = tmp_path / "edited.db"
    with ResultsStore(path) as store:
        store.ensure_study("fig5", "smoke", "five_rooms", 0, DEFINITION)
    conn = sqlite3.connect(path)
    conn.execute("PRAGMA journal_mode = DELETE")
    conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (edited,))
    conn.commit()
    conn.close()
    before = path.read_bytes()
    for read_only in (True, False):
        with pytest.raises(ValueError, match=rf"edited.db: its schema_version says {edited}, but its tables are of "
                                             "version 3"):
            ResultsStore(path, read_only=read_only)
    assert path.read_bytes() == before


def test_a_database_sqlite_cannot_open_is_named(tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise sqlite3.OperationalError("unable to open database file")  # as sqlite says it: no file named

    monkeypatch.setattr(sqlite3, "connect", refuse)
    path = tmp_path / "r.sqlite"
    with pytest.raises(ValueError, match=f"^{re.escape(str(path))}: cannot open the results database "
                                         r"\(unable to open database file\)$"):
        ResultsStore(path)


def _without_file_permissions_override(code: str) -> subprocess.CompletedProcess:
    """``code`` in a Python process that file permissions bind: as it is for a user, through
    capsh without the capabilities that let root past them."""
    command = [sys.executable, "-c", code]
    if os.geteuid() == 0:
        import shlex
        import shutil

        if shutil.which("capsh") is None:
            pytest.skip("root without capsh: file permissions cannot bind a child process")
        command = ["capsh", "--drop=cap_dac_override,cap_dac_read_search,cap_fowner", "--",
                   "-c", shlex.join(command)]
    return subprocess.run(command, capture_output=True, text=True, cwd=REPO, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(REPO)})


def test_a_store_that_cannot_be_written_is_refused_at_open_and_one_in_a_read_only_folder_is_read(tmp_path):
    """SQLite opens a file it may not write read-only without a word: a study once computed a
    batch and lost it at the first write. A WAL store in a read-only folder (no -shm can be
    made beside it) was refused as unreadable by every read-only command."""
    folder = tmp_path / "stores"
    folder.mkdir()
    path = folder / "r.sqlite"
    with ResultsStore(path) as s:
        study = s.ensure_study("fig5", "quick", "five_rooms", 0, DEFINITION)
        s.record_run(study, make_run("r0"), make_episodes())
    before = path.read_bytes()
    path.chmod(0o444)
    for side in folder.glob("r.sqlite-*"):
        side.unlink()
    code = textwrap.dedent(f"""
        from multiadvisor.experiments.store import ResultsStore
        try:
            ResultsStore({str(path)!r})
        except ValueError as error:
            print(error)
        """)
    out = _without_file_permissions_override(code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == (f"{path}: the results store cannot be written (attempt to write a readonly database): "
                                  "check the permissions of the file and its folder; nothing was computed")
    assert path.read_bytes() == before
    for side in folder.glob("r.sqlite-*"):
        side.unlink()
    path.chmod(0o644)
    folder.chmod(0o555)
    try:
        code = f"from multiadvisor.experiments.store import ResultsStore; print(len(ResultsStore.open_existing({str(path)!r}).runs()))"
        out = _without_file_permissions_override(code)
    finally:
        folder.chmod(0o755)
    assert out.returncode == 0 and out.stdout.strip() == "1", out.stderr
    assert path.read_bytes() == before and sorted(p.name for p in folder.iterdir()) == ["r.sqlite"]
    # a writer that never closed (killed) left its last commit in the -wal file: not readable there
    subprocess.run([sys.executable, "-c", "import os, sqlite3; c = sqlite3.connect(" + repr(str(path)) + "); "
                    "c.execute('PRAGMA wal_autocheckpoint = 0'); c.execute('CREATE TABLE later (a)'); c.commit(); "
                    "os._exit(0)"], check=True)
    (folder / "r.sqlite-shm").unlink()
    folder.chmod(0o555)
    try:
        code = f"""
from multiadvisor.experiments.store import ResultsStore
try:
    ResultsStore.open_existing({str(path)!r})
except ValueError as error:
    print(error)
"""
        out = _without_file_permissions_override(code)
    finally:
        folder.chmod(0o755)
    assert out.stdout.strip().startswith(f"{path}: in a folder this process cannot write, beside a r.sqlite-wal file "
                                         "that holds its latest writes"), out.stderr


def test_open_existing_requires_the_file(tmp_path):
    with pytest.raises(ValueError, match="no such results database"):
        ResultsStore.open_existing(tmp_path / "missing.db")
    assert not (tmp_path / "missing.db").exists()


def test_ensure_study_is_idempotent_and_rejects_a_changed_definition(store):
    sid = store.ensure_study("fig3", "smoke", "five_rooms", 0, DEFINITION)
    assert store.ensure_study("fig3", "smoke", "five_rooms", 0, dict(DEFINITION)) == sid
    assert store.ensure_study("fig3", "smoke", "five_rooms", 1, DEFINITION) != sid
    with pytest.raises(ValueError, match="different definition.*episodes"):
        store.ensure_study("fig3", "smoke", "five_rooms", 0, {**DEFINITION, "episodes": 6})
    assert [s["definition_json"] for s in store.studies()][0] == DEFINITION
    # what the report checks is not what the runs compute: a new set is kept, the study is the same
    compared = {**DEFINITION, "comparisons": [{"a": "x", "b": "y", "metric": "auc", "primary": True}]}
    assert store.ensure_study("fig3", "smoke", "five_rooms", 0, compared) == sid
    assert store.studies()[0]["definition_json"] == compared
    with pytest.raises(ValueError, match="different definition.*episodes"):
        store.ensure_study("fig3", "smoke", "five_rooms", 0, {**compared, "episodes": 6})
    assert store.ensure_study("fig3", "smoke", "five_rooms", 0, DEFINITION) == sid
    assert store.studies()[0]["definition_json"] == DEFINITION
    nested = {**DEFINITION, "profile": {"episodes": 4, "pool_size": 6}}  # named down to the key that differs
    store.ensure_study("fig5", "smoke", "five_rooms", 0, nested)
    with pytest.raises(ValueError, match=r"different definition \(profile\.episodes: stored 4, given 5\)"):
        store.ensure_study("fig5", "smoke", "five_rooms", 0, {**nested, "profile": {"episodes": 5, "pool_size": 6}})
    # a config is stored as its JSON text: named down to its field, not as two whole texts
    from multiadvisor.learner import BDPIConfig

    configured = {**DEFINITION, "config": BDPIConfig().to_json()}
    store.ensure_study("fig7", "smoke", "five_rooms", 0, configured)
    with pytest.raises(ValueError, match=r"different definition \(config\.backend: stored 'tabular', given 'neural'\)"):
        store.ensure_study("fig7", "smoke", "five_rooms", 0, {**configured, "config": BDPIConfig(backend="neural").to_json()})
    # a list of curves: named down to the entry and key that differ, or by its length
    curves = {**DEFINITION, "curves": [{"n_advisors": 0, "runs": 2}, {"n_advisors": 4, "runs": 2}]}
    store.ensure_study("fig9", "smoke", "five_rooms", 0, curves)
    with pytest.raises(ValueError, match=r"different definition \(curves\[1\]\.runs: stored 2, given 3\)"):
        store.ensure_study("fig9", "smoke", "five_rooms", 0,
                           {**curves, "curves": [{"n_advisors": 0, "runs": 2}, {"n_advisors": 4, "runs": 3}]})
    with pytest.raises(ValueError, match=r"different definition \(curves: stored 2 entries, given 1\)"):
        store.ensure_study("fig9", "smoke", "five_rooms", 0, {**curves, "curves": [{"n_advisors": 0, "runs": 2}]})


def test_round_trip_of_runs_episodes_and_agents(store):
    sid = store.ensure_study("fig5", "smoke", "five_rooms", 0, DEFINITION)
    episodes = make_episodes(5)
    rid = store.record_run(sid, make_run("r0"), episodes, agent_path="agents/r0.npz")
    (run,) = store.runs(sid)
    assert run["id"] == rid and run["config_json"] == {"critics": 8, "gamma": 0.999}
    assert run["advisor_ids_json"] == [1, 2, 3, 4] and run["correction"] is True
    assert run["env_steps"] == int(episodes["length"].sum())  # defaulted from the episodes
    back = store.episodes(rid)
    for f in EPISODE_FIELDS:
        np.testing.assert_array_equal(back[f], episodes[f])
    table = store.episode_table([rid, rid])
    assert table["return"].shape == (2, 5)
    assert store.agents(study_id=sid) == [
        {"run_id": rid, "path": "agents/r0.npz", "member_i": 4, "member_j": 20, "family": "five_rooms"}
    ]
    assert store.completed_run_keys(sid) == {"r0"}
    # correction_fallbacks is optional on input: stored as zeros
    partial = {k: v for k, v in episodes.items() if k != "correction_fallbacks"}
    rid2 = store.record_run(sid, make_run("r1"), partial)
    np.testing.assert_array_equal(store.episodes(rid2)["correction_fallbacks"], np.zeros(5))


def test_duplicate_run_key_is_rejected(store):
    sid = store.ensure_study("fig5", "smoke", "five_rooms", 0, DEFINITION)
    store.record_run(sid, make_run("r0"), make_episodes())
    with pytest.raises(ValueError, match="already recorded"):
        store.record_run(sid, make_run("r0"), make_episodes())
    assert len(store.runs(sid)) == 1


def test_record_run_is_atomic_when_an_episode_insert_fails(tmp_path):
    path = tmp_path / "results.db"
    with ResultsStore(path) as store:
        sid = store.ensure_study("fig5", "smoke", "five_rooms", 0, DEFINITION)
        # A trigger makes the database itself fail half way through the episode rows.
        store._conn.execute(
            "CREATE TRIGGER fail_midway BEFORE INSERT ON episodes WHEN NEW.idx = 3 "
            "BEGIN SELECT RAISE(ABORT, 'disk on fire'); END"
        )
        with pytest.raises(ValueError, match="disk on fire"):
            store.record_run(sid, make_run("r0"), make_episodes(), agent_path="a.npz")
    conn = sqlite3.connect(path)
    for table in ("runs", "episodes", "agents"):
        assert conn.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0] == 0
    conn.close()


def test_invalid_runs_are_refused(store):
    sid = store.ensure_study("fig5", "smoke", "five_rooms", 0, DEFINITION)
    with pytest.raises(ValueError, match="episode rows"):
        store.record_run(sid, make_run("short", n=6), make_episodes(5))
    with pytest.raises(ValueError, match="rho is None exactly"):
        store.record_run(sid, make_run("x", rho=None), make_episodes())
    with pytest.raises(ValueError, match=r"rho must lie in \[0, 1\]"):
        store.record_run(sid, make_run("x", rho=1.5), make_episodes())
    for not_a_number in (True, "0.5"):  # once stored as rho 1.0 and 0.5
        with pytest.raises(TypeError, match="rho must be a number"):
            store.record_run(sid, make_run("x", rho=not_a_number), make_episodes())
    with pytest.raises(ValueError, match="unknown run fields"):
        store.record_run(sid, make_run("x", colour="red"), make_episodes())
    with pytest.raises(ValueError, match="no study"):
        store.record_run(sid + 99, make_run("x"), make_episodes())
    # a failed run may stop early and is kept, with its error, out of the 'done' listing
    store.record_run(sid, make_run("f", n=10, status="failed", error="boom"), make_episodes(2))
    assert store.runs(sid) == [] and store.runs(sid, status="failed")[0]["error"] == "boom"
    assert store.completed_run_keys(sid) == {"f"}
    assert store.discard_failed_runs(sid) == 1 and store.completed_run_keys(sid) == set()


WRITER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from multiadvisor.experiments.store import ResultsStore
    store = ResultsStore(sys.argv[1])
    sid = store.ensure_study("fig3", "smoke", "five_rooms", 0, {"episodes": 3000})
    n = 3000
    for k in range(10_000):
        run = {"run_key": f"r{k}", "kind": "pool", "curve": "no advice", "backend": "tabular",
               "config_json": {}, "seed": k, "member_i": 1, "member_j": 2, "episodes": n,
               "code_version": "test"}
        ones = np.ones(n, dtype=np.int64)
        store.record_run(sid, run, {"return": -ones * 1.0, "length": ones, "env_steps": ones.cumsum(),
                                    "bumps": ones, "fallbacks": ones})
        print(k, flush=True)
    """
)


def test_sigkill_while_writing_leaves_only_complete_runs(tmp_path):
    path = tmp_path / "crash.db"
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, env=env, text=True)
    try:
        for _ in range(5):  # let a few runs commit, then kill it in the middle of the next ones
            assert proc.stdout.readline(), "writer died early"
        time.sleep(0.013)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    with ResultsStore.open_existing(path) as store:
        runs = store.runs(status=None)
        assert len(runs) >= 5
        for run in runs:
            assert len(store.episodes(run["id"])["return"]) == run["episodes"] == 3000


# -- schema migration and provenance ------------------------------------------------------------

PROVENANCE = {"python": "3.11.7", "jax": "0.10.2", "jaxlib": "0.10.2", "numpy": "2.4.6", "platform": "cpu",
              "device": "Some CPU (x86_64)", "device_count": 2, "xla_flags": "--xla_cpu_experimental_ynn_fusion_type=",
              "jax_config_json": {"jax_enable_x64": False}}


def _dump(path: Path) -> dict:
    """Every row of the version-1 tables, for comparing a store before and after migration
    (the task columns by position: schema 3 renamed them from doors_i, doors_j)."""
    conn = sqlite3.connect(path)
    try:
        names = {r[1] for r in conn.execute("PRAGMA table_info(runs)")}
        i, j = ("member_i", "member_j") if "member_i" in names else ("doors_i", "doors_j")
        return {t: conn.execute(f"SELECT * FROM {t} ORDER BY 1, 2").fetchall()
                for t in ("studies", "episodes", "agents")} | {
            "runs": conn.execute(
                f"SELECT id, study_id, run_key, kind, curve, curve_json, backend, config_json, seed, {i}, "
                f"{j}, advisor_ids_json, rho, correction, episodes, code_version, status, error, wall_s, "
                "env_steps, created_at FROM runs ORDER BY id").fetchall()}
    finally:
        conn.close()


def _as_version_2(path: Path) -> None:
    """A version-1 store brought to version 2 as multiadvisor's schema-2 release did (migration 2)."""
    from multiadvisor.experiments.store import _MIGRATIONS

    conn = sqlite3.connect(path, isolation_level=None)
    try:
        conn.execute("BEGIN")
        for statement in _MIGRATIONS[2]:
            conn.execute(statement)
        conn.execute("UPDATE meta SET value = '2' WHERE key = 'schema_version'")
        conn.execute("COMMIT")
    finally:
        conn.close()


def test_the_committed_stores_are_read_without_side_files():
    """A committed store in WAL mode gets -wal and -shm files beside it whenever it is read: they
    are kept in SQLite's rollback-journal mode (byte 18 of the header is 1), and opening one to
    read leaves its folder as it was."""
    import subprocess

    listed = subprocess.run(["git", "ls-files", "*.sqlite"], cwd=REPO, capture_output=True, text=True)
    stores = listed.stdout.split()
    if listed.returncode != 0 or not stores:
        pytest.skip("not a git checkout")
    assert [s for s in stores if (REPO / s).read_bytes()[18] != 1] == []
    folder = REPO / "docs/results/rho-map"
    before = sorted(p.name for p in folder.iterdir())
    with ResultsStore.open_existing(folder / "rho-map.sqlite") as store:
        assert store.runs(status="done")
        assert sorted(p.name for p in folder.iterdir()) == before


@pytest.mark.parametrize("version", [1, 2])
@pytest.mark.parametrize("committed", ["docs/results/paper.sqlite", "docs/results/offices/offices.sqlite"])
def test_older_stores_open_read_only_untouched_and_migrate_on_a_copy(committed, version, tmp_path):
    original = REPO / committed
    if version == 2:
        original = tmp_path / "old" / original.name
        original.parent.mkdir()
        original.write_bytes((REPO / committed).read_bytes())
        _as_version_2(original)
    before = original.read_bytes()
    old_rows = _dump(original)
    with ResultsStore.open_existing(original) as store:  # read as it is, with this schema's names
        assert store.schema_version == version
        runs = store.runs(status=None)
        assert runs and all(r["provenance_id"] is None for r in runs)
        assert [(r["id"], r["member_i"], r["member_j"]) for r in runs] == [(r[0], r[9], r[10]) for r in old_rows["runs"]]
        assert all("doors_i" not in r for r in runs)
        agents = store.agents()
        assert agents and [(a["run_id"], a["member_i"], a["member_j"]) for a in agents] == [
            (a[0], a[2], a[3]) for a in old_rows["agents"] if a[0] in {r["id"] for r in runs if r["status"] == "done"}]
        assert store.provenances() == {}
        read_runs = runs
    assert original.read_bytes() == before

    copy = tmp_path / original.name
    copy.write_bytes(before)
    rows = _dump(copy)
    with ResultsStore(copy) as store:  # opened for writing: migrated in place
        assert store.schema_version == SCHEMA_VERSION == 3
        assert store.runs(status=None) == read_runs  # the same runs as read before the migration
        study = store.studies()[0]["id"]
        store.record_run(study, make_run("after-migration", advisor_ids_json=[], rho=None), make_episodes(),
                         agent_path="agents/after.npz", provenance=PROVENANCE)
    after = _dump(copy)
    assert after["studies"] == rows["studies"] and after["agents"][:-1] == rows["agents"]
    assert after["agents"][-1][1:] == ("agents/after.npz", 4, 20, store_family(copy, study))
    assert after["runs"][:-1] == rows["runs"]
    assert set(rows["episodes"]) <= set(after["episodes"]) and len(after["episodes"]) == len(rows["episodes"]) + 5
    conn = sqlite3.connect(copy)
    meta = dict(conn.execute("SELECT key, value FROM meta"))
    columns = {r[1] for r in conn.execute("PRAGMA table_info(runs)")} | {r[1] for r in conn.execute("PRAGMA table_info(agents)")}
    conn.close()
    assert meta["schema_version"] == str(SCHEMA_VERSION) and "migrated_at" in meta
    assert {"member_i", "member_j"} <= columns and not {"doors_i", "doors_j"} & columns
    with ResultsStore(copy) as store:  # reopening migrates nothing twice
        assert store.runs(status=None)[-1]["provenance_id"] == 1
        assert store.runs(status=None)[-1]["member_i"] == 4
        assert len(store.provenances()) == 1


def store_family(path: Path, study_id: int) -> str:
    conn = sqlite3.connect(path)
    try:
        return conn.execute("SELECT family FROM studies WHERE id = ?", (study_id,)).fetchone()[0]
    finally:
        conn.close()


def test_provenance_is_stored_once_and_read_back(store):
    sid = store.ensure_study("fig5", "smoke", "tabular", 0, DEFINITION)
    store.record_run(sid, make_run("r0"), make_episodes(), provenance=PROVENANCE)
    store.record_run(sid, make_run("r1"), make_episodes(), provenance=dict(PROVENANCE))
    store.record_run(sid, make_run("r2"), make_episodes(), provenance={**PROVENANCE, "jax": "0.11.0"})
    store.record_run(sid, make_run("r3"), make_episodes())
    ids = [r["provenance_id"] for r in store.runs(sid)]
    assert ids == [1, 1, 2, None]
    table = store.provenances()
    assert table[1]["jax_config_json"] == {"jax_enable_x64": False} and table[1]["device_count"] == 2
    assert table[2]["jax"] == "0.11.0" and table[1]["jax"] == "0.10.2"
    with pytest.raises(ValueError, match=r"missing \['jaxlib'\]"):
        store.record_run(sid, make_run("r4"), make_episodes(),
                         provenance={k: v for k, v in PROVENANCE.items() if k != "jaxlib"})
    assert store.completed_run_keys(sid) == {"r0", "r1", "r2", "r3"}


def test_a_store_busy_past_the_timeout_is_retried_with_a_message(tmp_path, monkeypatch, capsys):
    import threading

    from multiadvisor.experiments import store as store_module

    monkeypatch.setattr(store_module, "BUSY_TIMEOUT_S", 0.2)
    path = tmp_path / "busy.db"
    ResultsStore(path).close()
    other = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    other.execute("BEGIN IMMEDIATE")  # another writer holds the lock
    release = threading.Timer(0.9, lambda: other.execute("COMMIT"))
    release.start()
    with ResultsStore(path) as store:
        store.ensure_study("fig5", "smoke", "tabular", 0, DEFINITION)  # waits, retries, then writes
    release.join()
    err = capsys.readouterr().err
    assert "is busy" in err and "trying again (1 of" in err
    # held past every retry: a clear error, nothing written
    monkeypatch.setattr(store_module, "BUSY_RETRIES", 1)
    with ResultsStore(path) as store:
        other.execute("BEGIN IMMEDIATE")
        with pytest.raises(ValueError, match="stayed busy.*nothing was written"):
            store.ensure_study("fig7", "smoke", "tabular", 0, DEFINITION)
        with pytest.raises(ValueError, match="stayed busy"):  # opening for writing waits the same way
            ResultsStore(path)
    other.execute("ROLLBACK")
    other.close()
    with ResultsStore(path) as store:
        assert [s["name"] for s in store.studies()] == ["fig5"]


def test_a_reader_of_a_store_locked_by_another_process_waits_and_says_so(tmp_path, monkeypatch, capsys):
    """A store another connection holds in an exclusive lock is busy, not unreadable: the reader
    says so and tries again, and past its retries the error names the lock."""
    import threading

    from multiadvisor.experiments import store as store_module

    monkeypatch.setattr(store_module, "BUSY_TIMEOUT_S", 0.2)
    path = tmp_path / "locked.db"
    with ResultsStore(path) as store:
        store.ensure_study("fig5", "smoke", "tabular", 0, DEFINITION)
    other = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    other.execute("PRAGMA locking_mode = EXCLUSIVE")
    other.execute("BEGIN EXCLUSIVE")
    monkeypatch.setattr(store_module, "BUSY_RETRIES", 1)
    with pytest.raises(ValueError, match=r"stayed busy \(database is locked\) while reading it.*another process"):
        ResultsStore.open_existing(path)
    assert "is busy" in capsys.readouterr().err
    # the check of the store's folder before it does not wait out a timeout of its own in silence
    monkeypatch.setattr(store_module, "BUSY_TIMEOUT_S", 5.0)
    probe = sqlite3.connect(path.resolve().as_uri() + "?mode=ro", uri=True, timeout=5.0)
    started = time.monotonic()
    assert store_module._unreadable_for_its_folder(probe, path) is False
    assert time.monotonic() - started < 2.0
    probe.close()
    monkeypatch.setattr(store_module, "BUSY_TIMEOUT_S", 0.2)
    monkeypatch.setattr(store_module, "BUSY_RETRIES", 20)
    release = threading.Timer(0.5, lambda: (other.execute("COMMIT"), other.close()))
    release.start()
    with ResultsStore.open_existing(path) as store:  # waits for the lock, then reads
        assert [s["name"] for s in store.studies()] == ["fig5"]
    release.join()
    assert "trying again (1 of 20)" in capsys.readouterr().err


def test_readers_refuse_a_misspelt_filter_and_a_run_the_store_does_not_have(store):
    """A typo in a filter, or a wrong run id, is an error, not a store without such runs."""
    sid = store.ensure_study("s", "quick", "five_rooms", 0, DEFINITION)
    rid = store.record_run(sid, make_run("r0"), make_episodes())
    assert [r["id"] for r in store.runs(kind="advised", status="done")] == [rid]
    with pytest.raises(ValueError, match=r"kind 'nonsense' is not one of 'pool', 'advised', 'growing'"):
        store.runs(kind="nonsense")
    with pytest.raises(ValueError, match=r"status 'finished' is not one of 'done', 'failed'"):
        store.runs(status="finished")
    with pytest.raises(KeyError, match=f"no run with id {rid + 1} in"):
        store.episodes(rid + 1)
    with pytest.raises(KeyError, match=f"no run with id {rid + 7}"):
        store.episode_table([rid, rid + 7])
    with pytest.raises(ValueError, match="n_episodes must be at least 0, got -1"):
        store.episode_table([rid], n_episodes=-1)
    assert store.episode_table([rid])["return"].shape == (1, 5)
