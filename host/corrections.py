"""The operator's corrections of cell classes, kept with the picture they were made on.

A correction is a person's label: it decides the tray's job when the tray is still waiting (see
host/review_hold.py) and it is training data later (`cullreplant dataset records`). So each one
keeps who made it and when, the class before and after, and where the cell lies in the stored
rectified picture (image id, file path and box), enough to cut the same crop the classifier saw.
The dashboard's view of every tray (the analysis it showed) is kept too, so a tray can be shown
and corrected after later trays have been pictured. The tables live in the records' SQLite file,
created here and versioned in its host_state table like the records' own schema.
"""

from __future__ import annotations

import json
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

from core.config import CLASSES
from host.records import Records, RecordsError

SCHEMA_VERSION = 1
SCHEMA = """
CREATE TABLE IF NOT EXISTS tray_views (
    tray_id INTEGER PRIMARY KEY REFERENCES trays (id),
    image_path TEXT,
    analysis BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS corrections (
    id INTEGER PRIMARY KEY,
    tray_id INTEGER NOT NULL REFERENCES trays (id),
    round INTEGER NOT NULL,
    idx INTEGER NOT NULL,
    row INTEGER NOT NULL,
    col INTEGER NOT NULL,
    old_cls TEXT,
    new_cls TEXT NOT NULL,
    user TEXT NOT NULL,
    t_s REAL NOT NULL,
    image_id TEXT,
    image_path TEXT,
    box_px TEXT NOT NULL,
    used TEXT NOT NULL DEFAULT ''
);
CREATE INDEX IF NOT EXISTS corrections_by_tray ON corrections (tray_id, idx);
"""


class CorrectionError(RecordsError):
    """A correction the records cannot take (unknown tray or cell, a class that does not exist)."""


@dataclass(frozen=True)
class Correction:
    tray_id: int
    index: int
    row: int
    col: int
    old_cls: str | None
    new_cls: str
    user: str
    t_s: float


class Corrections:
    def __init__(self, records: Records):
        self.records = records
        records.add_tables("corrections", SCHEMA_VERSION, SCHEMA)

    # --- the dashboard's view of each tray -----------------------------------------------------
    def keep_view(self, tray_id: int, view: dict, image_path: str | Path | None) -> None:
        """The analysis the dashboard showed for the tray's capture (boxes in the stored rectified picture)."""
        blob = zlib.compress(json.dumps(view, separators=(",", ":")).encode())
        path = str(Path(image_path).resolve()) if image_path else None
        with self.records.transaction() as db:
            db.execute("INSERT OR REPLACE INTO tray_views (tray_id, image_path, analysis) VALUES (?, ?, ?)",
                       (tray_id, path, blob))

    def view(self, tray_id: int) -> dict:
        """The tray's analysis as shown, with each corrected cell's class replaced and marked `corrected`."""
        rows = self.records.query("SELECT * FROM tray_views WHERE tray_id = ?", (tray_id,))
        if not rows:
            raise CorrectionError(f"no picture of tray {tray_id} is kept for the dashboard")
        view = json.loads(zlib.decompress(rows[0]["analysis"]))
        latest = self.latest(tray_id)
        for cell in view["cells"]:
            correction = latest.get(cell["index"])
            if correction is not None:
                cell["classified_as"] = cell["class"]
                cell["class"] = correction.new_cls
                cell["corrected"] = {"by": correction.user, "t_s": correction.t_s, "old": correction.old_cls}
        view["corrections"] = [c.__dict__ for c in self.of_tray(tray_id)]
        return view

    # --- corrections --------------------------------------------------------------------------
    def add(self, tray_id: int, index: int, new_cls: str, *, user: str, t_s: float | None = None) -> Correction:
        if new_cls not in CLASSES:
            raise CorrectionError(f"class must be one of {', '.join(CLASSES)}, got {new_cls!r}")
        rows = self.records.query("SELECT * FROM tray_views WHERE tray_id = ?", (tray_id,))
        if not rows:
            raise CorrectionError(f"no picture of tray {tray_id} is kept: there is nothing to correct")
        view = json.loads(zlib.decompress(rows[0]["analysis"]))
        cell = next((c for c in view["cells"] if c["index"] == index), None)
        if cell is None:
            raise CorrectionError(f"tray {tray_id} has no cell {index} (cells 0..{len(view['cells']) - 1})")
        previous = self.latest(tray_id).get(index)
        old = previous.new_cls if previous else cell["class"]
        t_s = time.time() if t_s is None else t_s
        with self.records.transaction() as db:
            db.execute(
                "INSERT INTO corrections (tray_id, round, idx, row, col, old_cls, new_cls, user, t_s, image_id,"
                " image_path, box_px) VALUES (?, 0, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (tray_id, index, cell["row"], cell["col"], old, new_cls, user, t_s, view.get("image_id"),
                 rows[0]["image_path"], json.dumps(cell["box_px"])),
            )
        return Correction(tray_id, index, cell["row"], cell["col"], old, new_cls, user, t_s)

    def mark_used(self, tray_id: int, how: str) -> None:
        """Say what the tray's corrections did (e.g. 'job 12'): the record shows whether they reached the machine."""
        with self.records.transaction() as db:
            db.execute("UPDATE corrections SET used = ? WHERE tray_id = ? AND used = ''", (how, tray_id))

    def of_tray(self, tray_id: int) -> list[Correction]:
        rows = self.records.query("SELECT * FROM corrections WHERE tray_id = ? ORDER BY id", (tray_id,))
        return [_correction(r) for r in rows]

    def latest(self, tray_id: int) -> dict[int, Correction]:
        """The cell's class as last corrected, by cell index."""
        return {c.index: c for c in self.of_tray(tray_id)}

    def tray_status(self, tray_id: int) -> str:
        return self.records.tray(tray_id).status


def _correction(row: dict) -> Correction:
    return Correction(row["tray_id"], row["idx"], row["row"], row["col"], row["old_cls"], row["new_cls"], row["user"],
                      row["t_s"])
