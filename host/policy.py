"""The cull decision: which cells of a classified tray are culled and replanted.

The classifier gives each cell a class and a confidence. Confident cells of a cull class are
culled and confident healthy cells are kept; a cell below `cull.confidence_min` is unsure, and
the operator's rule (`cull.unsure_action`) decides it: culling an unsure cell costs at most a
supply seedling, keeping it may leave a failed cell in the tray. Either way it is flagged so a
person can look at it and, over time, correct the model.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from core.config import CullConfig


@dataclass(frozen=True)
class CellDecision:
    index: int
    action: str  # "cull" | "keep"
    unsure: bool
    reason: str

    @property
    def cull(self) -> bool:
        return self.action == "cull"


def decide_cell(index: int, cls: str | None, confidence: float | None, policy: CullConfig) -> CellDecision:
    """One cell: a missing class or confidence (a cell the vision could not read) counts as unsure."""
    unsure = cls is None or confidence is None or confidence < policy.confidence_min
    wanted = cls in policy.classes
    if not unsure:
        return CellDecision(index, "cull" if wanted else "keep", False, f"{cls} ({confidence:.2f})")
    shown = "unreadable" if cls is None or confidence is None else f"{cls} at {confidence:.2f} < {policy.confidence_min:.2f}"
    return CellDecision(index, policy.unsure_action, True, f"unsure ({shown}): {policy.unsure_action} by rule")


def decide(cells: Iterable, policy: CullConfig) -> list[CellDecision]:
    """Decisions for analysed cells (anything with .index, .cls, .confidence), in their order. A cell whose
    measured evidence disagrees with its class (`.doubt`) is unsure whatever the confidence (review, issue 13)."""
    return [_doubted(c, policy) if getattr(c, "doubt", "") else decide_cell(c.index, c.cls, c.confidence, policy)
            for c in cells]


def _doubted(cell, policy: CullConfig) -> CellDecision:
    return CellDecision(cell.index, policy.unsure_action, True,
                        f"unsure ({cell.cls}, but {cell.doubt}): {policy.unsure_action} by rule")


def cull_set(decisions: Iterable[CellDecision]) -> frozenset[int]:
    return frozenset(d.index for d in decisions if d.cull)

