"""What a blended cycle needs to know about one job: its clearances, the cell the head is over, the
discard box's release area, and the `Blend` a move hands the gantry's interlock (core.clearance's rules).

The sequencer decides *when* to try a blend (which steps may overlap); this says whether the geometry
allows it, from the job's layout and parameters alone.
"""

from __future__ import annotations

from core.clearance import Clearances, Zone
from core.tray import TraySpec
from plc_emulator.gantry import Blend, Gantry
from plc_emulator.layout import Layout

DISCARD_MARGIN_MM = 10.0  # a plug let go while the head still moves lands this far inside the box's walls at least


def discard_release_half_mm(discard) -> tuple[float, float]:
    """Half-sizes of the area over the discard box where a blended cycle may open the jaw."""
    return (max(0.0, discard.size_x_mm / 2 - DISCARD_MARGIN_MM), max(0.0, discard.size_y_mm / 2 - DISCARD_MARGIN_MM))


class BlendGuide:
    def __init__(self, layout: Layout, gantry: Gantry, *, enabled: bool, safe_height_mm: float, plug_clearance_mm: float,
                 picking_depth_mm: float, discard_half_mm: tuple[float, float]) -> None:
        self.layout, self.gantry, self.enabled = layout, gantry, enabled
        self.depth_mm = picking_depth_mm
        self.clearances = Clearances(min(layout.work_pick_z_mm, layout.supply_pick_z_mm) - picking_depth_mm,
                                     safe_height_mm, plug_clearance_mm, max(0.0, layout.spec.depth_mm - picking_depth_mm))
        self.discard = Zone(*layout.discard_xy_mm, discard_half_mm[0], discard_half_mm[1], layout.drop_z_mm)
        self.zone_now: Zone | None = None  # the cell the head is over (where it may be low)

    def blend(self, zone: Zone | None) -> Blend | None:
        """What a move must clear, with the jaw as it is now (closed: carrying)."""
        if not self.enabled:
            return None
        return Blend(self.clearances.envelope(self.gantry.jaw.closed, (zone,) if zone else ()), zone)

    def cell_zone(self, spec: TraySpec, station: str, index: int) -> Zone:
        """The opening of a cell at the work station ("cell") or the supply ("supply") as a square zone."""
        layout = self.layout
        frame, pick_z = (layout.supply, layout.supply_pick_z_mm) if station == "supply" else (layout.work, layout.work_pick_z_mm)
        cell = spec.cell_at(index)
        x, y = frame.machine_xy(cell.row, cell.col)
        half = min(spec.cell_top_x_mm, spec.cell_top_y_mm) / 2
        return Zone(x, y, half, half, pick_z - self.depth_mm)

    def over_discard_for_good(self, now_s: float) -> bool:
        """The head is over the discard box's release area and stays there until X and Y stop."""
        d, g = self.discard, self.gantry
        for axis, centre, half in ((g.x.underway(now_s), d.x_mm, d.half_x_mm), (g.y.underway(now_s), d.y_mm, d.half_y_mm)):
            if abs(axis.position(0.0) - centre) > half or abs(axis.end_mm - centre) > half:
                return False
        return True
