"""The records' database: one SQLite file, one transaction per event, the schema, and the host's counters.

Every event is written in its own transaction in WAL mode with synchronous=FULL before the host
acts on it; rows are only ever added or completed, never deleted. The parts of the records
(trays, jobs, the event log, the statistics) build on this.
"""

from __future__ import annotations

import re
import sqlite3
import threading
from collections.abc import Sequence
from contextlib import contextmanager
from pathlib import Path

from core.errors import UserError

SCHEMA_VERSION = 1

SCHEMA = """
CREATE TABLE IF NOT EXISTS host_state (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS trays (
    id INTEGER PRIMARY KEY,
    spec TEXT NOT NULL,
    rows INTEGER NOT NULL,
    cols INTEGER NOT NULL,
    capture_seq INTEGER,
    captured_t_s REAL NOT NULL,
    finished_t_s REAL,
    status TEXT NOT NULL DEFAULT 'open',
    close_reason TEXT,
    method TEXT,
    path_order TEXT,
    moisture_pct REAL,
    rounds INTEGER NOT NULL DEFAULT 0,
    failed_cells INTEGER,
    not_culled INTEGER,
    replant_failed INTEGER,
    final_failed_cells INTEGER,
    final_not_culled INTEGER,
    final_replant_failed INTEGER,
    culled INTEGER,
    replanted INTEGER,
    flagged INTEGER,
    cycle_s_mean REAL,
    work_s REAL,
    verify_s REAL,
    breakage_pct REAL,
    survival_alive INTEGER,
    survival_by TEXT,
    survival_t_s REAL,
    cells_unworked TEXT,
    recovery TEXT
);
CREATE INDEX IF NOT EXISTS trays_by_time ON trays (captured_t_s);
CREATE TABLE IF NOT EXISTS images (
    id INTEGER PRIMARY KEY,
    tray_id INTEGER NOT NULL REFERENCES trays (id),
    round INTEGER NOT NULL,
    purpose TEXT NOT NULL,
    path TEXT NOT NULL,
    t_s REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS cells (
    tray_id INTEGER NOT NULL REFERENCES trays (id),
    round INTEGER NOT NULL,
    idx INTEGER NOT NULL,
    row INTEGER NOT NULL,
    col INTEGER NOT NULL,
    cls TEXT,
    confidence REAL,
    p_empty REAL,
    p_weak REAL,
    p_healthy REAL,
    leaf_area_mm2 REAL,
    leaf_area_px REAL,
    unsure INTEGER NOT NULL DEFAULT 0,
    action TEXT NOT NULL,
    reason TEXT NOT NULL DEFAULT '',
    outcome TEXT,
    PRIMARY KEY (tray_id, round, idx)
);
CREATE TABLE IF NOT EXISTS jobs (
    id INTEGER PRIMARY KEY,
    tray_id INTEGER NOT NULL REFERENCES trays (id),
    round INTEGER NOT NULL,
    job_id INTEGER NOT NULL,
    command_seq INTEGER,
    cells TEXT NOT NULL,
    status TEXT NOT NULL,
    result TEXT,
    staged_t_s REAL NOT NULL,
    accepted_t_s REAL,
    finished_t_s REAL,
    plc_s REAL,
    parameters TEXT,
    UNIQUE (tray_id, round)
);
CREATE TABLE IF NOT EXISTS operations (
    id INTEGER PRIMARY KEY,
    job_row INTEGER NOT NULL REFERENCES jobs (id),
    tray_id INTEGER NOT NULL REFERENCES trays (id),
    round INTEGER NOT NULL,
    idx INTEGER NOT NULL,
    position INTEGER NOT NULL,
    cull_ok INTEGER,
    replant_ok INTEGER,
    cycle_s REAL,
    steps TEXT NOT NULL DEFAULT '{}',
    t_s REAL NOT NULL,
    UNIQUE (job_row, idx)
);
CREATE TABLE IF NOT EXISTS alarms (
    id INTEGER PRIMARY KEY,
    source TEXT NOT NULL,
    code INTEGER NOT NULL,
    name TEXT NOT NULL,
    text TEXT NOT NULL,
    raised_t_s REAL NOT NULL,
    acknowledged_t_s REAL,
    acknowledged_by TEXT,
    cleared_t_s REAL
);
CREATE TABLE IF NOT EXISTS parameter_changes (
    id INTEGER PRIMARY KEY,
    t_s REAL NOT NULL,
    user TEXT NOT NULL,
    name TEXT NOT NULL,
    old TEXT,
    new TEXT
);
CREATE TABLE IF NOT EXISTS commands (
    id INTEGER PRIMARY KEY,
    t_s REAL NOT NULL,
    user TEXT NOT NULL,
    name TEXT NOT NULL,
    args TEXT NOT NULL,
    ok INTEGER NOT NULL,
    result TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS entries (
    id INTEGER PRIMARY KEY,
    t_s REAL NOT NULL,
    user TEXT NOT NULL,
    tray_id INTEGER NOT NULL REFERENCES trays (id),
    what TEXT NOT NULL,
    value TEXT NOT NULL
);
"""

# Columns added after schema 1 (issue 14): a database written by an older host gets them on opening, empty.
ADDED_COLUMNS = {
    "trays": {"cells_unworked": "TEXT", "recovery": "TEXT"},  # JSON list of cells an interrupted job left; what the host did
    "jobs": {"parameters": "TEXT"},  # JSON: the PLC's working parameters the job ran with
}


class RecordsError(UserError):
    """A request the records cannot honour (unknown tray, bad survival count, unreadable database)."""


class RecordsDb:
    """One SQLite database; thread-safe (the host loop and the dashboard's threads share it)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if str(path) != ":memory:":
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise RecordsError(f"records {self.path}: cannot create the folder: {exc.strerror}") from None
        self._lock = threading.RLock()
        try:
            self._db = sqlite3.connect(str(path), check_same_thread=False, isolation_level=None, timeout=10.0)
            self._db.row_factory = sqlite3.Row
            self._db.execute("PRAGMA journal_mode=WAL")
            # FULL: a committed event survives a power cut too, not only a killed process.
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.execute("PRAGMA foreign_keys=ON")
            # a database already of this schema is opened by reads alone: a second process (the dashboard, an
            # export) opening it while the host writes must not wait for the write lock, which a busy writer can
            # hold past the busy timeout ("database is locked")
            if not _schema_current(self._db):
                with self._transaction() as db:
                    _create(db, SCHEMA)
                    _add_columns(db, ADDED_COLUMNS)
                    db.execute(
                        "INSERT OR IGNORE INTO host_state (key, value) VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),)
                    )
        except sqlite3.DatabaseError as exc:
            raise RecordsError(f"records {self.path}: not a usable SQLite database ({exc})") from None

    def close(self) -> None:
        with self._lock:
            self._db.close()

    @contextmanager
    def _transaction(self):
        """One event = one transaction: all of it is on disk, or none of it."""
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield _Cursor(self._db)
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    def _query(self, sql: str, params: Sequence = ()) -> list[dict]:
        with self._lock:
            return [dict(row) for row in self._db.execute(sql, params).fetchall()]

    # --- tables other host modules keep in this file (reviews, corrections, models: host/review_hold.py, ...) ----
    def add_tables(self, name: str, version: int, schema: str) -> None:
        """Create a module's own tables on this connection and note their version (host_state 'schema.NAME')."""
        with self._transaction() as db:
            _create(db, schema)
            db.execute("INSERT OR IGNORE INTO host_state (key, value) VALUES (?, ?)", (f"schema.{name}", str(version)))

    def transaction(self):
        """One event in such a module's tables: the same one-transaction rule as the records' own."""
        return self._transaction()

    def query(self, sql: str, params: Sequence = ()) -> list[dict]:
        """Rows of such a module's tables, as dicts (the records' own tables have their frozen rows)."""
        return self._query(sql, params)

    def _require_tray(self, db, tray_id: int) -> dict:
        row = db.execute("SELECT * FROM trays WHERE id = ?", (tray_id,)).fetchone()
        if row is None:
            raise RecordsError(f"no tray {tray_id} in the records")
        return dict(row)

    # --- host state (sequence numbers, job ids) ---------------------------------------------
    def get_state(self, key: str, default: str | None = None) -> str | None:
        rows = self._query("SELECT value FROM host_state WHERE key = ?", (key,))
        return rows[0]["value"] if rows else default

    def set_state(self, key: str, value) -> None:
        with self._transaction() as db:
            db.execute("INSERT OR REPLACE INTO host_state (key, value) VALUES (?, ?)", (key, str(value)))

    def next_counter(self, key: str, *, at_least: int = 1, modulo: int = 65536) -> int:
        """A number never handed out before (job ids, command sequence numbers), kept across restarts.

        It wraps at `modulo` (16-bit registers) and skips 0, which the PLC reads as 'none'."""
        with self._transaction() as db:
            row = db.execute("SELECT value FROM host_state WHERE key = ?", (key,)).fetchone()
            value = int(row["value"]) + 1 if row else 1
            value = max(value, at_least)
            value = value % modulo or 1
            db.execute("INSERT OR REPLACE INTO host_state (key, value) VALUES (?, ?)", (key, str(value)))
        return value

def _add_columns(db, columns: dict[str, dict[str, str]]) -> None:
    for table, added in columns.items():
        have = _columns(db, table)
        for name, kind in added.items():
            if name not in have:
                db.execute(f"ALTER TABLE {table} ADD COLUMN {name} {kind}")


_SCHEMA_OBJECTS = frozenset(re.findall(r"CREATE (?:UNIQUE )?(?:TABLE|INDEX) IF NOT EXISTS (\w+)", SCHEMA))


def _schema_current(db) -> bool:
    """Whether every table, index and added column of this schema is there, and the schema version recorded."""
    have = {row[0] for row in db.execute("SELECT name FROM sqlite_master").fetchall()}
    if not _SCHEMA_OBJECTS <= have:
        return False
    for table, added in ADDED_COLUMNS.items():
        if not set(added) <= _columns(db, table):
            return False
    return db.execute("SELECT 1 FROM host_state WHERE key = 'schema_version'").fetchone() is not None


def _columns(db, table: str) -> set[str]:
    return {row[1] for row in db.execute(f"PRAGMA table_info({table})").fetchall()}


def _create(db, schema: str) -> None:
    for statement in schema.split(";"):
        if statement.strip():
            db.execute(statement)


class _Cursor:
    """The connection inside a transaction (keeps `_transaction` users from committing by accident)."""

    def __init__(self, db: sqlite3.Connection):
        self._db = db

    def execute(self, sql: str, params: Sequence = ()):
        return self._db.execute(sql, params)

    def executemany(self, sql: str, rows: Sequence[Sequence]):
        return self._db.executemany(sql, rows)



def _period(start_t_s: float | None, end_t_s: float | None) -> tuple[float, float]:
    return (float("-inf") if start_t_s is None else start_t_s, float("inf") if end_t_s is None else end_t_s)

