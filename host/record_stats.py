"""The statistics of the records: per-tray figures (the paper's Q1, Q2, Q, H, M), totals over a period, CSV."""

from __future__ import annotations

import csv
import io

from core import metrics
from core.config import CLASSES
from host.record_db import RecordsDb, _period


class Statistics(RecordsDb):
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


def _csv_value(value):
    if isinstance(value, float):
        return f"{value:.4f}".rstrip("0").rstrip(".")
    return "" if value is None else value
