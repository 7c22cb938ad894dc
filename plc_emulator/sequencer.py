"""The cull-discard-replant sequencer: the paper's order, as a step table the scan walks through.

For each cell of the cull mask, row 1 first and left to right in each row (Du, Gao & Si 2023,
section II): above the cell at the travel plane, down to picking depth, close, lift, over the
discard box, open, to the next supply cell (row-major from its first row), down, close, lift,
back to the emptied cell, down, open, lift. Each step starts when the previous one has
finished (all axes in position, jaw done), so the scan only has to look at one step.

The PLC knows a pick's outcome only from the jaw's gripping input (closed-loop jaw):
- no grip after lifting from the cell: the plug stayed put, a cull failure (the cell is not
  replanted); open the jaw and go on (or retry, pick.cull_retries);
- no grip after lifting from the supply: that supply cell was empty; take the next one;
- no grip on arriving over the emptied cell: the seedling fell on the way, a replant failure
  (or fetch another, pick.replant_retries).
An exhausted supply tray (or one of another size) stops the job with an alarm until the
operator puts a fresh one in place. Pause holds after the current step; stop finishes the
current cell and abandons the rest. An alarm suspends the job; after a reset it resumes
from the start of the interrupted phase, chosen by what the jaw then holds.

A job may name its own order of the cells (the host's optimized path); the paper's row-major
order is the default. The supply seedling is the supply tray's next row-major cell (the paper)
or, with cull.supply_order = "nearest", the one that makes the fetch and the carry quickest
for the cell in hand; `supply_cells` says which supply cell each cell got.

plc.motion = "blended" lets a rising Z overlap the XY move after it and a descending Z the
XY move before it, where core.clearance's rules prove the jaw and its load clear everything
below (the gantry's interlock checks the same rules); a grip check that fails, a release or
a supply problem always waits for the machine to stand still, as in the paper's sequential
cycle ("sequential", which stays step for step what it was). Blended moves are also buffered,
as a motion controller's are: a step that waits for the machine to stand still starts at the
instant it did (`Gantry.idle_since_s`), not on the next scan. A cell of the job's replant mask
has no plug left (a replant lost on the way left it empty, and the host retries it): its cycle starts at the supply, with no cull and no discard.
"""

from __future__ import annotations

from dataclasses import dataclass

from core.contract.vocabulary import CellResult
from core.cycle import CYCLE, RELEASE, STEP_INDEX, Step
from plc_emulator.blend import BlendGuide
from plc_emulator.cycle_targets import CycleTargets
from plc_emulator.gantry import Gantry
from plc_emulator.job_ledger import JobLedger
from plc_emulator.layout import Layout
from plc_emulator.supply import SUPPLY_ORDERS, SupplyTray

__all__ = ["CYCLE", "RELEASE", "STEP_INDEX", "Sequencer", "SequencerOptions", "Step"]

MOTIONS = ("sequential", "blended")


@dataclass(frozen=True)
class GripCheck:
    """What a missing grip after a step means, and where the sequencer goes next."""

    failure: CellResult | None  # None: not a failure of this cell
    retry_from: str
    retry_budget: str | None  # SequencerOptions field with the retries allowed; None: always go on (next supply cell)


CHECKS = {
    "cull": GripCheck(CellResult.CULL_FAILED, "descend_cull", "cull_retries"),
    "supply": GripCheck(None, "to_supply", None),
    "carry": GripCheck(CellResult.REPLANT_FAILED, "to_supply", "replant_retries"),
}

# Where a job suspended by an alarm resumes: by the phase it was in and whether the jaw holds a plug.
RESUME_AT = {
    ("cull", True): "to_discard",
    ("cull", False): "to_cell",
    ("discard", True): "to_discard",
    ("discard", False): "raise_discard",
    ("fetch", True): "to_cell_replant",
    ("fetch", False): "to_supply",
    ("place", True): "to_cell_replant",
    ("place", False): "lift_replant",
}


@dataclass(frozen=True)
class SequencerOptions:
    travel_speeds_mm_s: tuple[float, float, float]
    working_speeds_mm_s: tuple[float, float, float]
    cull_carry: str = "travel"  # speed set of the carry to the discard box
    cull_retries: int = 0
    replant_retries: int = 0
    motion: str = "sequential"  # plc.motion
    supply_order: str = "row-major"  # cull.supply_order
    safe_height_mm: float = 15.0  # the clearances of a blended cycle (core.clearance)
    plug_clearance_mm: float = 5.0
    picking_depth_mm: float = 40.0
    discard_half_mm: tuple[float, float] = (0.0, 0.0)  # where a plug may be let go: the discard box less a margin

    def __post_init__(self) -> None:
        if self.motion not in MOTIONS:
            raise ValueError(f"motion {self.motion!r}: use one of {', '.join(MOTIONS)}")
        if self.supply_order not in SUPPLY_ORDERS:
            raise ValueError(f"supply order {self.supply_order!r}: use one of {', '.join(SUPPLY_ORDERS)}")


class Sequencer:
    """Works one job; `scan()` once per PLC scan returns None, "done" or an alarm name."""

    def __init__(self, job_id: int, layout: Layout, cells: list[int], gantry: Gantry, supply: SupplyTray,
                 options: SequencerOptions, *, replant_only: frozenset[int] = frozenset(),
                 order: tuple[int, ...] | None = None) -> None:
        self.job_id = job_id
        self.layout = layout
        self.spec = layout.spec
        # row-major index order is the paper's; a host may give another (its optimized path), of the same cells
        self.cells = list(order) if order else sorted(cells)
        self.replant_only = frozenset(replant_only)  # empty cavities (plug known gone): the cycle starts at the supply
        self.gantry = gantry
        self.supply = supply
        self.options = options
        self.ledger = JobLedger(self.cells, self.spec.cell_count)
        # the ledger's containers, under the names the status report and tests read (updated in place)
        self.results, self.counts, self.timings = self.ledger.results, self.ledger.counts, self.ledger.timings
        self.cycle_s, self.supply_cells = self.ledger.cycle_s, self.ledger.supply_cells
        self.started_s = 0.0  # PLC time of its START_JOB (set by the runtime)
        self.ended_s: float | None = None  # and of its end, once it has ended
        self.done = False
        self.pause_requested = False
        self.stop_requested = False
        self.waiting_for: str | None = None  # alarm name while waiting for the operator
        self._k = -1  # position in self.cells
        self._step: Step | None = None
        self._step_started = 0.0
        self._next = 0  # index into CYCLE of the step to issue next
        self._after_release: int | None = None
        self._retries = {"cull_retries": 0, "replant_retries": 0}
        self._suspended_phase: str | None = None
        self._supply_cell: int | None = None  # the supply cell chosen for the fetch in hand
        self._plug_out = False  # the cell in hand's plug is out of it (culled, or a replant-only cavity)
        self._placed = False  # and its new seedling let go in it (the jaw told to open over it)
        self.blending = BlendGuide(layout, gantry, enabled=options.motion == "blended", safe_height_mm=options.safe_height_mm,
                                   plug_clearance_mm=options.plug_clearance_mm, picking_depth_mm=options.picking_depth_mm,
                                   discard_half_mm=options.discard_half_mm)
        self.targets = CycleTargets(layout, gantry, supply, options, self.blending)

    # ---- progress --------------------------------------------------------------------------
    @property
    def cell_index(self) -> int | None:
        return self.cells[self._k] if 0 <= self._k < len(self.cells) else None

    @property
    def step_name(self) -> str:
        return self._step.name if self._step is not None else ""

    @property
    def cells_done(self) -> int:
        return self.ledger.cells_done

    def elapsed_s(self, now_s: float) -> float:
        """PLC time from START_JOB to the end (so far, while it runs), waits included."""
        return (self.ended_s if self.ended_s is not None else now_s) - self.started_s

    @property
    def paused(self) -> bool:
        return self.pause_requested and self._step is None

    def abandon(self) -> None:
        """E-stop, lost position or stop: every cell not finished is abandoned, except the cell in hand once
        its plug is out: its cavity is empty whatever follows, and a host that read it as "abandoned" would
        cull it again (gripping nothing, never replanting it). It ends OK when its seedling was let go in
        it, else REPLANT_FAILED (culled, not replanted): the host replants it without a cull."""
        if 0 <= self._k < len(self.cells) and self._plug_out and self.results[self.cells[self._k]] == CellResult.PENDING:
            self.ledger.finish_cell(self.cells[self._k], CellResult.OK if self._placed else CellResult.REPLANT_FAILED)
        self.ledger.abandon_pending()
        self._step = None
        self.done = True

    # ---- the scan ---------------------------------------------------------------------------
    def scan(self, now_s: float, gripping: bool, supply_present: bool) -> str | None:
        if self.done:
            return "done"
        if self.waiting_for is not None or self._suspended_phase is not None:
            return None
        for _ in range(len(CYCLE) + 2):  # steps that finish at once (a move to where the axis is) chain in one scan
            if self.gantry.busy and not (self._step is not None and self._may_blend(now_s, gripping, supply_present)):
                # our own step still moving, or the head still parking from before this job: never
                # issue a move over a moving gantry (the interlock would refuse it) unless the blend rules allow it
                return None
            t_s = now_s
            if self._step is not None:
                if self.options.motion == "blended" and not self.gantry.busy:
                    # buffered: the next move starts when the machine stood still, not on the scan that sees it
                    t_s = max(self._step_started, self.gantry.idle_since_s(now_s))
                self._finish_step(t_s, gripping)
            if self.pause_requested:
                return None
            event = self._issue_next(t_s, supply_present)
            if event is not None:
                return event
            if self.gantry.busy and not self._may_blend(now_s, gripping, supply_present):
                return None
        return None

    def _finish_step(self, now_s: float, gripping: bool) -> None:
        step = self._step
        self._step = None
        cell = self.cells[self._k]
        duration = now_s - self._step_started
        self.ledger.record_step(cell, step.name, self._step_started, duration)
        if step is RELEASE:
            self._next = self._after_release
            self._after_release = None
            return
        if step.name == "lift_supply":
            self.supply.taken.add(self._supply_cell)  # looked at: taken, gripping or not
            if gripping:
                self.supply_cells[cell] = self._supply_cell
        if step.check and not gripping:
            self._grip_missing(CHECKS[step.check])
            return
        if step.name == "lift_cull":
            self.counts["culled_ok"] += 1  # the plug is out of its cell
            self._plug_out = True
        self._next = STEP_INDEX[step.name] + 1
        if self._next == len(CYCLE):
            self._cell_finished(CellResult.OK)

    def _grip_missing(self, check: GripCheck) -> None:
        budget = check.retry_budget
        if check.failure is None:
            self.counts["supply_empty_cells"] += 1
            self._release_then(STEP_INDEX[check.retry_from])
            return
        allowed = getattr(self.options, budget)
        if self._retries[budget] < allowed:
            self._retries[budget] += 1
            self._release_then(STEP_INDEX[check.retry_from])
            return
        self._cell_finished(check.failure)
        self._release_then(len(CYCLE))

    def _release_then(self, next_index: int) -> None:
        self._after_release = next_index
        self._next = -1  # the release step comes first

    def _cell_finished(self, result: CellResult) -> None:
        self.ledger.finish_cell(self.cells[self._k], result)
        self._next = len(CYCLE)

    def _issue_next(self, now_s: float, supply_present: bool) -> str | None:
        if self._next == -1:
            return self._issue(RELEASE, now_s)
        if self._next >= len(CYCLE) or self._k < 0:
            self._k += 1
            self._next = 0
            self._retries = dict.fromkeys(self._retries, 0)
            self._plug_out = self._placed = False
            if self._k >= len(self.cells) or self.stop_requested:
                self.abandon()
                return "done"
            if self.cells[self._k] in self.replant_only:
                self._next = STEP_INDEX["to_supply"]
                self._plug_out = True
        step = CYCLE[self._next]
        if step.name == "to_supply":
            problem = self.targets.supply_problem(supply_present)
            if problem:
                self.waiting_for = problem
                return problem
            self._supply_cell = self.targets.choose_supply(self.cells[self._k])
        return self._issue(step, now_s)

    def supply_replaced(self) -> None:
        self.waiting_for = None

    def _issue(self, step: Step, now_s: float) -> None:
        """Start a step (its grip check, if any, comes when it has finished)."""
        self._step = step
        self._step_started = now_s
        g = self.gantry
        layout = self.layout
        if step.action == "close":
            g.jaw.command(True, now_s)
        elif step.action == "open":
            g.jaw.command(False, now_s)
            if step.name == "open_replant":
                # the plant is told "open" now and an e-stop leaves the jaw as commanded: from here the seedling
                # stands in its cavity whatever follows (the cell ends OK, not REPLANT_FAILED, if the job is cut)
                self._placed = True
        elif step.action == "xy":
            speeds = self.targets.speeds(step.speed)
            x, y = self._xy(step.target)
            b = self.blending
            source = b.zone_now
            g.move_xy(x, y, (speeds[0], speeds[1]), layout.travel_z_mm, now_s, b.blend(source))
            b.zone_now = self.targets.zone_of(step.target, self._supply_cell, self.cell_index)
        else:
            g.move_z(self.targets.z(step), self.targets.speeds(step.speed)[2], now_s, self.blending.blend(self.blending.zone_now))

    # ---- blending ------------------------------------------------------------------------------
    def _may_blend(self, now_s: float, gripping: bool, supply_present: bool) -> bool:
        """Whether the step in hand may end now, before the gantry stands still: the next step is a
        move the blend rules admit over the one still running. Never on a failed grip check, and never
        into a fetch that must wait for a supply tray: the alarm's controlled stop would halt the rise
        below the travel plane, and the fetch resumed after the swap would start over a lowered jaw."""
        step = self._step
        if self.options.motion != "blended" or step is None or step is RELEASE or (step.check and not gripping):
            return False
        if self.pause_requested:  # a pause holds with the machine standing still after the step in hand
            return False
        nxt = self._peek()
        if nxt is None:
            return False
        if nxt.name == "to_supply" and self.targets.supply_problem(supply_present):
            return False
        g = self.gantry
        # a blend overlaps two axes' moves, never two moves of one axis: a step that ends at once (a move to
        # where the axis already is) must not let the next one start over its own axis still moving
        if step.action == "z" and nxt.action == "xy":
            if g.xy_busy:
                return False
            speeds = self.targets.speeds(nxt.speed)
            x, y = self._xy(nxt.target, peek=True)
            return g.xy_start_problem(x, y, (speeds[0], speeds[1]), self.layout.travel_z_mm, now_s,
                                      self.blending.blend(self.blending.zone_now)) is None
        if step.action == "xy" and nxt.action == "z":
            if g.z.busy:
                return False
            return g.z_start_problem(self.targets.z(nxt), self.targets.speeds(nxt.speed)[2], now_s,
                                     self.blending.blend(self.blending.zone_now)) is None
        if step.name == "lower_discard" and nxt.action == "open":
            return not g.z.busy and self.blending.over_discard_for_good(now_s)
        return False

    def _peek(self) -> Step | None:
        """The step that follows the one in hand if it ends well (None: a new cell's start, or the end)."""
        i = STEP_INDEX[self._step.name] + 1
        if i < len(CYCLE):
            return CYCLE[i]
        k = self._k + 1
        if k >= len(self.cells) or self.stop_requested or self.cells[k] in self.replant_only:
            return None
        return CYCLE[0]

    # ---- the places ----------------------------------------------------------------------------
    def _xy(self, target: str, *, peek: bool = False) -> tuple[float, float]:
        """Where an XY step goes; peek: the step after the one in hand (a new cell's start is the next cell)."""
        if target == "discard":
            return self.layout.discard_xy_mm
        if target == "supply":
            return self.targets.supply_xy(self._supply_cell if self._supply_cell is not None else self.supply.next_index)
        k = self._k + 1 if peek and STEP_INDEX[self._step.name] + 1 >= len(CYCLE) else self._k
        return self.targets.work_xy(self.cells[k])

    # ---- alarms ------------------------------------------------------------------------------
    def suspend(self) -> None:
        """An alarm stopped the machine mid-step: remember the phase; the step is void."""
        if self.done or self._suspended_phase is not None:
            return
        step = self._step
        closed = step is not None and step.name in ("close_supply", "lift_supply")  # the jaw closes or closed in it
        if step is None:
            step = CYCLE[self._next] if 0 <= self._next < len(CYCLE) else None
            closed = step is not None and step.name == "lift_supply"
        if closed and self._supply_cell is not None:
            self.supply.taken.add(self._supply_cell)  # the seedling is out of its cell, whatever follows (issue 14)
        self._suspended_phase = step.phase if step is not None and step.phase else ""
        self._step = None

    def resume(self, jaw_closed: bool, gripping: bool) -> None:
        """Continue after an alarm reset from the start of the interrupted phase, by what the jaw holds."""
        phase = self._suspended_phase
        self._suspended_phase = None
        if not phase or self._k < 0 or self._k >= len(self.cells):
            return
        self.blending.zone_now = None  # after an alarm the head may be anywhere: no blending until it has moved
        holds = jaw_closed and gripping
        if phase == "place" and jaw_closed and not gripping:  # the seedling was lost on the way
            self._grip_missing(CHECKS["carry"])
            return
        target = STEP_INDEX[RESUME_AT[(phase, holds)]]
        if jaw_closed and not holds:
            self._release_then(target)
        else:
            self._next = target
