"""The host's records: trays, cells per round, jobs, operations, alarms, parameter changes.

A nursery judges the machine by these records (the paper's Q1, Q2, Q, H, M per tray and
over a season), and a host may be killed at any moment, so every event is written in its own
SQLite transaction in WAL mode with synchronous=FULL before the host acts on it: a job is
recorded as staged before its start command goes out, and a restarted host finds it there.
Rows are only ever added or completed, never deleted. SQLite comes with Python and needs no
server; the file can be read by other tools (and by the dashboard process) while the host
writes.
"""

from __future__ import annotations

import csv
import io
import json
import sqlite3
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from core import metrics
from core.config import CLASSES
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
    survival_t_s REAL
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

# What a cell's outcome can be after a round (None while the job has not reached it).
OUTCOMES = ("ok", "not_culled", "replant_failed", "skipped")


class RecordsError(UserError):
    """A request the records cannot honour (unknown tray, bad survival count, unreadable database)."""


@dataclass(frozen=True)
class CellRecord:
    """One cell's classification and the host's decision for it in one round."""

    idx: int
    row: int
    col: int
    cls: str | None
    confidence: float | None
    probabilities: Mapping[str, float]
    leaf_area_mm2: float | None
    leaf_area_px: float | None
    unsure: bool
    action: str  # "cull" | "keep"
    reason: str = ""


@dataclass(frozen=True)
class TraySummary:
    """What a tray's job and its verification achieved, by the paper's counts."""

    first_pass: metrics.CullCounts
    final: metrics.CullCounts
    culled: int
    replanted: int
    flagged: int
    rounds: int
    cycle_s_mean: float | None
    work_s: float | None
    verify_s: float | None
    breakage_pct: float | None = None
    extra: dict = field(default_factory=dict)


class Records:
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
            with self._transaction() as db:
                for statement in SCHEMA.split(";"):
                    if statement.strip():
                        db.execute(statement)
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

    # --- trays ------------------------------------------------------------------------------
    def new_tray(
        self,
        *,
        spec_name: str,
        rows: int,
        cols: int,
        capture_seq: int | None,
        captured_t_s: float,
        method: str,
        path_order: str,
        moisture_pct: float | None = None,
        image_path: str | None = None,
    ) -> int:
        with self._transaction() as db:
            cur = db.execute(
                "INSERT INTO trays (spec, rows, cols, capture_seq, captured_t_s, method, path_order, moisture_pct)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (spec_name, rows, cols, capture_seq, captured_t_s, method, path_order, moisture_pct),
            )
            tray_id = cur.lastrowid
            if image_path:
                db.execute(
                    "INSERT INTO images (tray_id, round, purpose, path, t_s) VALUES (?, 0, 'capture', ?, ?)",
                    (tray_id, image_path, captured_t_s),
                )
        return tray_id

    def tray(self, tray_id: int) -> dict:
        rows = self._query("SELECT * FROM trays WHERE id = ?", (tray_id,))
        if not rows:
            raise RecordsError(f"no tray {tray_id} in the records")
        return rows[0]

    def recent_trays(self, limit: int = 64) -> list[dict]:
        return self._query("SELECT * FROM trays ORDER BY id DESC LIMIT ?", (limit,))

    def open_trays(self) -> list[dict]:
        """Trays whose work was not finished or closed: a restarted host resumes or closes these."""
        return self._query("SELECT * FROM trays WHERE status = 'open' ORDER BY id")

    def record_round(
        self,
        tray_id: int,
        round_no: int,
        cells: Iterable[CellRecord],
        *,
        image_path: str | None = None,
        purpose: str = "verify",
        t_s: float | None = None,
    ) -> None:
        """One round's classification and decisions (round 0: the capture; then one per verification)."""
        t_s = time.time() if t_s is None else t_s
        with self._transaction() as db:
            self._require_tray(db, tray_id)
            for c in cells:
                p = c.probabilities or {}
                db.execute(
                    "INSERT OR REPLACE INTO cells (tray_id, round, idx, row, col, cls, confidence, p_empty, p_weak,"
                    " p_healthy, leaf_area_mm2, leaf_area_px, unsure, action, reason, outcome)"
                    " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?,"
                    " (SELECT outcome FROM cells WHERE tray_id = ? AND round = ? AND idx = ?))",
                    (
                        tray_id, round_no, c.idx, c.row, c.col, c.cls, c.confidence,
                        p.get("empty"), p.get("weak"), p.get("healthy"),
                        c.leaf_area_mm2, c.leaf_area_px, int(c.unsure), c.action, c.reason,
                        tray_id, round_no, c.idx,
                    ),
                )
            if image_path:
                db.execute(
                    "INSERT INTO images (tray_id, round, purpose, path, t_s) VALUES (?, ?, ?, ?, ?)",
                    (tray_id, round_no, purpose, image_path, t_s),
                )

    def cells(self, tray_id: int, round_no: int | None = None) -> list[dict]:
        if round_no is None:
            return self._query("SELECT * FROM cells WHERE tray_id = ? ORDER BY round, idx", (tray_id,))
        return self._query("SELECT * FROM cells WHERE tray_id = ? AND round = ? ORDER BY idx", (tray_id, round_no))

    def images(self, tray_id: int) -> list[dict]:
        return self._query("SELECT * FROM images WHERE tray_id = ? ORDER BY id", (tray_id,))

    def record_outcomes(self, tray_id: int, round_no: int, outcomes: Mapping[int, str]) -> None:
        """What the round's job did to each cell it worked (and 'skipped' for those it never reached)."""
        for outcome in outcomes.values():
            if outcome not in OUTCOMES:
                raise ValueError(f"unknown outcome {outcome!r}")
        with self._transaction() as db:
            for idx, outcome in outcomes.items():
                db.execute(
                    "UPDATE cells SET outcome = ? WHERE tray_id = ? AND round = ? AND idx = ?",
                    (outcome, tray_id, round_no, idx),
                )

    def close_tray(self, tray_id: int, summary: TraySummary, *, status: str = "done", reason: str = "",
                   t_s: float | None = None) -> None:
        """The tray is finished (`done`) or given up (`closed`, with a reason an operator can read)."""
        if status not in ("done", "closed"):
            raise ValueError("status is 'done' or 'closed'")
        if status == "closed" and not reason:
            raise ValueError("a closed tray needs a reason")
        t_s = time.time() if t_s is None else t_s
        fp, fin = summary.first_pass, summary.final
        with self._transaction() as db:
            self._require_tray(db, tray_id)
            db.execute(
                "UPDATE trays SET status = ?, close_reason = ?, finished_t_s = ?, rounds = ?, failed_cells = ?,"
                " not_culled = ?, replant_failed = ?, final_failed_cells = ?, final_not_culled = ?,"
                " final_replant_failed = ?, culled = ?, replanted = ?, flagged = ?, cycle_s_mean = ?, work_s = ?,"
                " verify_s = ?, breakage_pct = COALESCE(?, breakage_pct) WHERE id = ?",
                (
                    status, reason or None, t_s, summary.rounds, fp.failed_cells, fp.not_culled, fp.replant_failed,
                    fin.failed_cells, fin.not_culled, fin.replant_failed, summary.culled, summary.replanted,
                    summary.flagged, summary.cycle_s_mean, summary.work_s, summary.verify_s, summary.breakage_pct,
                    tray_id,
                ),
            )

    def _require_tray(self, db, tray_id: int) -> dict:
        row = db.execute("SELECT * FROM trays WHERE id = ?", (tray_id,)).fetchone()
        if row is None:
            raise RecordsError(f"no tray {tray_id} in the records")
        return dict(row)

    # --- jobs and operations -------------------------------------------------------------
    def stage_job(self, tray_id: int, round_no: int, *, job_id: int, cells: Sequence[int],
                  command_seq: int | None = None, t_s: float | None = None) -> int:
        """Written BEFORE the start command is sent: a host killed right after sending finds the job here."""
        t_s = time.time() if t_s is None else t_s
        with self._transaction() as db:
            self._require_tray(db, tray_id)
            cur = db.execute(
                "INSERT INTO jobs (tray_id, round, job_id, command_seq, cells, status, staged_t_s)"
                " VALUES (?, ?, ?, ?, ?, 'staged', ?)",
                (tray_id, round_no, job_id, command_seq, json.dumps(list(cells)), t_s),
            )
            db.execute("UPDATE trays SET rounds = MAX(rounds, ?) WHERE id = ?", (round_no + 1, tray_id))
            return cur.lastrowid

    def update_job(self, job_row: int, *, status: str, result: str | None = None, t_s: float | None = None,
                   plc_s: float | None = None, command_seq: int | None = None) -> None:
        if status not in ("accepted", "refused", "done", "stopped", "abandoned"):
            raise ValueError(f"unknown job status {status!r}")
        t_s = time.time() if t_s is None else t_s
        column = "accepted_t_s" if status == "accepted" else "finished_t_s"
        with self._transaction() as db:
            db.execute(
                f"UPDATE jobs SET status = ?, result = COALESCE(?, result), {column} = ?,"
                " plc_s = COALESCE(?, plc_s), command_seq = COALESCE(?, command_seq) WHERE id = ?",
                (status, result, t_s, plc_s, command_seq, job_row),
            )

    def jobs(self, tray_id: int) -> list[dict]:
        rows = self._query("SELECT * FROM jobs WHERE tray_id = ? ORDER BY round", (tray_id,))
        for row in rows:
            row["cells"] = json.loads(row["cells"])
        return rows

    def record_operation(self, job_row: int, *, idx: int, position: int, cull_ok: bool | None,
                         replant_ok: bool | None, cycle_s: float | None, steps: Mapping[str, float] | None = None,
                         t_s: float | None = None) -> bool:
        """One cell's cull-discard-replant as the PLC reported it. Returns False if it was already recorded
        (a restarted host re-reading the PLC's results must not count a cell twice)."""
        t_s = time.time() if t_s is None else t_s
        with self._transaction() as db:
            job = db.execute("SELECT tray_id, round FROM jobs WHERE id = ?", (job_row,)).fetchone()
            if job is None:
                raise RecordsError(f"no job row {job_row} in the records")
            cur = db.execute(
                "INSERT OR IGNORE INTO operations (job_row, tray_id, round, idx, position, cull_ok, replant_ok, cycle_s,"
                " steps, t_s) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    job_row, job["tray_id"], job["round"], idx, position, _bool(cull_ok), _bool(replant_ok), cycle_s,
                    json.dumps(dict(steps or {})), t_s,
                ),
            )
            return cur.rowcount == 1

    def set_cycle_times(self, job_row: int, cycles: Mapping[int, float]) -> None:
        """The PLC's cycle time of each cell of a job (read once the job has ended: only then are they final)."""
        if not cycles:
            return
        with self._transaction() as db:
            db.executemany("UPDATE operations SET cycle_s = ? WHERE job_row = ? AND idx = ?",
                           [(float(s), job_row, int(i)) for i, s in cycles.items()])

    def operations(self, tray_id: int) -> list[dict]:
        rows = self._query("SELECT * FROM operations WHERE tray_id = ? ORDER BY round, position", (tray_id,))
        for row in rows:
            row["steps"] = json.loads(row["steps"])
        return rows

    # --- alarms ---------------------------------------------------------------------------
    def raise_alarm(self, source: str, code: int, name: str, text: str, *, t_s: float | None = None) -> int:
        """An alarm that is already active for the same source and code is not raised twice."""
        t_s = time.time() if t_s is None else t_s
        with self._transaction() as db:
            row = db.execute(
                "SELECT id FROM alarms WHERE source = ? AND code = ? AND cleared_t_s IS NULL", (source, code)
            ).fetchone()
            if row is not None:
                return row["id"]
            return db.execute(
                "INSERT INTO alarms (source, code, name, text, raised_t_s) VALUES (?, ?, ?, ?, ?)",
                (source, code, name, text, t_s),
            ).lastrowid

    def clear_alarms(self, source: str, code: int | None = None, *, t_s: float | None = None) -> int:
        """Mark the source's active alarms (or one code) cleared; returns how many."""
        t_s = time.time() if t_s is None else t_s
        with self._transaction() as db:
            if code is None:
                cur = db.execute("UPDATE alarms SET cleared_t_s = ? WHERE source = ? AND cleared_t_s IS NULL", (t_s, source))
            else:
                cur = db.execute(
                    "UPDATE alarms SET cleared_t_s = ? WHERE source = ? AND code = ? AND cleared_t_s IS NULL",
                    (t_s, source, code),
                )
            return cur.rowcount

    def acknowledge_alarm(self, alarm_id: int, *, user: str, t_s: float | None = None) -> dict:
        t_s = time.time() if t_s is None else t_s
        with self._transaction() as db:
            row = db.execute("SELECT * FROM alarms WHERE id = ?", (alarm_id,)).fetchone()
            if row is None:
                raise RecordsError(f"no alarm {alarm_id}")
            if row["acknowledged_t_s"] is None:
                db.execute(
                    "UPDATE alarms SET acknowledged_t_s = ?, acknowledged_by = ? WHERE id = ?", (t_s, user, alarm_id)
                )
        return self._query("SELECT * FROM alarms WHERE id = ?", (alarm_id,))[0]

    def alarms(self, active_only: bool = False, *, limit: int = 500) -> list[dict]:
        where = "WHERE cleared_t_s IS NULL" if active_only else ""
        return self._query(f"SELECT * FROM alarms {where} ORDER BY id DESC LIMIT ?", (limit,))

    # --- operator commands, parameter changes and entries ------------------------------------
    def record_command(self, name: str, args: Mapping, *, user: str, ok: bool, result: str,
                       t_s: float | None = None) -> None:
        t_s = time.time() if t_s is None else t_s
        with self._transaction() as db:
            db.execute(
                "INSERT INTO commands (t_s, user, name, args, ok, result) VALUES (?, ?, ?, ?, ?, ?)",
                (t_s, user, name, json.dumps(dict(args or {})), int(ok), result),
            )

    def commands(self, limit: int = 200) -> list[dict]:
        rows = self._query("SELECT * FROM commands ORDER BY id DESC LIMIT ?", (limit,))
        for row in rows:
            row["args"] = json.loads(row["args"])
        return rows

    def record_parameter_change(self, name: str, old, new, *, user: str, t_s: float | None = None) -> None:
        t_s = time.time() if t_s is None else t_s
        with self._transaction() as db:
            db.execute(
                "INSERT INTO parameter_changes (t_s, user, name, old, new) VALUES (?, ?, ?, ?, ?)",
                (t_s, user, name, json.dumps(old), json.dumps(new)),
            )

    def parameter_changes(self, start_t_s: float | None = None, end_t_s: float | None = None) -> list[dict]:
        rows = self._query(
            "SELECT * FROM parameter_changes WHERE t_s >= ? AND t_s < ? ORDER BY id", _period(start_t_s, end_t_s)
        )
        for row in rows:
            row["old"], row["new"] = json.loads(row["old"]), json.loads(row["new"])
        return rows

    def record_survival(self, tray_id: int, alive: int, *, user: str, t_s: float | None = None) -> None:
        """Seedlings alive in the whole tray three days after replanting (the paper's N of M = N / P)."""
        t_s = time.time() if t_s is None else t_s
        with self._transaction() as db:
            tray = self._require_tray(db, tray_id)
            cells = tray["rows"] * tray["cols"]
            if isinstance(alive, bool) or not isinstance(alive, int) or not 0 <= alive <= cells:
                raise RecordsError(f"survival of tray {tray_id}: alive must be a whole number 0..{cells}, got {alive!r}")
            db.execute(
                "UPDATE trays SET survival_alive = ?, survival_by = ?, survival_t_s = ? WHERE id = ?",
                (alive, user, t_s, tray_id),
            )
            db.execute(
                "INSERT INTO entries (t_s, user, tray_id, what, value) VALUES (?, ?, ?, 'survival_alive', ?)",
                (t_s, user, tray_id, json.dumps(alive)),
            )

    def record_breakage(self, tray_id: int, mass_before_g: float, mass_after_g: float, *, user: str,
                        t_s: float | None = None) -> float | None:
        """The replanted plugs weighed before and after (the paper's H)."""
        try:
            h_pct = metrics.breakage_pct(float(mass_before_g), float(mass_after_g))
        except (TypeError, ValueError) as exc:
            raise RecordsError(f"breakage of tray {tray_id}: {exc}") from None
        t_s = time.time() if t_s is None else t_s
        with self._transaction() as db:
            self._require_tray(db, tray_id)
            db.execute("UPDATE trays SET breakage_pct = ? WHERE id = ?", (h_pct, tray_id))
            db.execute(
                "INSERT INTO entries (t_s, user, tray_id, what, value) VALUES (?, ?, ?, 'breakage_g', ?)",
                (t_s, user, tray_id, json.dumps([mass_before_g, mass_after_g])),
            )
        return h_pct

    # --- metrics ----------------------------------------------------------------------------
    def tray_rows(self, start_t_s: float | None = None, end_t_s: float | None = None) -> list[dict]:
        """Per-tray figures of the trays captured in [start, end): the paper's Table 5-7 rows."""
        trays = self._query(
            "SELECT * FROM trays WHERE captured_t_s >= ? AND captured_t_s < ? ORDER BY id", _period(start_t_s, end_t_s)
        )
        counts = self._class_counts([t["id"] for t in trays])
        return [_tray_figures(t, counts.get(t["id"], {})) for t in trays]

    def statistics(self, start_t_s: float | None = None, end_t_s: float | None = None) -> dict:
        rows = self.tray_rows(start_t_s, end_t_s)
        return {"trays": rows, "totals": totals(rows)}

    def export_csv(self, start_t_s: float | None = None, end_t_s: float | None = None) -> str:
        rows = self.tray_rows(start_t_s, end_t_s)
        out = io.StringIO()
        writer = csv.DictWriter(out, fieldnames=CSV_COLUMNS, extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_value(row.get(k)) for k in CSV_COLUMNS})
        return out.getvalue()

    def _class_counts(self, tray_ids: list[int]) -> dict[int, dict[str, int]]:
        if not tray_ids:
            return {}
        marks = ",".join("?" * len(tray_ids))
        rows = self._query(
            f"SELECT tray_id, cls, COUNT(*) AS n FROM cells WHERE round = 0 AND tray_id IN ({marks}) GROUP BY tray_id, cls",
            tray_ids,
        )
        out: dict[int, dict[str, int]] = {}
        for row in rows:
            out.setdefault(row["tray_id"], {})[row["cls"] or "unknown"] = row["n"]
        return out


class _Cursor:
    """The connection inside a transaction (keeps `_transaction` users from committing by accident)."""

    def __init__(self, db: sqlite3.Connection):
        self._db = db

    def execute(self, sql: str, params: Sequence = ()):
        return self._db.execute(sql, params)

    def executemany(self, sql: str, rows: Sequence[Sequence]):
        return self._db.executemany(sql, rows)


CSV_COLUMNS = [
    "tray_id", "spec", "cells", "status", "close_reason", "captured_t_s", "finished_t_s", "empty", "weak", "healthy",
    "flagged", "failed_cells", "culled", "replanted", "not_culled", "replant_failed", "Q1_pct", "Q2_pct", "Q_pct",
    "Q_verified_pct", "rounds", "H_pct", "survival_alive", "M_pct", "cycle_s_mean", "work_s", "verify_s",
    "throughput_trays_h",
]


def _tray_figures(tray: dict, class_counts: dict[str, int]) -> dict:
    first = _counts(tray, "")
    final = _counts(tray, "final_")
    cells = tray["rows"] * tray["cols"]
    m_pct = metrics.survival_pct(tray["survival_alive"], cells) if tray["survival_alive"] is not None else None
    tray_s = (tray["work_s"] or 0.0) + (tray["verify_s"] or 0.0) if tray["work_s"] is not None else None
    return {
        "tray_id": tray["id"],
        "capture_seq": tray["capture_seq"],
        "spec": tray["spec"],
        "cells": cells,
        "status": tray["status"],
        "close_reason": tray["close_reason"],
        "captured_t_s": tray["captured_t_s"],
        "finished_t_s": tray["finished_t_s"],
        **{name: class_counts.get(name, 0) for name in CLASSES},
        "flagged": tray["flagged"],
        "failed_cells": tray["failed_cells"],
        "culled": tray["culled"],
        "replanted": tray["replanted"],
        "not_culled": tray["not_culled"],
        "replant_failed": tray["replant_failed"],
        "Q1_pct": first.q1_pct if first else None,
        "Q2_pct": first.q2_pct if first else None,
        "Q_pct": first.q_pct if first else None,
        "Q_verified_pct": final.q_pct if final else None,
        "rounds": tray["rounds"],
        "H_pct": tray["breakage_pct"],
        "survival_alive": tray["survival_alive"],
        "M_pct": m_pct,
        "cycle_s_mean": tray["cycle_s_mean"],
        "work_s": tray["work_s"],
        "verify_s": tray["verify_s"],
        "tray_s": tray_s,
        "throughput_trays_h": 3600.0 / tray_s if tray_s else None,
    }


def _counts(tray: dict, prefix: str) -> metrics.CullCounts | None:
    s = tray[f"{prefix}failed_cells"]
    if s is None:
        return None
    return metrics.CullCounts(s, tray[f"{prefix}not_culled"] or 0, tray[f"{prefix}replant_failed"] or 0)


def totals(rows: list[dict]) -> dict:
    """Over a period: counts summed; percentages as the paper's 'Average' row (mean of per-tray values)."""
    summed = ("cells", "empty", "weak", "healthy", "flagged", "failed_cells", "culled", "replanted", "not_culled",
              "replant_failed")
    out: dict = {"trays": len(rows)}
    for key in summed:
        out[key] = sum(r[key] or 0 for r in rows)
    for key in ("Q1_pct", "Q2_pct", "Q_pct", "Q_verified_pct", "H_pct", "M_pct", "cycle_s_mean", "tray_s"):
        out[key] = metrics.mean_pct(r[key] for r in rows)
    out["throughput_trays_h"] = 3600.0 / out["tray_s"] if out["tray_s"] else None
    return out


def _period(start_t_s: float | None, end_t_s: float | None) -> tuple[float, float]:
    return (float("-inf") if start_t_s is None else start_t_s, float("inf") if end_t_s is None else end_t_s)


def _bool(value: bool | None) -> int | None:
    return None if value is None else int(bool(value))


def _csv_value(value):
    if isinstance(value, float):
        return f"{value:.4f}".rstrip("0").rstrip(".")
    return "" if value is None else value
