"""The results store: one SQLite file holding studies, runs, per-episode logs, provenance,
advisor entropy and where each trained agent's checkpoint lies (the ``.npz`` files
themselves are written by the runner and the horizon measurement, in ``<store>-agents/``
beside it; the ``agents`` table holds their paths, relative to the store's folder).

The schema is documented in ``docs/results-store.md``. Design points:

- A run and all its episode rows (and its agent row) are written in one transaction, so a
  process killed between or during runs leaves only complete runs behind.
- WAL journal mode lets a report read while a study is still writing; a busy timeout lets
  several writers take turns instead of failing.
- Opening never modifies a file that is not ours: a non-SQLite file, someone else's SQLite
  database, or one written by a newer schema is refused before anything is written.
- JSON columns (``*_json``) go in as Python objects (or already-encoded JSON text) and come
  out as Python objects.
- Older stores are brought up to this schema when opened for writing (``_MIGRATIONS``, in
  one transaction); opened read-only they are read as they are, their rows given this
  schema's column names.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import sqlite3
import sys
import time
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from multiadvisor.learner.config import check_rho
from multiadvisor.learner.episodes import EPISODE_FIELDS

SCHEMA_VERSION = 3
APPLICATION = "multiadvisor"
RUN_KINDS = ("pool", "advised", "growing")
RUN_STATUSES = ("done", "failed")
#: definition fields that say what a study's report checks, not what its runs compute: a
#: resume with other values keeps the runs and stores the new values (a study file's [[compare]])
REPORT_ONLY_KEYS = ("comparisons",)
#: profile fields that say how runs are batched, not what they compute (no number depends on
#: them): a resume with another value computes the same runs (a study file's parallel_agents)
BATCHING_PROFILE_KEYS = ("batch_size",)
#: fields a caller may leave out of ``record_run``'s episodes (stored as zeros)
OPTIONAL_EPISODE_FIELDS = ("correction_fallbacks",)
_EPISODE_COLUMNS = ", ".join(f'"{f}"' for f in EPISODE_FIELDS)
BUSY_TIMEOUT_S = 60.0
#: how often a write that found the store busy past BUSY_TIMEOUT_S tries again before giving up
BUSY_RETRIES = 4
#: where and with what a run was computed (``multiadvisor.experiments.provenance``)
PROVENANCE_FIELDS = ("python", "jax", "jaxlib", "numpy", "platform", "device", "device_count",
                     "xla_flags", "jax_config_json")

_SQLITE_MAGIC = b"SQLite format 3\x00"
_ID_CHUNK = 500  # stays far below SQLite's limit on bound parameters

# The schema of version 1; later versions are reached through _MIGRATIONS, from a new file too.
_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS studies (
    id              INTEGER PRIMARY KEY,
    name            TEXT NOT NULL,
    profile         TEXT NOT NULL,
    family          TEXT NOT NULL,
    seed            INTEGER NOT NULL,
    definition_json TEXT NOT NULL,
    created_at      TEXT NOT NULL,
    UNIQUE (name, profile, family, seed)
);
CREATE TABLE IF NOT EXISTS runs (
    id               INTEGER PRIMARY KEY,
    study_id         INTEGER NOT NULL REFERENCES studies(id) ON DELETE CASCADE,
    run_key          TEXT NOT NULL,
    kind             TEXT NOT NULL CHECK (kind IN ('pool', 'advised', 'growing')),
    curve            TEXT NOT NULL,
    curve_json       TEXT NOT NULL,
    backend          TEXT NOT NULL,
    config_json      TEXT NOT NULL,
    seed             INTEGER NOT NULL,
    doors_i          INTEGER NOT NULL CHECK (doors_i >= 0),
    doors_j          INTEGER NOT NULL CHECK (doors_j >= 0),
    advisor_ids_json TEXT NOT NULL,
    rho              REAL CHECK (rho IS NULL OR (rho >= 0 AND rho <= 1)),
    correction       INTEGER NOT NULL CHECK (correction IN (0, 1)),
    episodes         INTEGER NOT NULL CHECK (episodes >= 0),
    code_version     TEXT NOT NULL,
    status           TEXT NOT NULL CHECK (status IN ('done', 'failed')),
    error            TEXT,
    wall_s           REAL NOT NULL CHECK (wall_s >= 0),
    env_steps        INTEGER NOT NULL CHECK (env_steps >= 0),
    created_at       TEXT NOT NULL,
    UNIQUE (study_id, run_key)
);
CREATE INDEX IF NOT EXISTS runs_by_curve ON runs (study_id, curve);
CREATE TABLE IF NOT EXISTS episodes (
    run_id    INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    idx       INTEGER NOT NULL CHECK (idx >= 0),
    "return"  REAL NOT NULL,
    length    INTEGER NOT NULL CHECK (length >= 0),
    env_steps INTEGER NOT NULL CHECK (env_steps >= 0),
    bumps     INTEGER NOT NULL CHECK (bumps >= 0),
    fallbacks INTEGER NOT NULL CHECK (fallbacks >= 0),
    correction_fallbacks INTEGER NOT NULL DEFAULT 0 CHECK (correction_fallbacks >= 0),
    PRIMARY KEY (run_id, idx)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS agents (
    run_id  INTEGER PRIMARY KEY REFERENCES runs(id) ON DELETE CASCADE,
    path    TEXT NOT NULL,
    doors_i INTEGER NOT NULL,
    doors_j INTEGER NOT NULL,
    family  TEXT NOT NULL
);
"""

# -- advisor entropy (experiments/entropy.py) ------------------------------------------------
# One row per advisor run: over the free cells of its task, quantiles of the smallest action
# probability and of the entropy (bits), and shares of cells whose smallest probability is
# below 1e-6 and 1e-3. Additive: created on every writable open of a store of this schema.
_QUANTILE_NAMES = ("q0", "q5", "q25", "q50", "q75", "q95", "q100")
ADVISOR_ENTROPY_COLUMNS = ("cells", *(f"min_prob_{q}" for q in _QUANTILE_NAMES),
                           *(f"entropy_{q}" for q in _QUANTILE_NAMES),
                           "min_prob_share_below_1e_6", "min_prob_share_below_1e_3")
_ADVISOR_ENTROPY_SCHEMA = (
    "CREATE TABLE IF NOT EXISTS advisor_entropy (\n"
    "    run_id INTEGER PRIMARY KEY REFERENCES runs(id) ON DELETE CASCADE,\n"
    "    cells  INTEGER NOT NULL CHECK (cells > 0),\n"
    + "".join(f"    {c} REAL NOT NULL,\n" for c in ADVISOR_ENTROPY_COLUMNS[1:-1])
    + f"    {ADVISOR_ENTROPY_COLUMNS[-1]} REAL NOT NULL\n)"
)
_INSERT_ENTROPY = (f"INSERT OR REPLACE INTO advisor_entropy ({', '.join(('run_id',) + ADVISOR_ENTROPY_COLUMNS)}) "
                   f"VALUES ({', '.join('?' * (len(ADVISOR_ENTROPY_COLUMNS) + 1))})")


def _entropy_values(row: Mapping[str, Any]) -> list:
    """An advisor-entropy row's values in column order; ValueError unless it has exactly the columns."""
    if set(row) != set(ADVISOR_ENTROPY_COLUMNS):
        raise ValueError(f"an advisor_entropy row needs exactly {ADVISOR_ENTROPY_COLUMNS}; "
                         f"missing {sorted(set(ADVISOR_ENTROPY_COLUMNS) - set(row))}, "
                         f"unknown {sorted(set(row) - set(ADVISOR_ENTROPY_COLUMNS))}")
    return [int(row["cells"])] + [float(row[c]) for c in ADVISOR_ENTROPY_COLUMNS[1:]]
# -- end of advisor entropy ------------------------------------------------------------------

# Columns of `runs` a caller provides, with defaults where one makes sense (None: required).
_RUN_INPUT: dict[str, Any] = {
    "run_key": None,
    "kind": None,
    "curve": None,
    "curve_json": {},
    "backend": None,
    "config_json": None,
    "seed": None,
    "member_i": None,
    "member_j": None,
    "advisor_ids_json": [],
    "rho": None,
    "correction": True,
    "episodes": None,
    "code_version": None,
    "status": "done",
    "error": None,
    "wall_s": 0.0,
    "env_steps": None,  # default: the sum of the episode lengths
}
_REQUIRED_RUN_FIELDS = tuple(
    k for k, default in _RUN_INPUT.items() if default is None and k not in ("rho", "error", "env_steps")
)
_JSON_COLUMNS = ("curve_json", "config_json", "advisor_ids_json", "definition_json", "jax_config_json")


# -- schema migrations ---------------------------------------------------------------------------
# Each entry takes a store from version N - 1 to N. They run in order inside the write
# transaction that opens the store (a new file is created at version 1 first), so a store
# is always at one version, and two processes opening an old store migrate it once.
# Migrations keep every row a store of any older version had: they add tables and columns,
# or rename columns.
_MIGRATIONS: dict[int, tuple[str, ...]] = {
    # 2: provenance of each run (docs/results-store.md); runs recorded before have NULL.
    2: (
        """CREATE TABLE IF NOT EXISTS provenance (
            id              INTEGER PRIMARY KEY,
            python          TEXT NOT NULL,
            jax             TEXT NOT NULL,
            jaxlib          TEXT NOT NULL,
            numpy           TEXT NOT NULL,
            platform        TEXT NOT NULL,
            device          TEXT NOT NULL,
            device_count    INTEGER NOT NULL CHECK (device_count >= 1),
            xla_flags       TEXT NOT NULL,
            jax_config_json TEXT NOT NULL,
            created_at      TEXT NOT NULL,
            UNIQUE (python, jax, jaxlib, numpy, platform, device, device_count, xla_flags, jax_config_json)
        )""",
        "ALTER TABLE runs ADD COLUMN provenance_id INTEGER REFERENCES provenance(id)",
    ),
    # 3: a run's task columns are named for the member they hold (Five Rooms: its door pair;
    # other families: (member, 0)), not for Five Rooms' doors.
    3: tuple(f"ALTER TABLE {table} RENAME COLUMN doors_{c} TO member_{c}" for table in ("runs", "agents") for c in "ij"),
}
#: the task columns' names before schema 3, by their name now (a store read as it is)
_OLD_COLUMN_NAMES = {"member_i": "doors_i", "member_j": "doors_j"}
assert sorted(_MIGRATIONS) == list(range(2, SCHEMA_VERSION + 1)), "one migration per schema version"


def _stored_version(conn: sqlite3.Connection) -> int:
    return int(conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0])


def _migrate(conn: sqlite3.Connection, note: bool = True) -> None:
    """Bring a store of ours up to SCHEMA_VERSION; the caller holds the write transaction.
    ``note``: record when (meta ``migrated_at``), for a store that existed before."""
    version = _stored_version(conn)
    for target in range(version + 1, SCHEMA_VERSION + 1):
        for statement in _MIGRATIONS[target]:
            conn.execute(statement)
    if version < SCHEMA_VERSION:
        conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION),))
    if version < SCHEMA_VERSION and note:
        conn.execute("INSERT OR REPLACE INTO meta (key, value) VALUES ('migrated_at', ?)", (_now(),))


# -- end of schema migrations --------------------------------------------------------------------


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _json_default(value: Any) -> Any:
    # Configs built from dataclasses may carry NumPy scalars, arrays or tuples of them.
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot store {type(value).__name__} as JSON")


def _to_json(value: Any, column: str) -> str:
    if isinstance(value, str):  # already encoded: check it is JSON, store as is
        try:
            json.loads(value)
        except json.JSONDecodeError as error:
            raise ValueError(f"{column} is a string but not valid JSON: {error}") from None
        return value
    return json.dumps(value, sort_keys=True, default=_json_default)


def _json_column(text: Any, column: str, row_id: Any) -> Any:
    """A JSON column's value; this module writes them as JSON, so one that does not parse is
    a damaged store (a DatabaseError naming the column and the row)."""
    try:
        return json.loads(text)
    except (json.JSONDecodeError, TypeError) as error:
        raise sqlite3.DatabaseError(f"column {column} of the row with id {row_id} is not valid JSON ({error}): "
                                    "the store is damaged") from None


def _decode_row(row: sqlite3.Row) -> dict[str, Any]:
    out = dict(row)
    for column in _JSON_COLUMNS:
        if column in out and out[column] is not None:
            out[column] = _json_column(out[column], column, out.get("id"))
    if "correction" in out:
        out["correction"] = bool(out["correction"])
    return out


def _check_header(path: Path) -> None:
    """Refuse a path that is not a (possibly empty) SQLite file, reading it only."""
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, not a results database")
    with open(path, "rb") as handle:
        header = handle.read(len(_SQLITE_MAGIC))
    if header and header != _SQLITE_MAGIC:
        raise ValueError(f"{path}: not an SQLite database (refusing to touch it)")


def _busy(error: sqlite3.Error) -> bool:
    """Whether ``error`` says another connection holds the lock the statement waited for."""
    return isinstance(error, sqlite3.OperationalError) and ("locked" in str(error) or "busy" in str(error))


def _inspect(conn: sqlite3.Connection, path: Path, read_only: bool = False) -> str:
    """'empty' for a database with no tables, 'ours' for a store of this schema; else raise
    (``read_only``: for a reader, whose refusal of another program's database says so)."""
    try:
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not tables:
            return "empty"
        meta = dict(conn.execute("SELECT key, value FROM meta")) if "meta" in tables else {}
    except sqlite3.DatabaseError as error:
        if _busy(error):  # a lock held by another process, not a broken file: the caller waits again
            raise
        raise ValueError(f"{path}: unreadable as an SQLite database ({error})") from None
    if meta.get("application") != APPLICATION:
        raise ValueError(
            f"{path}: an SQLite database, but not a {APPLICATION} results store (no meta "
            f"entry application={APPLICATION!r}); "
            + ("not reading it as one" if read_only else "refusing to modify someone else's database")
        )
    try:
        version = int(meta.get("schema_version", ""))
    except ValueError:
        raise ValueError(f"{path}: results store without a valid schema_version") from None
    if version > SCHEMA_VERSION:
        raise ValueError(
            f"{path}: written by a newer multiadvisor (results schema {version} > "
            f"{SCHEMA_VERSION}); upgrade multiadvisor to use it"
        )
    if version < 1:
        raise ValueError(f"{path}: invalid results schema_version {version}")
    shown = _version_of_tables(conn) if "runs" in tables else version
    if shown != version:  # a hand-edited meta row: reading or migrating it would misread the tables
        raise ValueError(f"{path}: its schema_version says {version}, but its tables are of version {shown} "
                         "(the store was edited or damaged); set the schema_version back, or copy its rows "
                         "into a new store")
    return "ours"


def _version_of_tables(conn: sqlite3.Connection) -> int:
    """The schema version the runs table's columns show: 3 names the task columns member_*, 2
    adds provenance_id, 1 has neither."""
    columns = {r[1] for r in conn.execute("PRAGMA table_info(runs)")}
    return 3 if "member_i" in columns else 2 if "provenance_id" in columns else 1


def _unreadable_for_its_folder(conn: sqlite3.Connection, path: Path) -> bool:
    """True when a read-only connection to a WAL-mode store cannot read it only because the
    store's folder is read-only (SQLite cannot make the ``-shm`` file beside it) and no
    ``-wal`` file holds pages the main file lacks: the file alone is then the whole store,
    read as immutable (``immutable=1``: no locks, no side files). A ``-wal`` file with
    content there is a ValueError: its writes cannot be read without the ``-shm`` file."""
    conn.execute("PRAGMA busy_timeout = 0")  # a lock held elsewhere answers at once: _inspect waits for it, saying so
    try:
        conn.execute("SELECT 1 FROM sqlite_master LIMIT 1").fetchall()
        return False
    except sqlite3.DatabaseError as error:  # a damaged file too: _inspect names it
        # no -shm can be made (CANTOPEN: an empty -wal left there that this process may not open)
        reasons = ("SQLITE_READONLY_DIRECTORY", "SQLITE_READONLY_CANTINIT", "SQLITE_CANTOPEN")
        if getattr(error, "sqlite_errorname", "") not in reasons or os.access(path.absolute().parent, os.W_OK):
            return False
    finally:
        conn.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
    wal = path.with_name(path.name + "-wal")
    if wal.exists() and wal.stat().st_size > 0:
        conn.close()
        raise ValueError(f"{path}: in a folder this process cannot write, beside a {wal.name} file that holds its "
                         "latest writes, which SQLite reads only with a -shm file made there: copy the store and "
                         f"{wal.name} to a folder that can be written")
    return True


class ResultsStore:
    """A results database. ``ResultsStore(path)`` opens it for writing, creating it if missing;
    ``ResultsStore.open_existing(path)`` opens an existing one read-only."""

    def __init__(self, path: str | Path, *, read_only: bool = False) -> None:
        self.path = Path(path)
        self.read_only = read_only
        exists = self.path.exists()
        if read_only and not exists:
            raise ValueError(f"{self.path}: no such results database")
        if exists:
            _check_header(self.path)
            # Inspect through a read-only connection, so a foreign or newer file is not touched.
            probe = self._connect(read_only=True)
            try:
                state = self._when_free(lambda: _inspect(probe, self.path, read_only), "reading it")
            finally:
                probe.close()
            if read_only and state == "empty":
                raise ValueError(f"{self.path}: an empty SQLite database, no results in it")
        else:
            from multiadvisor._paths import check_output_file

            check_output_file(self.path)
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self._conn = self._connect(read_only=read_only)
        if not read_only:
            try:
                self._create_schema()
            except BaseException:
                self._conn.close()
                raise

    @classmethod
    def open_existing(cls, path: str | Path) -> "ResultsStore":
        """Open an existing store read-only (for reports); ValueError if it is missing or not ours."""
        return cls(path, read_only=True)

    def _connect(self, *, read_only: bool) -> sqlite3.Connection:
        if read_only:
            target, uri = self.path.resolve().as_uri() + "?mode=ro", True
        else:
            target, uri = str(self.path), False
        # isolation_level=None: transactions are opened explicitly (BEGIN IMMEDIATE) below.
        try:
            conn = sqlite3.connect(target, uri=uri, timeout=BUSY_TIMEOUT_S, isolation_level=None)
        except sqlite3.Error as error:  # "unable to open database file" names no file
            raise ValueError(f"{self.path}: cannot open the results database ({error})") from None
        if read_only and _unreadable_for_its_folder(conn, self.path):
            conn.close()
            conn = sqlite3.connect(target + "&immutable=1", uri=True, timeout=BUSY_TIMEOUT_S, isolation_level=None)
        conn.row_factory = sqlite3.Row
        conn.execute("PRAGMA foreign_keys = ON")
        return conn

    def _create_schema(self) -> None:
        try:
            self._prepare()
        except sqlite3.OperationalError as error:  # SQLite opens a file it may not write read-only, without a word
            if "readonly" not in str(error):
                raise
            raise ValueError(f"{self.path}: the results store cannot be written ({error}): check the permissions of "
                             "the file and its folder; nothing was computed") from None

    def _prepare(self) -> None:
        """WAL mode, the schema (created or migrated) and a probe that a row can be written."""
        self._when_free(lambda: self._conn.execute("PRAGMA journal_mode = WAL"), "switching it to WAL mode")
        with self._write():
            # Checked again under the write lock: another process may have created it meanwhile.
            created = _inspect(self._conn, self.path) == "empty"
            if created:
                # Statement by statement: executescript() would COMMIT our transaction.
                for statement in _SCHEMA.split(";"):
                    if statement.strip():
                        self._conn.execute(statement)
                self._conn.executemany(
                    "INSERT INTO meta (key, value) VALUES (?, ?)",
                    [
                        ("application", APPLICATION),
                        ("schema_version", "1"),
                        ("created_at", _now()),
                    ],
                )
            _migrate(self._conn, note=not created)
            self._conn.execute(_ADVISOR_ENTROPY_SCHEMA)
            self._check_writable()

    def _check_writable(self) -> None:
        """An OperationalError unless a row can be written: a store opened read-only by SQLite
        begins transactions and fails only at its first write, which for a store that needs
        no migration would come after a study's first batch is computed. The probe rewrites
        one row inside a savepoint and rolls it back."""
        self._conn.execute("SAVEPOINT writable")
        try:
            self._conn.execute("UPDATE meta SET value = value WHERE key = 'application'")
        finally:
            self._conn.execute("ROLLBACK TO writable")
            self._conn.execute("RELEASE writable")

    @property
    def schema_version(self) -> int:
        """The schema of the file (a store opened read-only may be older than SCHEMA_VERSION)."""
        return _stored_version(self._conn)

    def _write(self):
        """A write transaction: BEGIN IMMEDIATE takes the write lock up front (waiting up to the
        busy timeout, then retrying), and ``with conn`` commits, or rolls back on any exception."""
        if self.read_only:
            raise ValueError(f"{self.path}: opened read-only")
        self._when_free(lambda: self._conn.execute("BEGIN IMMEDIATE"), "writing")
        return self._conn

    def _when_free(self, action, doing: str):
        """``action()``, tried again when another connection held the store past the busy
        timeout: a message each time, and a ValueError (no traceback on the command line)
        once BUSY_RETRIES more tries failed. Nothing is written by a try that failed."""
        for attempt in range(BUSY_RETRIES + 1):
            try:
                return action()
            except sqlite3.OperationalError as error:
                if not _busy(error):
                    raise
                if attempt == BUSY_RETRIES:
                    raise ValueError(
                        f"{self.path}: the store stayed busy ({error}) while {doing}, "
                        f"{BUSY_RETRIES + 1} times {BUSY_TIMEOUT_S:g} s: another process holds "
                        "its write lock; nothing was written, try again once it is done"
                    ) from None
                print(f"multiadvisor: {self.path} is busy (another process has held its write lock "
                      f"for {BUSY_TIMEOUT_S:g} s) while {doing}; trying again "
                      f"({attempt + 1} of {BUSY_RETRIES})", file=sys.stderr, flush=True)
                time.sleep(min(1.0, BUSY_TIMEOUT_S))

    # -- studies ---------------------------------------------------------------------------

    def ensure_study(self, name: str, profile: str, family: str, seed: int, definition: dict) -> int:
        """The id of study (name, profile, family, seed), created if missing. A study already
        stored with another definition is an error: its runs would not mean what you think;
        except for the ``REPORT_ONLY_KEYS`` and ``BATCHING_PROFILE_KEYS``, which the stored definition
        takes from ``definition``."""
        definition_json = _to_json(definition, "definition")
        key = (str(name), str(profile), str(family), int(seed))
        with self._write():
            row = self._conn.execute(
                "SELECT id, definition_json FROM studies "
                "WHERE name = ? AND profile = ? AND family = ? AND seed = ?",
                key,
            ).fetchone()
            if row is None:
                cursor = self._conn.execute(
                    "INSERT INTO studies (name, profile, family, seed, definition_json, created_at) "
                    "VALUES (?, ?, ?, ?, ?, ?)",
                    (*key, definition_json, _now()),
                )
                return int(cursor.lastrowid)
        stored, given = _json_column(row["definition_json"], "definition_json", row["id"]), json.loads(definition_json)
        computed = [_computed(d) for d in (stored, given)]
        if computed[0] != computed[1]:
            raise ValueError(
                f"{self.path}: study {name!r} (profile={profile!r}, family={family!r}, seed={seed}) "
                f"is already stored with a different definition ({_describe_difference(*computed)}); "
                "use another results file, profile or seed, or restore the stored definition"
            )
        if stored != given:  # only what the report checks changed: the runs stand, the latest set is kept
            with self._write():
                self._conn.execute("UPDATE studies SET definition_json = ? WHERE id = ?", (definition_json, row["id"]))
        return int(row["id"])

    def studies(self) -> list[dict[str, Any]]:
        """All studies, oldest first, with ``definition_json`` decoded."""
        rows = self._conn.execute("SELECT * FROM studies ORDER BY id").fetchall()
        return [_decode_row(r) for r in rows]

    # -- runs ------------------------------------------------------------------------------

    def completed_run_keys(self, study_id: int) -> set[str]:
        """Keys of every run recorded in a study, done or failed: a failed run is a result (it
        carries its error), not a gap to refill silently; see ``discard_failed_runs``."""
        rows = self._conn.execute("SELECT run_key FROM runs WHERE study_id = ?", (int(study_id),))
        return {r[0] for r in rows}

    def record_run(
        self,
        study_id: int,
        run: Mapping[str, Any],
        episodes: Mapping[str, Any],
        agent_path: str | Path | None = None,
        provenance: Mapping[str, Any] | None = None,
        advisor_entropy: Mapping[str, Any] | None = None,
    ) -> int:
        """Write one run, its episode rows and (optionally) the path of its agent checkpoint and
        its advisor-entropy row (``record_advisor_entropy``'s) in one transaction, returning the
        run id. ``run`` holds the columns of ``runs`` (see the docs);
        ``episodes`` maps each of EPISODE_FIELDS to a 1-D array, one entry per episode
        (``correction_fallbacks`` may be left out: zeros). ``provenance`` holds the
        PROVENANCE_FIELDS of where it was computed (``provenance.current()``); None: unknown."""
        values = _run_values(run)
        rows = _episode_rows(episodes, values)
        entropy = None if advisor_entropy is None else _entropy_values(advisor_entropy)
        prov = _provenance_values(provenance) if provenance is not None else None
        if values["status"] == "done" and len(rows) != values["episodes"]:
            raise ValueError(
                f"run {values['run_key']!r}: {len(rows)} episode rows for a done run that "
                f"declares episodes={values['episodes']}"
            )
        if values["env_steps"] is None:
            values["env_steps"] = int(sum(r[1] for r in rows))
        columns = list(values) + ["study_id", "created_at"]
        params = list(values.values()) + [int(study_id), _now()]
        try:
            with self._write():
                study = self._conn.execute(
                    "SELECT family FROM studies WHERE id = ?", (int(study_id),)
                ).fetchone()
                if study is None:
                    raise ValueError(f"{self.path}: no study with id {study_id}")
                if self._conn.execute(
                    "SELECT 1 FROM runs WHERE study_id = ? AND run_key = ?",
                    (int(study_id), values["run_key"]),
                ).fetchone():
                    raise ValueError(
                        f"{self.path}: run {values['run_key']!r} is already recorded in study "
                        f"{study_id}; a run key is recorded once"
                    )
                if prov is not None:
                    columns, params = columns + ["provenance_id"], params + [self._provenance_id(prov)]
                cursor = self._conn.execute(
                    f"INSERT INTO runs ({', '.join(columns)}) VALUES ({', '.join('?' * len(columns))})",
                    params,
                )
                run_id = int(cursor.lastrowid)
                self._conn.executemany(
                    f"INSERT INTO episodes (run_id, idx, {_EPISODE_COLUMNS}) "
                    f"VALUES (?, ?{', ?' * len(EPISODE_FIELDS)})",
                    ((run_id, idx, *row) for idx, row in enumerate(rows)),
                )
                if agent_path is not None:
                    self._conn.execute(
                        "INSERT INTO agents (run_id, path, member_i, member_j, family) VALUES (?, ?, ?, ?, ?)",
                        (run_id, str(agent_path), values["member_i"], values["member_j"], study["family"]),
                    )
                if entropy is not None:
                    self._conn.execute(_INSERT_ENTROPY, [run_id, *entropy])
        except sqlite3.IntegrityError as error:
            raise ValueError(f"{self.path}: could not record run {values['run_key']!r}: {error}") from None
        return run_id

    def _provenance_id(self, values: Mapping[str, Any]) -> int:
        """The id of this provenance row, inserted if new (inside the caller's transaction)."""
        marks = " AND ".join(f"{f} = ?" for f in PROVENANCE_FIELDS)
        key = [values[f] for f in PROVENANCE_FIELDS]
        row = self._conn.execute(f"SELECT id FROM provenance WHERE {marks}", key).fetchone()
        if row is not None:
            return int(row[0])
        cursor = self._conn.execute(
            f"INSERT INTO provenance ({', '.join(PROVENANCE_FIELDS)}, created_at) "
            f"VALUES ({', '.join('?' * len(PROVENANCE_FIELDS))}, ?)",
            key + [_now()],
        )
        return int(cursor.lastrowid)

    def provenances(self) -> dict[int, dict[str, Any]]:
        """Every provenance row by id, ``jax_config_json`` decoded ({} in a store older than
        provenance, whose runs are all of unknown provenance)."""
        if self.schema_version < 2:
            return {}
        rows = self._conn.execute("SELECT * FROM provenance ORDER BY id").fetchall()
        return {int(r["id"]): _decode_row(r) for r in rows}

    def discard_failed_runs(self, study_id: int) -> int:
        """Delete a study's failed runs (and their rows) so they can be run again; returns how many."""
        with self._write():
            cursor = self._conn.execute(
                "DELETE FROM runs WHERE study_id = ? AND status = 'failed'", (int(study_id),)
            )
            return int(cursor.rowcount)

    def runs(
        self, study_id: int | None = None, kind: str | None = None, status: str | None = "done"
    ) -> list[dict[str, Any]]:
        """Runs in id order, filtered by study, kind and status (None: any), JSON columns decoded.
        A kind outside ``RUN_KINDS`` or a status outside ``RUN_STATUSES`` is a ValueError (a
        misspelt filter would otherwise read as a store without such runs)."""
        for name, value, known in (("kind", kind, RUN_KINDS), ("status", status, RUN_STATUSES)):
            if value is not None and value not in known:
                raise ValueError(f"{name} {value!r} is not one of {', '.join(map(repr, known))} (or None: any)")
        clauses, params = [], []
        for column, value in (("study_id", study_id), ("kind", kind), ("status", status)):
            if value is not None:
                clauses.append(f"{column} = ?")
                params.append(value)
        where = f" WHERE {' AND '.join(clauses)}" if clauses else ""
        rows = self._conn.execute(f"SELECT * FROM runs{where} ORDER BY id", params).fetchall()
        runs = [self._current_names(_decode_row(r)) for r in rows]
        for run in runs:  # a store read as it is, older than provenance: unknown
            run.setdefault("provenance_id", None)
        return runs

    def _current_names(self, row: dict[str, Any]) -> dict[str, Any]:
        """A row of ``runs`` or ``agents`` with this schema's column names (a store older than
        schema 3, read as it is, names the task columns ``doors_i``, ``doors_j``)."""
        for name, old in _OLD_COLUMN_NAMES.items():
            if old in row:
                row[name] = row.pop(old)
        return row

    # -- episodes and agents ----------------------------------------------------------------

    def episodes(self, run_id: int) -> dict[str, np.ndarray]:
        """One run's episode log: each of EPISODE_FIELDS as a 1-D array ordered by episode
        (empty for a failed run); KeyError for a run id the store does not have."""
        self._episode_counts([int(run_id)])  # a KeyError for an id that is no run
        rows = self._conn.execute(
            f"SELECT {_EPISODE_COLUMNS} FROM episodes WHERE run_id = ? ORDER BY idx",
            (int(run_id),),
        ).fetchall()
        return _columns(rows, len(rows))

    def _episode_counts(self, ids: list[int]) -> dict[int, int]:
        """Run id -> its number of episode rows (0 for a failed run), for every id of ``ids``;
        KeyError naming the ids that are no run of this store."""
        counts: dict[int, int] = {}
        for start in range(0, len(ids), _ID_CHUNK):
            chunk = ids[start : start + _ID_CHUNK]
            counts.update(self._conn.execute(
                f"SELECT runs.id, COUNT(episodes.run_id) FROM runs LEFT JOIN episodes ON episodes.run_id = runs.id "
                f"WHERE runs.id IN ({', '.join('?' * len(chunk))}) GROUP BY runs.id", chunk).fetchall())
        unknown = sorted(set(ids) - set(counts))
        if unknown:
            raise KeyError(f"no run with id {', '.join(map(str, unknown[:5]))}{' ...' if len(unknown) > 5 else ''} "
                           f"in {self.path}")
        return counts

    def episode_table(self, run_ids: Iterable[int], n_episodes: int | None = None) -> dict[str, np.ndarray]:
        """Several runs' logs as (runs, episodes) arrays, rows in the order of ``run_ids``.
        All runs must have the same number of episodes, or at least ``n_episodes`` of which the
        first ``n_episodes`` are taken."""
        ids = [int(r) for r in run_ids]
        if n_episodes is not None and n_episodes < 0:
            raise ValueError(f"n_episodes must be at least 0, got {n_episodes}")
        counts = self._episode_counts(ids)
        lengths = {counts[r] for r in ids}
        width = n_episodes if n_episodes is not None else (lengths.pop() if len(lengths) == 1 else None)
        if width is None:
            raise ValueError(f"runs have different episode counts {sorted(lengths)}; pass n_episodes")
        short = [r for r in ids if counts[r] < width]
        if short:
            raise ValueError(f"runs {short} have fewer than {width} episodes")
        table = {
            f: np.empty((len(ids), width), dtype=np.float64 if f == "return" else np.int64)
            for f in EPISODE_FIELDS
        }
        for row_index, run_id in enumerate(ids):
            rows = self._conn.execute(
                f"SELECT {_EPISODE_COLUMNS} FROM episodes WHERE run_id = ? AND idx < ? ORDER BY idx",
                (run_id, width),
            ).fetchall()
            for field, column in _columns(rows, width).items():
                table[field][row_index] = column
        return table

    def record_advisor_entropy(self, run_id: int, row: Mapping[str, Any]) -> None:
        """Store (or replace) a run's advisor-entropy row: ADVISOR_ENTROPY_COLUMNS, all given."""
        values = _entropy_values(row)
        try:
            with self._write():
                self._conn.execute(_INSERT_ENTROPY, [int(run_id), *values])
        except sqlite3.IntegrityError as error:
            raise ValueError(f"{self.path}: could not record the advisor entropy of run {run_id}: {error}") from None

    def advisor_entropy(self) -> list[dict[str, Any]]:
        """Every advisor-entropy row, by run id ([] for a store written before the table existed)."""
        if not self._conn.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'advisor_entropy'").fetchone():
            return []
        return [dict(r) for r in self._conn.execute("SELECT * FROM advisor_entropy ORDER BY run_id")]

    def agents(self, study_id: int | None = None, family: str | None = None) -> list[dict[str, Any]]:
        """Where the agent checkpoints of done runs lie (run_id, path, member_i, member_j, family), by run id."""
        clauses, params = ["r.status = 'done'"], []
        if study_id is not None:
            clauses.append("r.study_id = ?")
            params.append(int(study_id))
        if family is not None:
            clauses.append("a.family = ?")
            params.append(family)
        rows = self._conn.execute(
            "SELECT a.* FROM agents a JOIN runs r ON r.id = a.run_id "
            f"WHERE {' AND '.join(clauses)} ORDER BY a.run_id",
            params,
        ).fetchall()
        return [self._current_names(dict(r)) for r in rows]

    # -- lifetime ---------------------------------------------------------------------------

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> "ResultsStore":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _differing(stored: Any, given: Any, prefix: str = "") -> list[str]:
    """Where two definitions differ, down to the innermost keys of nested objects (a
    profile's episode count, not the whole profile), the entries of lists of equal length (a
    curve's run count, not every curve), and objects written as JSON text (a ``BDPIConfig``'s)."""
    stored, given = _object_of(stored), _object_of(given)
    if isinstance(stored, dict) and isinstance(given, dict):
        parts = []
        for k in sorted(set(stored) | set(given)):
            a, b = stored.get(k, "<absent>"), given.get(k, "<absent>")
            if a != b:
                parts += _differing(a, b, f"{prefix}{k}.")
        return parts
    where = prefix[:-1] + ": " if prefix else ""
    if isinstance(stored, list) and isinstance(given, list):  # a study's curves: the entry that differs
        if len(stored) != len(given):
            return [f"{where}stored {len(stored)} entries, given {len(given)}"]
        return [part for k, (a, b) in enumerate(zip(stored, given)) if a != b
                for part in _differing(a, b, f"{prefix[:-1]}[{k}].")]
    return [f"{where}stored {stored!r}, given {given!r}"]


def _object_of(value: Any) -> Any:
    """``value``, or the JSON object it writes when it is the text of one."""
    if isinstance(value, str) and value.startswith("{"):
        try:
            decoded = json.loads(value)
        except ValueError:
            return value
        return decoded if isinstance(decoded, dict) else value
    return value


def _computed(definition: dict) -> dict:
    """What of a study's definition its runs compute: without ``REPORT_ONLY_KEYS`` and the
    profile's ``BATCHING_PROFILE_KEYS``."""
    kept = {k: v for k, v in definition.items() if k not in REPORT_ONLY_KEYS}
    if isinstance(kept.get("profile"), dict):
        kept["profile"] = {k: v for k, v in kept["profile"].items() if k not in BATCHING_PROFILE_KEYS}
    return kept


def _describe_difference(stored: Any, given: Any) -> str:
    parts = _differing(stored, given) or [f"equal values written otherwise: stored {stored!r:.200}, given {given!r:.200}"]
    return "; ".join(parts[:5]) + (f"; and {len(parts) - 5} more" if len(parts) > 5 else "")


def _as_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or value is None or float(value) != int(value):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    return int(value)


def _run_values(run: Mapping[str, Any]) -> dict[str, Any]:
    """Validate a run dict and turn it into plain SQLite values, in column order."""
    unknown = sorted(set(run) - set(_RUN_INPUT))
    if unknown:
        raise ValueError(f"unknown run fields {unknown}; known: {sorted(_RUN_INPUT)}")
    missing = sorted(k for k in _REQUIRED_RUN_FIELDS if run.get(k) is None)
    if missing:
        raise ValueError(f"run is missing required fields {missing}")
    values = {k: run.get(k, default) for k, default in _RUN_INPUT.items()}
    if values["kind"] not in RUN_KINDS:
        raise ValueError(f"run kind must be one of {RUN_KINDS}, got {values['kind']!r}")
    if values["status"] not in RUN_STATUSES:
        raise ValueError(f"run status must be one of {RUN_STATUSES}, got {values['status']!r}")
    for name in ("seed", "member_i", "member_j", "episodes"):
        values[name] = _as_int(values[name], name)
    if values["env_steps"] is not None:
        values["env_steps"] = _as_int(values["env_steps"], "env_steps")
    advisors = values["advisor_ids_json"]
    if isinstance(advisors, str):
        advisors = json.loads(advisors)
    advisors = [_as_int(a, "advisor id") for a in advisors]
    if values["rho"] is not None:
        values["rho"] = check_rho(values["rho"])
    # rho NULL means "no advice": it and an empty advisor list go together.
    if (values["rho"] is None) != (len(advisors) == 0):
        raise ValueError(
            f"run {values['run_key']!r}: rho={values['rho']} with {len(advisors)} advisors; "
            "rho is None exactly when the run has no advisors"
        )
    values["advisor_ids_json"] = advisors
    values["correction"] = int(bool(values["correction"]))
    values["wall_s"] = float(values["wall_s"])
    for name in ("run_key", "curve", "backend", "code_version"):
        values[name] = str(values[name])
    if values["error"] is not None:
        values["error"] = str(values["error"])
    for column in ("curve_json", "config_json", "advisor_ids_json"):
        values[column] = _to_json(values[column], column)
    return values


def _provenance_values(provenance: Mapping[str, Any]) -> dict[str, Any]:
    missing = [f for f in PROVENANCE_FIELDS if provenance.get(f) is None]
    extra = sorted(set(provenance) - set(PROVENANCE_FIELDS))
    if missing or extra:
        raise ValueError(f"provenance needs the fields {PROVENANCE_FIELDS}; missing {missing}, unknown {extra}")
    values = {f: str(provenance[f]) for f in PROVENANCE_FIELDS}
    values["device_count"] = _as_int(provenance["device_count"], "device_count")
    values["jax_config_json"] = _to_json(provenance["jax_config_json"], "jax_config_json")
    return values


def _episode_rows(episodes: Mapping[str, Any], values: Mapping[str, Any]) -> list[tuple]:
    missing = [f for f in EPISODE_FIELDS if f not in episodes and f not in OPTIONAL_EPISODE_FIELDS]
    extra = sorted(set(episodes) - set(EPISODE_FIELDS))
    if missing or extra:
        raise ValueError(f"episodes need the fields {EPISODE_FIELDS}; missing {missing}, unknown {extra}")
    arrays = {f: np.asarray(episodes[f]).reshape(-1) for f in EPISODE_FIELDS if f in episodes}
    for field in OPTIONAL_EPISODE_FIELDS:
        arrays.setdefault(field, np.zeros(arrays["return"].size, dtype=np.int64))
    sizes = {f: a.size for f, a in arrays.items()}
    if len(set(sizes.values())) != 1:
        raise ValueError(f"episode fields have different lengths {sizes}")
    returns = arrays["return"].astype(np.float64)
    if not np.all(np.isfinite(returns)):
        raise ValueError(f"run {values['run_key']!r}: non-finite episode returns")
    columns = [returns.tolist()]
    for field in EPISODE_FIELDS[1:]:
        column = arrays[field]
        as_int = column.astype(np.int64)
        if column.size and not np.array_equal(as_int, column):
            raise ValueError(f"episode field {field!r} must hold integers")
        columns.append(as_int.tolist())
    return list(zip(*columns))


def _columns(rows: list, width: int) -> dict[str, np.ndarray]:
    data = np.asarray(rows, dtype=np.float64).reshape(width, len(EPISODE_FIELDS))
    return {
        f: data[:, k].copy() if f == "return" else data[:, k].astype(np.int64)
        for k, f in enumerate(EPISODE_FIELDS)
    }
