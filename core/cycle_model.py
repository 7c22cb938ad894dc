"""How long the PLC's cycle takes, without running it: the step table (core.cycle) timed with the
axes' profiles (core.motion) and, for a blended cycle, the clearance rules solved for time
(core.clearance), every step starting on a scan as the sequencer starts them.

It times the cycle in which every grip holds: what a job costs when it goes well. The
operating-point search (core.operating_point) and the host's path order use it; the emulator
measures the real thing (bench/bench_speed.py compares the two).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from core.clearance import Clearances, Zone, enter_s, xy_start_after_s, z_start_after_s
from core.config import MachineConfig
from core.cycle import CYCLE, RELEASE, STEP_INDEX, Step
from core.motion import MotionProfile, xy_move_s
from core.tray import TraySpec

Point = tuple[float, float]
# The steps of a cell's cycle by what the cell needs (as the sequencer walks them): every grip holding; a cavity left
# with no plug (from the supply on); a plug that stays put (pulled, the empty jaw opened, on to the next cell).
CYCLE_PARTS: dict[str, tuple[Step, ...]] = {
    "full": CYCLE,
    "replant": CYCLE[STEP_INDEX["to_supply"]:],
    "cull_failed": (*CYCLE[:STEP_INDEX["lift_cull"] + 1], RELEASE),
}


@dataclass(frozen=True)
class Working:
    """The working parameters a cycle runs at (the PLC's x/y/z_speed_mm_s and picking depth)."""

    x_speed_mm_s: float
    z_speed_mm_s: float
    depth_mm: float
    y_speed_mm_s: float | None = None  # None: as X

    @classmethod
    def from_config(cls, config: MachineConfig) -> Working:
        a = config.axes
        return cls(a.x.working_speed_mm_s, a.z.working_speed_mm_s, config.pick.picking_depth_mm, a.y.working_speed_mm_s)


class CycleModel:
    """One tray size on one machine: where everything is, and the time of each cycle."""

    def __init__(self, config: MachineConfig, spec: TraySpec, working: Working, *, motion: str | None = None,
                 supply_order: str | None = None) -> None:
        self.config, self.spec, self.working = config, spec, working
        self.motion = motion or config.plc.motion
        self.supply_order = supply_order or config.cull.supply_order
        self.scan_s = config.plc.scan_s
        self.work = config.work_station.frame(spec, config.tray)
        self.supply = config.supply.frame(spec, config.tray)
        self.discard: Point = (config.discard.x_mm, config.discard.y_mm)
        pick = config.pick
        work_top, supply_top = config.work_station.z_top_mm, config.supply.z_top_mm
        self.tops = {"cell": work_top, "supply": supply_top}
        self.clearances = Clearances(min(work_top, supply_top), pick.safe_height_mm, pick.plug_clearance_mm,
                                     max(0.0, spec.depth_mm - working.depth_mm))
        self.travel_z = self.clearances.envelope(True).floor_z_mm  # the layout's travel plane
        self.drop_z = max(self.travel_z, config.discard.z_open_mm)
        axes = config.axes
        self.axes = {"x": axes.x, "y": axes.y, "z": axes.z}
        y_speed = working.y_speed_mm_s if working.y_speed_mm_s is not None else working.x_speed_mm_s
        self.speeds = {
            "travel": (axes.x.travel_speed_mm_s, axes.y.travel_speed_mm_s, axes.z.travel_speed_mm_s),
            "working": (working.x_speed_mm_s, y_speed, working.z_speed_mm_s),
        }
        self.speeds["cull_carry"] = self.speeds[pick.cull_carry]
        self._supply_xy: list[Point] | None = None
        self.half = min(spec.cell_top_x_mm, spec.cell_top_y_mm) / 2
        margin = 10.0  # plc_emulator.sequencer.DISCARD_MARGIN_MM
        self.discard_half = (max(0.0, config.discard.size_x_mm / 2 - margin), max(0.0, config.discard.size_y_mm / 2 - margin))

    # ---- geometry ------------------------------------------------------------------------------
    def cell_xy(self, index: int) -> Point:
        cell = self.spec.cell_at(index)
        return self.work.machine_xy(cell.row, cell.col)

    def supply_xy(self, index: int) -> Point:
        if self._supply_xy is None:
            self._supply_xy = [self.supply.machine_xy(c.row, c.col) for c in self.spec.cells()]
        return self._supply_xy[index]

    def _profile(self, axis: str, start: float, end: float, speed: float) -> MotionProfile:
        cfg = self.axes[axis]
        return MotionProfile.trapezoid(start, end, min(speed, cfg.max_speed_mm_s), cfg.accel_mm_s2)

    def _ceil(self, t_s: float) -> float:
        return math.ceil(t_s / self.scan_s - 1e-9) * self.scan_s

    def _done(self, t_s: float) -> float:
        """When the next step may start after a move or jaw action that ends at t_s: on the scan that sees it
        (sequential), or at once (blended: the motion controller buffers the next move, as the sequencer does)."""
        return t_s if self.motion == "blended" else self._ceil(t_s)

    # ---- the supply choice (the PLC's rule) ----------------------------------------------------
    def choose_supply(self, taken: set[int], cell_xy: Point, here: Point) -> int:
        free = [i for i in range(self.spec.cell_count) if i not in taken]
        if self.supply_order == "row-major" or len(free) == 1:
            return free[0]

        ax, ay = self.axes["x"], self.axes["y"]
        accels = (ax.accel_mm_s2, ay.accel_mm_s2)
        travel, carry = ((min(s[0], ax.max_speed_mm_s), min(s[1], ay.max_speed_mm_s)) for s in
                         (self.speeds["travel"], self.speeds["working"]))
        return min(free, key=lambda i: (xy_move_s(here, self.supply_xy(i), travel, accels)
                                        + xy_move_s(self.supply_xy(i), cell_xy, carry, accels), i))

    # ---- a job ---------------------------------------------------------------------------------
    def job_s(self, cells: Sequence[int], *, start: tuple[float, float, float] | None = None,
              taken: set[int] | None = None, kind: str = "full") -> list[float]:
        """Each cell's cycle in seconds, cells worked in this order. `kind`: "full", every grip holding; "replant",
        a cell with no plug left (its cycle starts at the supply, as the sequencer's replant-only cells); "cull_failed",
        a plug that stays in its cell (pulled once, the jaw opened, on to the next cell). `taken`: the supply cells
        used before the job; a set given is updated in place (the count a next job starts from)."""
        taken = set() if taken is None else taken
        if not cells:
            return []
        if kind not in CYCLE_PARTS:
            raise ValueError(f"cycle kind {kind!r}: use {', '.join(CYCLE_PARTS)}")
        steps = CYCLE_PARTS[kind]
        here = start or (*self.cell_xy(cells[0]), self.travel_z)  # default: over the first cell at the travel plane
        state = _Timeline(self, here)
        starts = []
        for index in cells:
            cell_xy = self.cell_xy(index)
            if len(taken) >= self.spec.cell_count:
                taken.clear()  # a fresh supply tray
            supply = None
            for step in steps:
                if step.name == "to_supply":
                    supply = self.choose_supply(taken, cell_xy, state.xy)
                    taken.add(supply)
                if step.target == "supply":
                    x, y = self.supply_xy(supply)
                    target, zone = (x, y), Zone(x, y, self.half, self.half, self.tops["supply"])
                elif step.target == "cell":
                    target, zone = cell_xy, Zone(*cell_xy, self.half, self.half, self.tops["cell"])
                else:
                    target, zone = self.discard, None
                state.run(step, target, zone)
                if step is steps[0]:
                    starts.append(state.step_start)
        starts.append(state.end_s())
        return [b - a for a, b in zip(starts, starts[1:], strict=False)]

    def retry_s(self, cells: Sequence[int]) -> tuple[float, float]:
        """(regrip, refetch) seconds of the PLC's own retries, averaged over `cells` (closed form, every move from rest):
        a plug that stayed put: open, down at travel speed, close, lift at the working speed; a seedling lost on the
        way: open over the cell, to the supply (its mean cell: each is used once per supply tray), down, close, lift,
        carry back. Cheap enough for the operating-point search, which calls it for every candidate."""
        jaw, scan = self.config.jaw, self.scan_s
        pick_z = self.tops["cell"] + self.working.depth_mm
        z_travel, z_work = self.speeds["travel"][2], self.speeds["working"][2]
        stroke_s = (self._profile("z", self.travel_z, pick_z, z_travel).duration_s
                    + self._profile("z", pick_z, self.travel_z, z_work).duration_s)
        regrip_s = jaw.open_time_s + jaw.close_time_s + stroke_s + 4 * scan
        n = self.spec.cell_count
        supply = (sum(self.supply_xy(i)[0] for i in range(n)) / n, sum(self.supply_xy(i)[1] for i in range(n)) / n)
        ax, ay = self.axes["x"], self.axes["y"]
        accels = (ax.accel_mm_s2, ay.accel_mm_s2)
        travel, carry = ((min(v[0], ax.max_speed_mm_s), min(v[1], ay.max_speed_mm_s)) for v in (self.speeds["travel"], self.speeds["working"]))
        legs = [xy_move_s(self.cell_xy(i), supply, travel, accels) + xy_move_s(supply, self.cell_xy(i), carry, accels) for i in cells]
        refetch_s = regrip_s + sum(legs) / max(1, len(legs)) + 2 * scan
        return regrip_s, refetch_s

    def z_of(self, step: Step) -> float:
        if step.target == "travel":
            return self.travel_z
        if step.target == "drop":
            return self.drop_z
        top = self.tops["supply"] if step.phase == "fetch" else self.tops["cell"]
        return top + self.working.depth_mm


class _Timeline:
    """The sequencer's timing: each step starts on a scan once the last has ended (blended: the instant it
    ended, a buffered move), or earlier, on a scan, where a blend rule allows; X/Y, Z and the jaw each run one
    thing at a time."""

    def __init__(self, model: CycleModel, here: tuple[float, float, float]) -> None:
        self.m = model
        self.xy: Point = (here[0], here[1])
        self.z = here[2]
        self.step_start = 0.0  # when the step in hand started (the next one starts at or after it)
        self.xy_free = self.z_free = self.jaw_free = 0.0
        self.last: tuple[str, float, object] | None = None  # (action, start, profiles) of the last motion step
        self.jaw_closed = False
        self.zone_now: Zone | None = None
        self.last_xy: tuple[str, float, tuple[MotionProfile, MotionProfile]] | None = None

    def run(self, step: Step, target: Point, target_zone: Zone | None) -> None:
        """Time one step; target and target_zone: where an XY step goes and that cell's zone."""
        m = self.m
        blended = m.motion == "blended"
        idle = max(self.xy_free, self.z_free, self.jaw_free, self.step_start)
        if step.action in ("close", "open"):
            start = idle
            if blended and step.action == "open" and step.phase == "discard" and self.last_xy is not None:
                start = min(idle, max(self.z_free, self.jaw_free, self.step_start, m._ceil(self.last_xy[1] + self._in_box_s())))
            duration = m.config.jaw.close_time_s if step.action == "close" else m.config.jaw.open_time_s
            if (step.action == "close") != self.jaw_closed:
                self.jaw_free = m._done(start + duration)
            self.jaw_closed = step.action == "close"
            self.step_start = start
            return
        speeds = m.speeds[step.speed]
        zone = self.zone_now
        envelope = m.clearances.envelope(self.jaw_closed, (zone,) if zone else ())
        start = idle
        if step.action == "xy":
            px = m._profile("x", self.xy[0], target[0], speeds[0])
            py = m._profile("y", self.xy[1], target[1], speeds[1])
            last = self.last
            if blended and last and last[0] == "z" and zone is not None and last[2].end_mm < last[2].start_mm:
                after = xy_start_after_s(envelope, last[2], px, py, zone)
                start = min(idle, max(self.xy_free, self.jaw_free, self.step_start, m._ceil(last[1] + after)))
            self.xy_free = m._done(start + max(px.duration_s, py.duration_s))
            self.xy, self.zone_now = target, target_zone
            self.last = self.last_xy = ("xy", start, (px, py))
        else:
            end = m.z_of(step)
            pz = m._profile("z", self.z, end, speeds[2])
            if blended and self.last and self.last[0] == "xy":
                after = 0.0 if pz.end_mm <= envelope.floor_z_mm else None
                if zone is not None:
                    after = z_start_after_s(envelope, pz, *self.last[2], zone)
                if after is not None:
                    start = min(idle, max(self.z_free, self.jaw_free, self.step_start, m._ceil(self.last[1] + after)))
            self.z_free = m._done(start + pz.duration_s)
            self.z = end
            self.last = ("z", start, pz)
        self.step_start = start

    def _in_box_s(self) -> float:
        """When the last XY move is over the discard box's release area for good."""
        _, _, (px, py) = self.last_xy
        hx, hy = self.m.discard_half
        x, y = self.m.discard
        if abs(px.end_mm - x) > hx or abs(py.end_mm - y) > hy:
            return max(px.duration_s, py.duration_s)
        return max(enter_s(px, x, hx), enter_s(py, y, hy))

    def end_s(self) -> float:
        return max(self.xy_free, self.z_free, self.jaw_free, self.step_start)
