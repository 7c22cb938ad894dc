"""Scoring trays at the outfeed against their truth, with the paper's formulas (core.metrics).

S counts the cells that were unqualified (a class the line culls, by default empty and weak)
when the tray came in. A culling failure (S1) is such a cell whose original plug is still
there at the outfeed, whatever the reason (not detected, or the pick failed); a replanting
failure (S2) is one whose plug was removed but which does not end with an upright healthy
seedling. H comes from the masses of the plugs actually replanted into the tray. Given the
host's predictions (one class per cell), the classification accuracy against the intake truth.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass

from conveyor.trays import WorldTray
from core.metrics import CullCounts, accuracy_pct, breakage_pct, mean_pct, total
from scene import CellTruth


def upright_healthy(cell: CellTruth) -> bool:
    return cell.cls == "healthy" and cell.plug and not cell.fallen


@dataclass(frozen=True)
class TrayScore:
    tray_id: int
    spec: str
    cells: int
    failed_cells: int  # S
    not_culled: int  # S1
    replant_failed: int  # S2
    healthy_culled: int  # healthy at intake, original plug removed (a false cull)
    ok_at_outfeed: int  # cells with an upright healthy seedling at the end
    replanted_mass_g: float
    replanted_mass_after_g: float
    q1_pct: float | None
    q2_pct: float | None
    q_pct: float | None
    h_pct: float | None
    accuracy_pct: float | None  # of the predictions, when given

    @property
    def counts(self) -> CullCounts:
        return CullCounts(self.failed_cells, self.not_culled, self.replant_failed)

    def to_dict(self) -> dict:
        return asdict(self)


def score_tray(tray: WorldTray, cull_classes: Sequence[str] = ("empty", "weak"),
               predictions: Sequence[str] | None = None) -> TrayScore:
    failed = not_culled = replant_failed = healthy_culled = 0
    for intake, now, original in zip(tray.intake, tray.cells, tray.original, strict=True):
        if intake.cls in cull_classes:
            failed += 1
            if original:
                not_culled += 1
            elif not upright_healthy(now):
                replant_failed += 1
        elif not original:
            healthy_culled += 1
    counts = CullCounts(failed, not_culled, replant_failed)
    before = sum(m[0] for m in tray.plug_masses_g)
    after = sum(m[1] for m in tray.plug_masses_g)
    accuracy = None
    if predictions is not None:
        if len(predictions) != len(tray.intake):
            raise ValueError(f"tray {tray.tray_id}: {len(predictions)} predictions for {len(tray.intake)} cells")
        correct = sum(p == t.cls for p, t in zip(predictions, tray.intake, strict=True))
        accuracy = accuracy_pct(correct, len(tray.intake))
    return TrayScore(
        tray_id=tray.tray_id,
        spec=tray.spec.name,
        cells=len(tray.cells),
        failed_cells=failed,
        not_culled=not_culled,
        replant_failed=replant_failed,
        healthy_culled=healthy_culled,
        ok_at_outfeed=sum(upright_healthy(c) for c in tray.cells),
        replanted_mass_g=round(before, 3),
        replanted_mass_after_g=round(after, 3),
        q1_pct=counts.q1_pct,
        q2_pct=counts.q2_pct,
        q_pct=counts.q_pct,
        h_pct=breakage_pct(before, after) if before else None,
        accuracy_pct=accuracy,
    )


def summarize(scores: Iterable[TrayScore]) -> dict:
    """The paper's 'Average' rows (mean of per-tray percentages) and the pooled totals."""
    scores = list(scores)
    pooled = total(s.counts for s in scores)
    before = sum(s.replanted_mass_g for s in scores)
    after = sum(s.replanted_mass_after_g for s in scores)
    return {
        "trays": len(scores),
        "failed_cells": pooled.failed_cells,
        "not_culled": pooled.not_culled,
        "replant_failed": pooled.replant_failed,
        "healthy_culled": sum(s.healthy_culled for s in scores),
        "q1_pct_mean": mean_pct(s.q1_pct for s in scores),
        "q2_pct_mean": mean_pct(s.q2_pct for s in scores),
        "q_pct_mean": mean_pct(s.q_pct for s in scores),
        "h_pct_mean": mean_pct(s.h_pct for s in scores),
        "q1_pct_pooled": pooled.q1_pct,
        "q2_pct_pooled": pooled.q2_pct,
        "q_pct_pooled": pooled.q_pct,
        "h_pct_pooled": breakage_pct(before, after) if before else None,
        "accuracy_pct_mean": mean_pct(s.accuracy_pct for s in scores),
    }


def score_all(trays: Iterable[WorldTray], cull_classes: Sequence[str],
              predictions: Mapping[int, Sequence[str]] | None = None) -> list[TrayScore]:
    predictions = predictions or {}
    return [score_tray(t, cull_classes, predictions.get(t.tray_id)) for t in trays]
