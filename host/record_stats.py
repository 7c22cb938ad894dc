"""The statistics of the records: per-tray figures (the paper's Q1, Q2, Q, H, M), totals over a period, CSV.

H (substrate breakage, core.metrics: (m - m1) / m of the replanted plugs' mass) and M (survival) are not the machine's to
measure: the PLC cannot weigh plugs nor count living seedlings days later. Both come from what a person enters for
a finished tray (Records.record_breakage: the plugs weighed before and after; record_survival), and stay None (the
page's "not weighed" / "not counted") until then. The word "failed" names S alone, as in the paper: `failed_cells`,
the cells the first picture found unqualified (to cull and replant); what the work did not put right is S1
(`not_culled`) and S2 (`replant_failed`), never "failed".
"""

from __future__ import annotations

import csv
import io
import json
from datetime import UTC, datetime

from core import metrics
from core.config import CLASSES
from host.record_db import RecordsDb, _period


class Statistics(RecordsDb):
    def tray_rows(self, start_t_s: float | None = None, end_t_s: float | None = None) -> list[dict]:
        """Per-tray figures of the trays captured in [start, end): the paper's Table 5-7 rows."""
        trays = self._query(
            "SELECT trays.*, (SELECT parameters FROM jobs WHERE jobs.tray_id = trays.id ORDER BY round LIMIT 1)"
            " AS job_parameters FROM trays WHERE captured_t_s >= ? AND captured_t_s < ? ORDER BY id",
            _period(start_t_s, end_t_s),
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
            times = {"captured": _iso(row["captured_t_s"]), "finished": _iso(row["finished_t_s"])}
            writer.writerow({k: times[k] if k in times else _csv_value(row.get(k)) for k in CSV_COLUMNS})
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


# Times in the CSV are ISO 8601 in UTC (`captured`, `finished`); `tray_s` is the page's tray time (work + re-image).
CSV_COLUMNS = [
    "tray_id", "spec", "cells", "status", "close_reason", "cells_unworked", "recovery", "captured", "finished", "empty",
    "weak", "healthy", "flagged", "failed_cells", "culled", "replanted", "not_culled", "replant_failed", "Q1_pct",
    "Q2_pct", "Q_pct", "Q_verified_pct", "rounds", "H_pct", "survival_alive", "M_pct", "cycle_s_mean", "work_s",
    "verify_s", "tray_s", "throughput_trays_h",
]
# Only a finished tray has the paper's figures: one cut off (interrupted) or never worked (passed, closed) would read
# as Q 0 / Q2 100 and a tray time of nothing; such trays are counted apart (totals' trays_by_status, interrupted).
FINISHED = "done"


def _tray_figures(tray: dict, class_counts: dict[str, int]) -> dict:
    first = _counts(tray, "")
    final = _counts(tray, "final_")
    cells = tray["rows"] * tray["cols"]
    m_pct = metrics.survival_pct(tray["survival_alive"], cells) if tray["survival_alive"] is not None else None
    finished = tray["status"] == FINISHED
    if not finished:
        first = final = None
    tray_s = (tray["work_s"] or 0.0) + (tray["verify_s"] or 0.0) if tray["work_s"] is not None and finished else None
    parameters = tray.get("job_parameters")
    return {
        "tray_id": tray["id"],
        "capture_seq": tray["capture_seq"],
        "spec": tray["spec"],
        "cells": cells,
        "status": tray["status"],
        "close_reason": tray["close_reason"],
        "cells_unworked": json.loads(tray["cells_unworked"]) if tray.get("cells_unworked") else [],
        "recovery": tray.get("recovery"),
        "parameters": json.loads(parameters) if parameters else None,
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
        "H_pct": tray["breakage_pct"] if finished else None,
        "survival_alive": tray["survival_alive"],
        "M_pct": m_pct,
        "cycle_s_mean": tray["cycle_s_mean"] if finished else None,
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
    """Over a period: counts summed and percentages as the paper's 'Average' row (mean of per-tray values), both over
    the finished trays only; the others are counted by status, and the interrupted ones' unworked cells apart."""
    summed = ("cells", "empty", "weak", "healthy", "flagged", "failed_cells", "culled", "replanted", "not_culled",
              "replant_failed")
    finished = [r for r in rows if r["status"] == FINISHED]
    by_status: dict[str, int] = {}
    for r in rows:
        by_status[r["status"]] = by_status.get(r["status"], 0) + 1
    interrupted = [r for r in rows if r["status"] == "interrupted"]
    out: dict = {"trays": len(rows), "trays_done": len(finished), "trays_by_status": by_status,
                 "interrupted": {"trays": len(interrupted), "cells_unworked": sum(len(r["cells_unworked"]) for r in interrupted)}}
    for key in summed:
        out[key] = sum(r[key] or 0 for r in finished)
    for key in ("Q1_pct", "Q2_pct", "Q_pct", "Q_verified_pct", "H_pct", "M_pct", "cycle_s_mean", "tray_s"):
        out[key] = metrics.mean_pct(r[key] for r in finished)
    out["H_trays"] = sum(r["H_pct"] is not None for r in finished)  # finished trays whose plugs were weighed
    out["M_trays"] = sum(r["M_pct"] is not None for r in finished)  # ... whose living seedlings were counted
    out["throughput_trays_h"] = 3600.0 / out["tray_s"] if out["tray_s"] else None
    return out


def _iso(t_s: float | None) -> str:
    return "" if t_s is None else datetime.fromtimestamp(t_s, UTC).isoformat(timespec="seconds")


def _csv_value(value):
    if isinstance(value, list):
        return " ".join(str(v) for v in value)
    if isinstance(value, float):
        return f"{value:.4f}".rstrip("0").rstrip(".")
    return "" if value is None else value
