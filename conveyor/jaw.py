"""What the jaw really grips, carries and lets go of: the only way the world's truth changes.

The PLC commands the jaw closed or open and moves the head; it learns what happened only from
the closed-loop jaw's gripping input. Here the world decides, by the pick physics the PLC
engineer calibrated (core.pick_model.PickPhysics), following its rules of when to draw:

- closing at picking depth in a work-tray cell: the cull succeeds (the plug comes out with the
  jaw, the cavity is left without substrate) or fails (the jaw holds it until it lifts, then the
  plug slips back and stays as it was);
- closing in a supply cell: the seedling comes out; its replant outcome is drawn now ("ok",
  "dropped" on the way once the head has left the supply tray, or "fell" over when planted),
  and so is the share of its substrate it loses (H);
- opening over the discard box drops what is held into it; over an emptied cavity it plants;
  anywhere else it falls on the machine bed.

The jaw must be grip_depth_min_mm into a cell and within centring_tolerance of its centre to
take hold; a jaw that closes on a wall or above the cells grips nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from conveyor.placement import Pose
from conveyor.supply import SupplyTable
from conveyor.trays import WorldTray
from core.config import MachineConfig
from core.pick_model import PickPhysics
from core.plant_io import PlantOutputs
from scene import CellTruth

TAPER = 0.6  # a plug's volume against the box of its cell opening times the depth


@dataclass
class Held:
    truth: CellTruth
    kind: str  # "plug" (culled), "slipping" (a failed cull, still in its cell), "seedling" (from the supply)
    source: str  # where it came from, for the event log and the discard box
    tray_id: int = 0
    index: int = -1
    outcome: str = ""  # seedlings: ok | dropped | fell
    mass_g: float = 0.0
    breakage_pct: float = 0.0


class Surroundings(Protocol):
    """What the jaw can reach, as the world provides it."""

    config: MachineConfig
    supply: SupplyTable

    def work_tray_at(self, xy: tuple[float, float]) -> tuple[WorldTray, Pose] | None: ...

    def over_discard_box(self, xy: tuple[float, float]) -> bool: ...

    def into_discard_box(self, held: Held) -> None: ...

    def onto_floor(self, held: Held, why: str) -> None: ...

    def event(self, text: str) -> None: ...


class Jaw:
    def __init__(self, config: MachineConfig, physics: PickPhysics) -> None:
        self.config, self.physics = config, physics
        self.bench = config.conveyor.bench
        self.held: Held | None = None
        self.closed = False
        self.grips = self.culls = self.cull_failures = self.seedlings_taken = 0

    @property
    def gripping(self) -> bool:
        return self.closed and self.held is not None

    def step(self, world: Surroundings, out: PlantOutputs) -> None:
        xy = (out.x_mm, out.y_mm)
        if out.jaw_closed and not self.closed:
            self.closed = True
            self._close(world, out, xy)
        elif not out.jaw_closed and self.closed:
            self.closed = False
            self._open(world, xy)
        elif self.held is not None:
            self._carry(world, out, xy)

    # --- closing --------------------------------------------------------------------------
    def _close(self, world: Surroundings, out: PlantOutputs, xy) -> None:
        found = world.work_tray_at(xy)
        if found is not None:
            tray, pose = found
            index = self._cell(world, pose, out.z_mm - self.config.work_station.z_top_mm, xy, f"tray {tray.tray_id}")
            if index is not None:
                self._cull(world, out, tray, index, out.z_mm - self.config.work_station.z_top_mm)
            return
        supply = world.supply.tray
        if supply is not None and world.supply.present and supply.pose.contains(xy):
            depth = out.z_mm - self.config.supply.z_top_mm
            index = self._cell(world, supply.pose, depth, xy, f"supply tray {supply.serial}")
            if index is not None:
                self._take_seedling(world, out, index, depth)

    def _cell(self, world: Surroundings, pose: Pose, depth_mm: float, xy, where: str) -> int | None:
        if depth_mm < self.bench.grip_depth_min_mm:
            world.event(f"jaw closed {depth_mm:.1f} mm into {where}: too shallow to grip")
            return None
        hit = pose.cell_at(xy, self.bench.centring_tolerance)
        if hit is None:
            world.event(f"jaw closed on a cell wall of {where} at ({xy[0]:.1f}, {xy[1]:.1f})")
            return None
        return hit[0]

    def _speeds(self, out: PlantOutputs, depth_mm: float) -> tuple[float, float, float]:
        return out.carry_speed_x_mm_s, out.carry_speed_z_mm_s, max(0.0, depth_mm)

    def _cull(self, world: Surroundings, out: PlantOutputs, tray: WorldTray, index: int, depth_mm: float) -> None:
        cell = tray.cells[index]
        if not cell.plug:
            world.event(f"jaw closed in the empty cavity {index} of tray {tray.tray_id}: nothing to grip")
            return
        self.grips += 1
        ok = self.physics.cull_succeeds(tray.spec, *self._speeds(out, depth_mm), tray.plan.moisture_pct)
        source = f"tray {tray.tray_id} cell {index}"
        if ok:
            self.culls += 1
            self.held = Held(cell, "plug", source, tray.tray_id, index)
            origin = "original" if tray.original[index] else "replant"
            tray.culls[index].append(f"{origin} {'fallen' if cell.fallen else cell.cls}")
            tray.cells[index] = CellTruth.empty(plug=False, species=cell.species)
            tray.original[index] = False
        else:
            self.cull_failures += 1
            self.held = Held(cell, "slipping", source, tray.tray_id, index)

    def _take_seedling(self, world: Surroundings, out: PlantOutputs, index: int, depth_mm: float) -> None:
        supply = world.supply.tray
        seedling = supply.cells[index]
        if seedling is None:
            world.event(f"jaw closed in the emptied supply cell {index}: nothing to grip")
            return
        self.grips += 1
        self.seedlings_taken += 1
        speeds = self._speeds(out, depth_mm)
        moisture = self.bench.moisture_pct
        outcome = self.physics.replant_outcome(supply.spec, *speeds, moisture)
        breakage = self.physics.substrate_breakage_pct(supply.spec, *speeds, moisture)
        supply.cells[index] = None
        self.held = Held(seedling, "seedling", f"supply tray {supply.serial} cell {index}", 0, index, outcome,
                         plug_mass_g(supply.spec, self.bench.substrate_density_g_cm3), breakage)

    # --- carrying -------------------------------------------------------------------------
    def _carry(self, world: Surroundings, out: PlantOutputs, xy) -> None:
        held = self.held
        if held.kind == "slipping" and out.z_mm < self.config.work_station.z_top_mm:
            world.event(f"plug of {held.source} slipped from the jaw as it lifted: it stays in its cell")
            self.held = None
        elif held.kind == "seedling" and held.outcome == "dropped":
            supply = world.supply.tray
            if supply is None or not supply.pose.contains(xy):
                world.onto_floor(held, "dropped from the jaw on the way")
                self.held = None

    # --- opening --------------------------------------------------------------------------
    def _open(self, world: Surroundings, xy) -> None:
        held, self.held = self.held, None
        if held is None or held.kind == "slipping":
            return
        if world.over_discard_box(xy):
            world.into_discard_box(held)
            return
        found = world.work_tray_at(xy)
        hit = found[1].cell_at(xy, self.bench.centring_tolerance) if found else None
        if hit is None:
            world.onto_floor(held, "let go away from any cell or the discard box")
            return
        tray, index = found[0], hit[0]
        if tray.cells[index].plug:
            world.onto_floor(held, f"let go over the occupied cell {index} of tray {tray.tray_id}")
            return
        if held.kind == "plug":  # a culled plug put back where it came from (or elsewhere)
            tray.cells[index] = held.truth
            return
        tray.replants[index] += 1
        planted = held.truth if held.outcome == "ok" else held.truth.replace(cls="weak", fallen=True)
        tray.cells[index] = planted
        tray.plug_masses_g.append((held.mass_g, held.mass_g * (1 - held.breakage_pct / 100)))
        if held.outcome == "fell":
            world.event(f"seedling from {held.source} fell over when planted in cell {index} of tray {tray.tray_id}")


def plug_mass_g(spec, density_g_cm3: float) -> float:
    """A plug's wet substrate mass: the cell opening times the depth, tapered."""
    return spec.cell_top_x_mm * spec.cell_top_y_mm * spec.depth_mm * TAPER / 1000 * density_g_cm3
