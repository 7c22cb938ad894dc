"""One tray picture -> classified cells -> cull decisions, and the JSON the dashboard draws.

The host classifies with the configured method, the shipped CNN by default; when the
default checkpoint is missing (a trimmed install) it says so and uses the threshold method,
rather than pretending. A model the operator named explicitly and that cannot be loaded is an error.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.config import CLASSES, ClassifierConfig, CullConfig
from core.errors import UserError
from core.tray import TraySpec
from host.policy import CellDecision, decide
from host.records import CellRecord


@dataclass(frozen=True)
class Classified:
    """An analysed picture with the decisions taken from it."""

    analysis: object  # classifier.pipeline.TrayAnalysis
    decisions: list[CellDecision]

    @property
    def cull(self) -> frozenset[int]:
        return frozenset(d.index for d in self.decisions if d.cull)


class Analyser:
    """Loads the classifier once and applies the cull policy to every picture."""

    def __init__(self, classifier_config: ClassifierConfig, *, model_path: str | None = None, roi: str = "auto"):
        self.config = classifier_config
        self.roi = roi
        self.method, self.note, self._cnn = _choose_method(classifier_config, model_path)

    def classify(self, image_bgr: np.ndarray, spec: TraySpec, policy: CullConfig, *, source: str = "camera",
                 roi: str | None = None, method: str | None = None) -> Classified:
        from classifier.pipeline import analyse_tray

        method = method or self.method
        if method == "cnn" and self._cnn is None:
            raise UserError(f"cnn method not available: {self.note}")
        analysis = analyse_tray(image_bgr, spec, roi=roi or self.roi, method=method, config=self.config,
                                cnn=self._cnn if method == "cnn" else None, source=source)
        return Classified(analysis, decide(analysis.cells, policy))

    @property
    def cnn(self):
        """The loaded CNN (None with the threshold method): what a model switch returns to."""
        return self._cnn

    def use(self, method: str, note: str, cnn) -> None:
        """review (issue 13): host/models.py switches the classifier between trays."""
        self.method, self.note, self._cnn = method, note, cnn


def _choose_method(config: ClassifierConfig, model_path: str | None):
    """(method, note for the operator, loaded CNN or None)."""
    if config.method == "threshold" and not model_path:
        return "threshold", "threshold method (configured)", None
    path = Path(model_path or config.model_path)
    if not path.is_absolute() and not path.exists():
        path = Path(__file__).resolve().parents[1] / path
    if not path.exists():
        if model_path:
            raise UserError(f"--model {model_path}: no such checkpoint (train one with `cullreplant train`)")
        return "threshold", f"no CNN checkpoint at {path}: using the threshold method", None
    from classifier.cnn.inference import CellClassifier

    return "cnn", f"CNN {path.name}", CellClassifier.load(path)


def cell_records(classified: Classified, *, action_override: dict[int, str] | None = None) -> list[CellRecord]:
    """Rows for the records' cells table (one round)."""
    override = action_override or {}
    out = []
    for cell, decision in zip(classified.analysis.cells, classified.decisions, strict=True):
        out.append(
            CellRecord(
                idx=cell.index, row=cell.row, col=cell.col, cls=cell.cls, confidence=cell.confidence,
                probabilities=cell.probabilities, leaf_area_mm2=cell.features.get("leaf_area_mm2"),
                leaf_area_px=cell.features.get("leaf_area_px"), unsure=decision.unsure,
                action=override.get(cell.index, decision.action), reason=decision.reason,
            )
        )
    return out


def analysis_dict(classified: Classified, *, image_id: str | None, raw_image_id: str | None = None,
                  capture_seq: int | None = None, tray_id: int | None = None, round_no: int = 0,
                  t_s: float | None = None) -> dict:
    """What the dashboard's image panel shows: boxes are in the rectified picture (`image_id`)."""
    analysis = classified.analysis
    cells = []
    for cell, decision in zip(analysis.cells, classified.decisions, strict=True):
        cells.append({
            "row": cell.row,
            "col": cell.col,
            "index": cell.index,
            "class": cell.cls,
            "confidence": round(float(cell.confidence), 4),
            "probabilities": {k: round(float(v), 4) for k, v in cell.probabilities.items()},
            "leaf_area_mm2": round(float(cell.features.get("leaf_area_mm2", 0.0)), 2),
            "leaf_area_px": int(cell.features.get("leaf_area_px", 0)),
            "box_px": [int(v) for v in cell.box_px],
            "action": decision.action,
            "unsure": decision.unsure,
            "flagged": decision.unsure,
            "reason": decision.reason,
            "doubt": getattr(cell, "doubt", ""),  # review (issue 13)
        })
    counts = {name: sum(1 for c in analysis.cells if c.cls == name) for name in CLASSES}
    return {
        "image_id": image_id,
        "raw_image_id": raw_image_id,
        "image_px": [int(analysis.rectified.shape[1]), int(analysis.rectified.shape[0])],
        "tray": {"name": analysis.spec.name, "rows": analysis.spec.rows, "cols": analysis.spec.cols},
        "tray_id": tray_id,
        "capture_seq": capture_seq,
        "round": round_no,
        "t_s": t_s,
        "method": analysis.method,
        "mm_per_px": float(analysis.mm_per_px),
        "roi_corners_px": [[round(float(x), 1), round(float(y), 1)] for x, y in analysis.roi_corners_px],
        "counts": counts,
        "cull": sorted(classified.cull),
        "flagged": sorted(d.index for d in classified.decisions if d.unsure),
        "cells": cells,
        "timing_ms": {k: round(float(v), 2) for k, v in analysis.timing_ms.items()},
        "review": analysis.review.to_dict(),  # review (issue 13)
        "grid": {"mode": analysis.grid_mode, "reason": analysis.grid_reason},  # review (issue 13)
    }
