"""The host's records: trays, cells per round, jobs, operations, alarms, parameter changes.

A nursery judges the machine by these records (the paper's Q1, Q2, Q, H, M per tray and
over a season), and a host may be killed at any moment, so every event is written in its own
SQLite transaction in WAL mode with synchronous=FULL before the host acts on it: a job is
recorded as staged before its start command goes out, and a restarted host finds it there.
Rows are only ever added or completed, never deleted. SQLite comes with Python and needs no
server; the file can be read by other tools (and by the dashboard process) while the host
writes.

`Records` is the one handle on the database; its parts live in their own modules: the
database and counters (record_db.py), trays and cells (record_trays.py), jobs and operations
(record_jobs.py), the event log (record_log.py), the statistics (record_stats.py), and the
values written and read (record_rows.py: frozen dataclasses).
"""

from __future__ import annotations

from host.record_db import SCHEMA, SCHEMA_VERSION, RecordsError
from host.record_jobs import JobRecords
from host.record_log import EventLog
from host.record_rows import CellRecord, CellRow, JobRow, OperationRow, TrayRow, TraySummary, as_dicts
from host.record_stats import CSV_COLUMNS, Statistics, totals
from host.record_trays import OUTCOMES, TrayRecords


class Records(TrayRecords, JobRecords, EventLog, Statistics):
    """One SQLite database; thread-safe (the host loop and the dashboard's threads share it)."""


__all__ = ["CSV_COLUMNS", "OUTCOMES", "SCHEMA", "SCHEMA_VERSION", "CellRecord", "CellRow", "JobRow", "OperationRow",
           "Records", "RecordsError", "TrayRow", "TraySummary", "as_dicts", "totals"]
