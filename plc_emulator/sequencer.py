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
order is the default. A cell of the job's replant mask has no plug left (a replant lost on the way left it empty,
and the host retries it): its cycle starts at the supply, with no cull and no discard.
"""

from __future__ import annotations

from dataclasses import dataclass

from core.contract.vocabulary import CellResult
from core.tray import TraySpec
from plc_emulator.gantry import Gantry
from plc_emulator.layout import Layout


@dataclass(frozen=True)
class Step:
    name: str
    action: str  # "xy" | "z" | "close" | "open"
    target: str = ""  # xy: cell | discard | supply;  z: pick | travel | drop
    speed: str = ""  # travel | working | cull_carry
    check: str = ""  # grip check once the step has finished: cull | supply | carry
    phase: str = ""  # cull | discard | fetch | place


CYCLE: tuple[Step, ...] = (
    Step("to_cell", "xy", "cell", "travel", phase="cull"),
    Step("descend_cull", "z", "pick", "travel", phase="cull"),
    Step("close_cull", "close", phase="cull"),
    Step("lift_cull", "z", "travel", "working", check="cull", phase="cull"),
    Step("to_discard", "xy", "discard", "cull_carry", phase="discard"),
    Step("lower_discard", "z", "drop", "travel", phase="discard"),
    Step("open_discard", "open", phase="discard"),
    Step("raise_discard", "z", "travel", "travel", phase="discard"),
    Step("to_supply", "xy", "supply", "travel", phase="fetch"),
    Step("descend_supply", "z", "pick", "travel", phase="fetch"),
    Step("close_supply", "close", phase="fetch"),
    Step("lift_supply", "z", "travel", "working", check="supply", phase="fetch"),
    Step("to_cell_replant", "xy", "cell", "working", check="carry", phase="place"),
    Step("descend_replant", "z", "pick", "working", phase="place"),
    Step("open_replant", "open", phase="place"),
    Step("lift_replant", "z", "travel", "travel", phase="place"),
)
RELEASE = Step("release", "open")  # open an empty jaw after a failed grip
STEP_INDEX = {s.name: i for i, s in enumerate(CYCLE)}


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


class SupplyTray:
    """The PLC's count of the supply tray: which cell is next, how many are left, of what size."""

    def __init__(self, spec: TraySpec) -> None:
        self.replace(spec)

    def replace(self, spec: TraySpec) -> None:
        self.spec = spec
        self.next_index = 0

    @property
    def remaining(self) -> int:
        return self.spec.cell_count - self.next_index

    def fits(self, spec: TraySpec) -> bool:
        return (self.spec.rows, self.spec.cols) == (spec.rows, spec.cols)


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
        self.results = [CellResult.NOT_IN_JOB] * self.spec.cell_count
        for index in self.cells:
            self.results[index] = CellResult.PENDING
        self.counts = {"culled_ok": 0, "cull_failed": 0, "replanted_ok": 0, "replant_failed": 0, "supply_empty_cells": 0}
        self.timings: list[tuple[int, str, float, float]] = []  # (cell index, step, start s, duration s)
        self.cycle_s: dict[int, float] = {}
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

    # ---- progress --------------------------------------------------------------------------
    @property
    def cell_index(self) -> int | None:
        return self.cells[self._k] if 0 <= self._k < len(self.cells) else None

    @property
    def step_name(self) -> str:
        return self._step.name if self._step is not None else ""

    @property
    def cells_done(self) -> int:
        return sum(1 for i in self.cells if self.results[i] not in (CellResult.PENDING, CellResult.ABANDONED))

    def elapsed_s(self, now_s: float) -> float:
        """PLC time from START_JOB to the end (so far, while it runs), waits included."""
        return (self.ended_s if self.ended_s is not None else now_s) - self.started_s

    @property
    def paused(self) -> bool:
        return self.pause_requested and self._step is None

    def abandon(self) -> None:
        """E-stop, lost position or stop: every cell not finished is abandoned."""
        for index in self.cells:
            if self.results[index] == CellResult.PENDING:
                self.results[index] = CellResult.ABANDONED
        self._step = None
        self.done = True

    # ---- the scan ---------------------------------------------------------------------------
    def scan(self, now_s: float, gripping: bool, supply_present: bool) -> str | None:
        if self.done:
            return "done"
        if self.waiting_for is not None or self._suspended_phase is not None:
            return None
        for _ in range(len(CYCLE) + 2):  # steps that finish at once (a move to where the axis is) chain in one scan
            if self.gantry.busy:
                # our own step still moving, or the head still parking from before this job: never
                # issue a move over a moving gantry (the interlock would refuse it)
                return None
            if self._step is not None:
                self._finish_step(now_s, gripping)
            if self.pause_requested:
                return None
            event = self._issue_next(now_s, supply_present)
            if event is not None:
                return event
            if self.gantry.busy:
                return None
        return None

    def _finish_step(self, now_s: float, gripping: bool) -> None:
        step = self._step
        self._step = None
        cell = self.cells[self._k]
        duration = now_s - self._step_started
        self.timings.append((cell, step.name, self._step_started, duration))
        self.cycle_s[cell] = self.cycle_s.get(cell, 0.0) + duration
        if step is RELEASE:
            self._next = self._after_release
            self._after_release = None
            return
        if step.name == "lift_supply":
            self.supply.next_index += 1
        if step.check and not gripping:
            self._grip_missing(CHECKS[step.check])
            return
        if step.name == "lift_cull":
            self.counts["culled_ok"] += 1  # the plug is out of its cell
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
        cell = self.cells[self._k]
        self.results[cell] = result
        key = {CellResult.OK: "replanted_ok", CellResult.CULL_FAILED: "cull_failed",
               CellResult.REPLANT_FAILED: "replant_failed"}[result]
        self.counts[key] += 1
        self._next = len(CYCLE)

    def _issue_next(self, now_s: float, supply_present: bool) -> str | None:
        if self._next == -1:
            return self._issue(RELEASE, now_s)
        if self._next >= len(CYCLE) or self._k < 0:
            self._k += 1
            self._next = 0
            self._retries = dict.fromkeys(self._retries, 0)
            if self._k >= len(self.cells) or self.stop_requested:
                self.abandon()
                return "done"
            if self.cells[self._k] in self.replant_only:
                self._next = STEP_INDEX["to_supply"]
        step = CYCLE[self._next]
        if step.name == "to_supply":
            problem = self._supply_problem(supply_present)
            if problem:
                self.waiting_for = problem
                return problem
        return self._issue(step, now_s)

    def _supply_problem(self, supply_present: bool) -> str | None:
        if not self.supply.fits(self.spec):
            return "SUPPLY_WRONG_SIZE"
        if not supply_present or self.supply.remaining <= 0:
            return "SUPPLY_EXHAUSTED"
        return None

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
        elif step.action == "xy":
            speeds = self._speeds(step.speed)
            x, y = self._xy(step.target)
            g.move_xy(x, y, (speeds[0], speeds[1]), layout.travel_z_mm, now_s)
        else:
            z = {"travel": layout.travel_z_mm, "drop": layout.drop_z_mm}.get(step.target)
            if z is None:
                z = layout.supply_pick_z_mm if step.phase == "fetch" else layout.work_pick_z_mm
            g.move_z(z, self._speeds(step.speed)[2], now_s)

    def _speeds(self, which: str) -> tuple[float, float, float]:
        if which == "cull_carry":
            which = self.options.cull_carry
        return self.options.working_speeds_mm_s if which == "working" else self.options.travel_speeds_mm_s

    def _xy(self, target: str) -> tuple[float, float]:
        if target == "discard":
            return self.layout.discard_xy_mm
        if target == "supply":
            cell = self.supply.spec.cell_at(self.supply.next_index)
            return self.layout.supply.machine_xy(cell.row, cell.col)
        cell = self.spec.cell_at(self.cells[self._k])
        return self.layout.work.machine_xy(cell.row, cell.col)

    # ---- alarms ------------------------------------------------------------------------------
    def suspend(self) -> None:
        """An alarm stopped the machine mid-step: remember the phase; the step is void."""
        if self.done or self._suspended_phase is not None:
            return
        step = self._step
        if step is None:
            step = CYCLE[self._next] if 0 <= self._next < len(CYCLE) else None
        self._suspended_phase = step.phase if step is not None and step.phase else ""
        self._step = None

    def resume(self, jaw_closed: bool, gripping: bool) -> None:
        """Continue after an alarm reset from the start of the interrupted phase, by what the jaw holds."""
        phase = self._suspended_phase
        self._suspended_phase = None
        if not phase or self._k < 0 or self._k >= len(self.cells):
            return
        holds = jaw_closed and gripping
        if phase == "place" and jaw_closed and not gripping:  # the seedling was lost on the way
            self._grip_missing(CHECKS["carry"])
            return
        target = STEP_INDEX[RESUME_AT[(phase, holds)]]
        if jaw_closed and not holds:
            self._release_then(target)
        else:
            self._next = target
