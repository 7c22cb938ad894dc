"""The records of jobs: each job round as staged, accepted and ended, and each cell's operation as the PLC
reported it (written before the host acts on it: a restarted host finds the job it had staged)."""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence

from host.record_db import RecordsDb, RecordsError
from host.record_rows import JobRow, OperationRow, job_row, operation_row


class JobRecords(RecordsDb):
    def stage_job(self, tray_id: int, round_no: int, *, job_id: int, cells: Sequence[int],
                  command_seq: int | None = None, t_s: float | None = None,
                  parameters: Mapping[str, float] | None = None) -> int:
        """Written BEFORE the start command is sent: a host killed right after sending finds the job here.
        `parameters`: the PLC's working parameters in force as the job is staged (the job runs with them)."""
        t_s = time.time() if t_s is None else t_s
        with self._transaction() as db:
            self._require_tray(db, tray_id)
            cur = db.execute(
                "INSERT INTO jobs (tray_id, round, job_id, command_seq, cells, status, staged_t_s, parameters)"
                " VALUES (?, ?, ?, ?, ?, 'staged', ?, ?)",
                (tray_id, round_no, job_id, command_seq, json.dumps(list(cells)), t_s,
                 json.dumps(dict(parameters)) if parameters else None),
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

    def jobs(self, tray_id: int) -> list[JobRow]:
        return [job_row(r) for r in self._query("SELECT * FROM jobs WHERE tray_id = ? ORDER BY round", (tray_id,))]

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

    def operations(self, tray_id: int) -> list[OperationRow]:
        rows = self._query("SELECT * FROM operations WHERE tray_id = ? ORDER BY round, position", (tray_id,))
        return [operation_row(r) for r in rows]

def _bool(value: bool | None) -> int | None:
    return None if value is None else int(bool(value))

