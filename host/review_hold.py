"""A tray the classifier is out of its depth on is not culled blindly: it waits for a person.

The analysis says when a tray needs review (classifier/review.py: the CNN against the measured
evidence, low confidence, unusual class shares, a grid taken on trust). Per `cull.review_action`
such a tray is held at the work station with no job staged until the operator decides on the
dashboard ("hold", the default), or lets it pass uncut, recorded `passed` with the reason
("pass"). Either way the host raises REVIEW_NEEDED with the picture's id. The operator may
correct cells first (host/corrections.py); "cull as corrected" stages the job with the corrected
classes. Corrections of a tray still on its way to the station are used when it arrives, whether
or not its review was needed. Reviews and decisions are kept in the records (table `reviews`).
"""

from __future__ import annotations

import json
import time
from dataclasses import replace

from core.config import CullConfig
from host.alarms import host_alarm
from host.corrections import CorrectionError, Corrections
from host.policy import CellDecision
from host.records import Records
from host.verify import TrayLedger
from host.work import Phase

SCHEMA_VERSION = 1
SCHEMA = """
CREATE TABLE IF NOT EXISTS reviews (
    tray_id INTEGER PRIMARY KEY REFERENCES trays (id),
    needed INTEGER NOT NULL,
    reason TEXT NOT NULL DEFAULT '',
    figures TEXT NOT NULL DEFAULT '{}',
    grid_mode TEXT NOT NULL DEFAULT 'fitted',
    grid_reason TEXT NOT NULL DEFAULT '',
    doubtful TEXT NOT NULL DEFAULT '[]',
    image_id TEXT,
    raw_image_id TEXT,
    t_s REAL NOT NULL,
    decision TEXT,
    decided_by TEXT,
    decided_t_s REAL
);
"""
DECISIONS = ("cull", "pass")  # the operator's: cull as corrected, or let the tray pass uncut
REVIEW_CODE = host_alarm("REVIEW_NEEDED").code


class ReviewDesk:
    def __init__(self, records: Records, params):
        self.records = records
        self.params = params  # host.parameters.Parameters: the cull policy in force
        self.corrections = Corrections(records)
        records.add_tables("reviews", SCHEMA_VERSION, SCHEMA)

    # --- at the capture -------------------------------------------------------------------
    def record(self, tray_id: int, classified, view: dict, image_path) -> None:
        """The tray's verdict and view; a tray that needs review raises REVIEW_NEEDED with its picture's id."""
        analysis = classified.analysis
        review = analysis.review
        doubtful = [c.index for c in analysis.cells if getattr(c, "doubt", "")]
        self.corrections.keep_view(tray_id, view, image_path)
        with self.records.transaction() as db:
            db.execute(
                "INSERT OR REPLACE INTO reviews (tray_id, needed, reason, figures, grid_mode, grid_reason, doubtful,"
                " image_id, raw_image_id, t_s) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (tray_id, int(review.needed), review.reason, json.dumps(dict(review.figures)), analysis.grid_mode,
                 analysis.grid_reason, json.dumps(doubtful), view.get("image_id"), view.get("raw_image_id"), time.time()),
            )
        if review.needed:
            info = host_alarm("REVIEW_NEEDED")
            self.records.raise_alarm("host", info.code, info.name,
                                     info.text.format(tray=tray_id, reason=review.reason, image=view.get("image_id")))

    def review(self, tray_id: int) -> dict | None:
        rows = self.records.query("SELECT * FROM reviews WHERE tray_id = ?", (tray_id,))
        if not rows:
            return None
        row = rows[0]
        return row | {"needed": bool(row["needed"]), "figures": json.loads(row["figures"]),
                      "doubtful": json.loads(row["doubtful"])}

    # --- at the work station --------------------------------------------------------------------
    def at_station(self, work) -> str:
        """What to do with the tray that has just arrived: 'work', 'hold' (phase 'held') or 'pass'.
        The tray's cull decisions are brought up to its corrections first."""
        self._use_corrections(work)
        review = self.review(work.pending.tray_id)
        if review is None or not review["needed"]:
            self.corrections.mark_used(work.pending.tray_id, "the tray's first job")
            return "work"
        decision = review["decision"]
        if decision is None and self.params.config.cull.review_action == "pass":
            decision = self._decide(work.pending.tray_id, "pass", "host (cull.review_action = pass)")
            review = self.review(work.pending.tray_id)
            self._clear_alarm_if_none_wait()
        if decision is None:
            work.phase = Phase.HELD
            work.note = f"held for review: {review['reason']}"
            return "hold"
        return self._apply(work, decision, review)

    def decision(self, work) -> str:
        """For a held tray, on every reading: 'hold' until the operator decides, then 'work' or 'pass'."""
        review = self.review(work.pending.tray_id)
        if review is None or review["decision"] is None:
            return "hold"
        self._use_corrections(work)
        return self._apply(work, review["decision"], review)

    def _apply(self, work, decision: str, review: dict) -> str:
        tray_id = work.pending.tray_id
        if decision == "pass":
            work.close_reason = f"review needed, let pass by {review['decided_by']}: {review['reason']}"
            work.close_status = "passed"
            self.corrections.mark_used(tray_id, "tray passed uncut")
            return "pass"
        work.note = f"culled as corrected ({review['decided_by']})"
        self.corrections.mark_used(tray_id, "the tray's first job")
        return "work"

    def _use_corrections(self, work) -> None:
        corrected = self.corrected(work.pending.tray_id, work.pending.decisions, self.params.config.cull)
        if corrected != work.pending.decisions:
            work.pending.decisions = corrected
            work.ledger = TrayLedger(corrected)

    def corrected(self, tray_id: int, decisions: list[CellDecision], policy: CullConfig) -> list[CellDecision]:
        """The decisions with every corrected cell decided by its corrected class (a person's label is sure)."""
        latest = self.corrections.latest(tray_id)
        out = []
        for decision in decisions:
            correction = latest.get(decision.index)
            if correction is None:
                out.append(decision)
                continue
            action = "cull" if correction.new_cls in policy.classes else "keep"
            out.append(replace(decision, action=action, unsure=False,
                               reason=f"{correction.new_cls} (corrected by {correction.user})"))
        return out

    # --- the operator ---------------------------------------------------------------------------
    def decide(self, tray_id: int, decision: str, *, user: str) -> dict:
        if decision not in DECISIONS:
            raise CorrectionError(f"decision must be one of {', '.join(DECISIONS)}, got {decision!r}")
        review = self.review(tray_id)
        if tray_id not in self._open() or review is None or not review["needed"]:
            raise CorrectionError(f"tray {tray_id} is not waiting for a review")
        if review["decision"] is not None:
            raise CorrectionError(f"tray {tray_id} was already decided: {review['decision']} by {review['decided_by']}")
        self._decide(tray_id, decision, user)
        self._clear_alarm_if_none_wait()
        return self.review(tray_id)

    def _clear_alarm_if_none_wait(self) -> None:
        """REVIEW_NEEDED stays active while any open tray waits for a decision (the history keeps every one)."""
        if not self.waiting():
            self.records.clear_alarms("host", REVIEW_CODE)

    def _decide(self, tray_id: int, decision: str, user: str) -> str:
        with self.records.transaction() as db:
            db.execute("UPDATE reviews SET decision = ?, decided_by = ?, decided_t_s = ? WHERE tray_id = ?",
                       (decision, user, time.time(), tray_id))
        return decision

    def waiting(self) -> list[dict]:
        """Trays still open whose review is needed and not yet decided, oldest first."""
        rows = self.records.query("SELECT tray_id FROM reviews WHERE needed = 1 AND decision IS NULL ORDER BY tray_id")
        open_ids = self._open()
        return [self.review(r["tray_id"]) for r in rows if r["tray_id"] in open_ids]

    def _open(self) -> set[int]:
        return {tray.id for tray in self.records.open_trays()}
