"""Where each step of the cycle goes and how fast: machine XY of a work or supply cell, the Z of a
step, the speed sets, an XY target's blend zone, and the supply seedling cull.supply_order picks.

From the job's layout and options and the gantry's axis limits alone: the sequencer says which cell
is in hand, this turns it into positions and speeds.
"""

from __future__ import annotations

from core.cycle import Step
from core.motion import xy_move_s
from plc_emulator.blend import BlendGuide
from plc_emulator.gantry import Gantry
from plc_emulator.layout import Layout
from plc_emulator.supply import SupplyTray


class CycleTargets:
    def __init__(self, layout: Layout, gantry: Gantry, supply: SupplyTray, options, blending: BlendGuide) -> None:
        self.layout, self.gantry, self.supply, self.options, self.blending = layout, gantry, supply, options, blending

    def speeds(self, which: str) -> tuple[float, float, float]:
        if which == "cull_carry":
            which = self.options.cull_carry
        return self.options.working_speeds_mm_s if which == "working" else self.options.travel_speeds_mm_s

    def xy_speeds(self, which: str) -> tuple[float, float]:
        """The X and Y speeds a move will really run at (the axes' limits applied, as Axis.plan does)."""
        speeds, g = self.speeds(which), self.gantry
        return (min(speeds[0], g.x.cfg.max_speed_mm_s), min(speeds[1], g.y.cfg.max_speed_mm_s))

    def supply_xy(self, index: int) -> tuple[float, float]:
        cell = self.supply.spec.cell_at(index)
        return self.layout.supply.machine_xy(cell.row, cell.col)

    def work_xy(self, index: int) -> tuple[float, float]:
        cell = self.layout.spec.cell_at(index)
        return self.layout.work.machine_xy(cell.row, cell.col)

    def z(self, step: Step) -> float:
        layout = self.layout
        z = {"travel": layout.travel_z_mm, "drop": layout.drop_z_mm}.get(step.target)
        if z is None:
            z = layout.supply_pick_z_mm if step.phase == "fetch" else layout.work_pick_z_mm
        return z

    def zone_of(self, target: str, supply_cell: int | None, work_cell: int | None):
        """The zone of an XY step's target: the work cell in hand, the supply cell chosen, or none (the discard box)."""
        if target == "supply" and supply_cell is not None:
            return self.blending.cell_zone(self.supply.spec, "supply", supply_cell)
        if target == "cell" and work_cell is not None:
            return self.blending.cell_zone(self.layout.spec, "cell", work_cell)
        return None

    def choose_supply(self, work_cell: int) -> int:
        """cull.supply_order's choice for `work_cell`: the fetch from here and the carry to the cell, timed."""
        g = self.gantry
        here, target = (g.x.mm, g.y.mm), self.work_xy(work_cell)  # the discard box, or wherever a replant-only cycle starts
        accels = (g.x.cfg.accel_mm_s2, g.y.cfg.accel_mm_s2)
        travel, carry = (self.xy_speeds(w) for w in ("travel", "working"))
        return self.supply.choose(self.options.supply_order, self.supply_xy,
                                  lambda xy: xy_move_s(here, xy, travel, accels) + xy_move_s(xy, target, carry, accels))

    def supply_problem(self, supply_present: bool) -> str | None:
        """The alarm a fetch must wait on: a supply tray of another size, or none left."""
        if not self.supply.fits(self.layout.spec):
            return "SUPPLY_WRONG_SIZE"
        if not supply_present or self.supply.remaining <= 0:
            return "SUPPLY_EXHAUSTED"
        return None
