"""What the records hold, as frozen values: what the host writes (CellRecord, TraySummary) and the rows it reads
back (TrayRow, CellRow, JobRow, OperationRow; one field per column of its table in host/record_db.py).

The dashboard gets them as JSON through `dataclasses.asdict`; the alarms, commands, parameter changes and the
statistics' per-tray figures stay dicts, which is what they are for (JSON documents for the dashboard and CSV).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from core import metrics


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


@dataclass(frozen=True)
class TrayRow:
    id: int
    spec: str
    rows: int
    cols: int
    capture_seq: int | None
    captured_t_s: float
    finished_t_s: float | None
    status: str  # open | done | interrupted | closed | passed
    close_reason: str | None
    method: str | None
    path_order: str | None
    moisture_pct: float | None
    rounds: int
    failed_cells: int | None
    not_culled: int | None
    replant_failed: int | None
    final_failed_cells: int | None
    final_not_culled: int | None
    final_replant_failed: int | None
    culled: int | None
    replanted: int | None
    flagged: int | None
    cycle_s_mean: float | None
    work_s: float | None
    verify_s: float | None
    breakage_pct: float | None
    survival_alive: int | None
    survival_by: str | None
    survival_t_s: float | None
    cells_unworked: str | None = None  # JSON list: the cells an interrupted job left undone (status interrupted)
    recovery: str | None = None  # what the host did after an interruption (resumed, let pass, re-imaged after a restart)


@dataclass(frozen=True)
class CellRow:
    tray_id: int
    round: int
    idx: int
    row: int
    col: int
    cls: str | None
    confidence: float | None
    p_empty: float | None
    p_weak: float | None
    p_healthy: float | None
    leaf_area_mm2: float | None
    leaf_area_px: float | None
    unsure: int
    action: str
    reason: str
    outcome: str | None  # host.record_trays.OUTCOMES, None while the job has not reached it


@dataclass(frozen=True)
class JobRow:
    id: int
    tray_id: int
    round: int
    job_id: int
    command_seq: int | None
    cells: tuple[int, ...]  # in the order worked
    status: str  # staged | accepted | refused | done | stopped | abandoned
    result: str | None
    staged_t_s: float
    accepted_t_s: float | None
    finished_t_s: float | None
    plc_s: float | None
    parameters: Mapping[str, float] | None = None  # the PLC's working parameters the job ran with


@dataclass(frozen=True)
class OperationRow:
    id: int
    job_row: int
    tray_id: int
    round: int
    idx: int
    position: int
    cull_ok: int | None
    replant_ok: int | None
    cycle_s: float | None
    steps: Mapping[str, float]
    t_s: float


def tray_row(row: Mapping[str, Any]) -> TrayRow:
    return TrayRow(**row)


def cell_row(row: Mapping[str, Any]) -> CellRow:
    return CellRow(**row)


def job_row(row: Mapping[str, Any]) -> JobRow:
    parameters = row.get("parameters")
    return JobRow(**{**row, "cells": tuple(json.loads(row["cells"])), "parameters": json.loads(parameters) if parameters else None})


def operation_row(row: Mapping[str, Any]) -> OperationRow:
    return OperationRow(**{**row, "steps": json.loads(row["steps"])})


def as_dicts(rows) -> list[dict]:
    """Rows as JSON-able dicts (for the dashboard)."""
    return [dataclasses.asdict(r) for r in rows]
