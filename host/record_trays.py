"""The records of trays: each tray pictured, its cells per round (classification, decision, outcome), its images,
how it was closed, and what people entered about it later (survival, breakage)."""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Mapping

from core import metrics
from host.record_db import RecordsDb, RecordsError
from host.record_rows import CellRecord, CellRow, TrayRow, TraySummary, cell_row, tray_row

# What a cell's outcome can be after a round (None while the job has not reached it).
OUTCOMES = ("ok", "not_culled", "replant_failed", "skipped")
# How a tray's record ends (issue 14): its job completed, cut off, given up, or let pass unworked.
TRAY_END_STATUSES = ("done", "interrupted", "closed", "passed", "lost track")


class TrayRecords(RecordsDb):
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

    def tray(self, tray_id: int) -> TrayRow:
        rows = self._query("SELECT * FROM trays WHERE id = ?", (tray_id,))
        if not rows:
            raise RecordsError(f"no tray {tray_id} in the records")
        return tray_row(rows[0])

    def recent_trays(self, limit: int = 64) -> list[TrayRow]:
        return [tray_row(r) for r in self._query("SELECT * FROM trays ORDER BY id DESC LIMIT ?", (limit,))]

    def open_trays(self) -> list[TrayRow]:
        """Trays whose work was not finished or closed: a restarted host resumes or closes these."""
        return [tray_row(r) for r in self._query("SELECT * FROM trays WHERE status = 'open' ORDER BY id")]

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

    def cells(self, tray_id: int, round_no: int | None = None) -> list[CellRow]:
        if round_no is None:
            rows = self._query("SELECT * FROM cells WHERE tray_id = ? ORDER BY round, idx", (tray_id,))
        else:
            rows = self._query("SELECT * FROM cells WHERE tray_id = ? AND round = ? ORDER BY idx", (tray_id, round_no))
        return [cell_row(r) for r in rows]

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
                   t_s: float | None = None, unworked: Iterable[int] | None = None, recovery: str | None = None) -> None:
        """The tray is finished (`done`), cut off with cells left undone (`interrupted`: e-stop, stop, PLC loss or
        restart, with the cells `unworked`), given up (`closed`), let pass uncut (`passed`) or lost from sight on the
        belt (`lost track`: pictured, but the PLC restarted or the tray never reached the station, so the host no
        longer knows its fate); all but the first with a reason an operator can read. `recovery` says what the host did after an interruption."""
        if status not in TRAY_END_STATUSES:
            raise ValueError(f"a tray ends as one of {', '.join(TRAY_END_STATUSES)}, not {status!r}")
        if status != "done" and not reason:
            raise ValueError(f"a tray that ends {status} needs a reason")
        t_s = time.time() if t_s is None else t_s
        fp, fin = summary.first_pass, summary.final
        left = json.dumps(sorted(unworked)) if unworked is not None else None
        with self._transaction() as db:
            self._require_tray(db, tray_id)
            db.execute(
                "UPDATE trays SET status = ?, close_reason = ?, finished_t_s = ?, rounds = ?, failed_cells = ?,"
                " not_culled = ?, replant_failed = ?, final_failed_cells = ?, final_not_culled = ?,"
                " final_replant_failed = ?, culled = ?, replanted = ?, flagged = ?, cycle_s_mean = ?, work_s = ?,"
                " verify_s = ?, breakage_pct = COALESCE(?, breakage_pct), cells_unworked = COALESCE(?, cells_unworked),"
                " recovery = COALESCE(?, recovery) WHERE id = ?",
                (
                    status, reason or None, t_s, summary.rounds, fp.failed_cells, fp.not_culled, fp.replant_failed,
                    fin.failed_cells, fin.not_culled, fin.replant_failed, summary.culled, summary.replanted,
                    summary.flagged, summary.cycle_s_mean, summary.work_s, summary.verify_s, summary.breakage_pct,
                    left, recovery, tray_id,
                ),
            )

    def note_recovery(self, tray_id: int, text: str) -> None:
        """What the host did with a tray after an interruption or a restart (kept with the tray, appended)."""
        with self._transaction() as db:
            self._require_tray(db, tray_id)
            db.execute("UPDATE trays SET recovery = COALESCE(recovery || '; ', '') || ? WHERE id = ?", (text, tray_id))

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
