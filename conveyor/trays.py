"""A tray in the bench world: its truth at intake, its truth now, and what the machine did to each cell.

The world's truth changes only by what the machine does (conveyor.jaw): a successful cull
empties a cavity, a replant fills it. Each cell remembers whether its original plug is still
there and how often it was replanted, so that at the outfeed the tray can be scored against
its intake truth (conveyor.scoring).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from conveyor.line import TrayBody
from conveyor.placement import BeltPlacement, Pose
from conveyor.source import TrayPlan
from scene import CellTruth


@dataclass
class WorldTray:
    tray_id: int
    plan: TrayPlan
    placement: BeltPlacement
    cells: list[CellTruth] = field(default_factory=list)
    original: list[bool] = field(default_factory=list)  # the intake plug still sits in the cell
    replants: list[int] = field(default_factory=list)
    culls: list[list[str]] = field(default_factory=list)  # per cell, each plug the jaw pulled out: "original <cls>" or
    # "replant <cls>" ("replant fallen" for a seedling planted fallen): the bench's check that no cell is culled twice
    plug_masses_g: list[tuple[float, float]] = field(default_factory=list)  # replanted plugs: (picked, planted)
    captures: list[int] = field(default_factory=list)
    location: str = "queued"  # queued | belt | left | removed
    body: TrayBody | None = None
    left_at_s: float | None = None

    def __post_init__(self) -> None:
        if not self.cells:
            self.cells = list(self.plan.truth)
            self.original = [True] * len(self.cells)
            self.replants = [0] * len(self.cells)
        if not self.culls:
            self.culls = [[] for _ in self.cells]

    @property
    def spec(self):
        return self.plan.spec

    @property
    def intake(self) -> tuple[CellTruth, ...]:
        return self.plan.truth

    def pose(self) -> Pose:
        body = self.body
        return self.placement.pose(body.lead_mm, body.lateral_mm, body.skew_deg)

    def summary(self) -> dict:
        body = self.body
        return {
            "tray_id": self.tray_id,
            "label": self.plan.label,
            "spec": self.spec.name,
            "location": self.location,
            "lead_mm": round(body.lead_mm, 3) if body is not None and self.location == "belt" else None,
            "captures": list(self.captures),
            "moisture_pct": round(self.plan.moisture_pct, 2),
        }

    def truth_dict(self) -> dict:
        out = self.summary()
        out["material"] = self.plan.material
        out["cells"] = [
            {"index": i, "row": i // self.spec.cols + 1, "col": i % self.spec.cols + 1,
             "intake": self.intake[i].cls, "now": _describe(cell), "original_plug": self.original[i],
             "replants": self.replants[i], "culls": list(self.culls[i])}
            for i, cell in enumerate(self.cells)
        ]
        return out


def _describe(cell: CellTruth) -> str:
    if not cell.plug and not cell.has_plant:
        return "no plug"
    if cell.fallen:
        return "fallen"
    return cell.cls
