"""The event log: alarms (raised, acknowledged, cleared), operator commands and parameter changes."""

from __future__ import annotations

import json
import time
from collections.abc import Mapping

from host.record_db import RecordsDb, RecordsError, _period


class EventLog(RecordsDb):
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
