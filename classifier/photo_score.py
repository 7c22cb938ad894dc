"""A classifier scored on labelled photographs the way the machine would use it: the whole pipeline, not cell crops.

`cullreplant eval` on a folder of cell images scores the network alone. What a nursery needs to know before it trusts
a model on its own trays is what the machine would do with them: the region and grid, the evidence rule, the unsure
cells and the tray review. So each labelled tray (labels.json, the `shared/data/real` format) goes through
`analyse_tray`, and each labelled cell is scored: 3-class, the cull decision (healthy kept vs the rest culled), and,
of the wrong cull decisions, how many the machine would act on blindly (a confident cell on a tray whose review is
not needed: a tray that needs review is held for the operator, an unsure cell goes by `cull.unsure_action`). Weak
for empty is no wrong action: both are culled and replanted. Cells marked `borderline` (small plants a stricter
standard could call weak) are counted apart, as the labels ask.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from core.config import CLASSES


@dataclass
class PhotoScore:
    clear: int = 0
    right: int = 0
    cull_right: int = 0
    wrong_decisions_acted_on: int = 0
    borderline: int = 0
    borderline_right: int = 0
    trays: int = 0
    trays_for_review: int = 0
    refused: list[str] = field(default_factory=list)  # trays the pipeline could not cut, with the reason
    refused_clear_cells: int = 0  # their clear labelled cells: not scored, never right
    confusion: Counter = field(default_factory=Counter)  # (true, predicted) -> clear cells
    wrong: list[dict] = field(default_factory=list)
    per_tray: list[dict] = field(default_factory=list)

    def add(self, name: str, truth: dict[tuple[int, int], dict], analysis, confidence_min: float) -> None:
        """One analysed tray against its labels (cells the labels do not name are not scored)."""
        self.trays += 1
        held = bool(analysis.review.needed)
        self.trays_for_review += held
        tray_clear = tray_right = 0
        for cell in analysis.cells:
            label = truth.get((cell.row, cell.col))
            if label is None:
                continue
            true, said = label["class"], cell.cls
            if label.get("borderline"):
                self.borderline += 1
                self.borderline_right += said == true
                continue
            self.clear += 1
            tray_clear += 1
            self.confusion[(true, said)] += 1
            decided_right = (said == "healthy") == (true == "healthy")
            self.cull_right += decided_right
            if said == true:
                self.right += 1
                tray_right += 1
                continue
            acted = not held and cell.confidence >= confidence_min
            self.wrong_decisions_acted_on += acted and not decided_right
            self.wrong.append({"tray": name, "row": cell.row, "col": cell.col, "true": true, "predicted": said,
                               "confidence": round(cell.confidence, 3), "cull_decision_wrong": not decided_right,
                               "acted_on": acted,  # confident, on a tray not held for review
                               "why": cell.overruled or cell.doubt or ""})
        self.per_tray.append({"tray": name, "clear_cells": tray_clear, "right": tray_right, "grid": analysis.grid_mode,
                              "review": analysis.review.to_dict()})

    def to_dict(self) -> dict:
        def share(n: int) -> float | None:
            return round(n / self.clear, 4) if self.clear else None

        return {
            "clear_cells": self.clear, "accuracy": share(self.right), "cull_decision_accuracy": share(self.cull_right),
            "wrong_decisions_acted_on_blindly": self.wrong_decisions_acted_on,
            "borderline_cells": self.borderline, "borderline_right": self.borderline_right,
            "trays": self.trays, "trays_for_review": self.trays_for_review, "refused": list(self.refused),
            "refused_clear_cells": self.refused_clear_cells,
            "confusion_matrix": {"classes": list(CLASSES),
                                 "counts": [[self.confusion[(t, p)] for p in CLASSES] for t in CLASSES]},
            "misclassified": list(self.wrong), "per_tray": list(self.per_tray),
        }


def score_photographs(trays: Iterable, analyse: Callable, confidence_min: float, refusals: tuple[type[Exception], ...]) -> PhotoScore:
    """Every labelled tray (`PhotoTray` with truth) through `analyse(tray)`; a tray it refuses with one of `refusals`
    (a region with no tray grid, an unreadable picture) is listed with the reason and its cells are not scored."""
    score = PhotoScore()
    for tray in trays:
        name = f"{tray.image_path.parent.name}/{tray.image_path.name} {tray.spec.rows}x{tray.spec.cols}"
        try:
            analysis = analyse(tray)
        except refusals as exc:
            score.refused.append(f"{name}: {exc}")
            score.refused_clear_cells += sum(1 for label in (tray.truth or {}).values() if not label.get("borderline"))
            continue
        score.add(name, tray.truth or {}, analysis, confidence_min)
    return score
