"""The trays the line has in hand: pictured ones waiting for the work station, and the one being worked.

Plain values with no behaviour of their own beyond their summary; the intake makes Pending
trays, the job runner turns one into Work when it reaches the station.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from core.tray import TraySpec
from host.analysis import Classified
from host.policy import CellDecision
from host.records import OperationRow, TraySummary
from host.verify import PlcCellResults, TrayLedger


class Phase(Enum):
    """Where the tray at the work station stands with the PLC."""

    STARTING = "starting"  # the round's job is staged in the records, not yet accepted by the PLC
    HELD = "held"  # review (issue 13): no job staged; the tray waits at the station for the operator's decision
    RUNNING = "running"  # the PLC accepted the job: the line follows it
    INTERRUPTED = "interrupted"  # the job was cut (e-stop, stop, an alarm, the PLC's state lost) with cells left: the
    # tray waits at the station; after recovery (reset, home, auto on) or the operator's start the rest is a new job
    AWAITING_CHECK = "awaiting check"  # the job ended while the PLC was out of auto: re-imaged once the tray is back
    RELEASING = "releasing"  # the tray's work is over: an empty job lets it go, sent again until accepted
    DONE = "done"  # closed in the records


@dataclass
class Pending:
    """A tray pictured and classified, not yet at the work station."""

    tray_id: int
    capture_seq: int
    spec: TraySpec
    decisions: list[CellDecision]
    classified: Classified | None = None  # None when restored from the records after a restart


@dataclass
class Work:
    """The tray at the work station and the job round in hand."""

    pending: Pending
    ledger: TrayLedger
    round_no: int = 0
    job_row: int | None = None
    job_id: int = 0
    order: list[int] = field(default_factory=list)
    replant_only: frozenset[int] = frozenset()  # cells of the job whose plug is gone: replant without a cull
    phase: Phase = Phase.STARTING
    recorded: set[int] = field(default_factory=set)
    work_s: float = 0.0
    verify_s: float = 0.0
    cycles: list[float] = field(default_factory=list)  # the first job's full cycles (culled and replanted), PLC s
    next_try_t: float = 0.0
    fresh_epoch: int = 0  # readings older than the job's START_JOB say nothing about it
    note: str = ""
    close_reason: str = ""  # set for a tray that passes without work (no picture): closed, not done
    close_status: str = "closed"  # review (issue 13): "passed" for a tray let pass uncut after its review
    cut_reason: str = ""  # what cut the job in hand (INTERRUPTED): "e-stop", "stopped by the operator", ...
    unworked: frozenset[int] = frozenset()  # the cells the cut job left undone, by the PLC's per-cell bitmaps
    resume_ok: bool = False  # the PLC went out of auto since the cut (recovery), or the operator pressed start
    let_pass: bool = False  # the operator chose to let the interrupted tray go with its cells undone
    resumes: int = 0  # rounds that finished a cut job's cells (they do not count against cull.verify_rounds)

    def summary(self) -> TraySummary:
        culled, replanted = self.ledger.culled_replanted()
        cycles = self.cycles
        return TraySummary(
            first_pass=self.ledger.first_pass(), final=self.ledger.final(), culled=culled, replanted=replanted,
            flagged=len(self.ledger.flagged), rounds=self.round_no + 1,
            cycle_s_mean=sum(cycles) / len(cycles) if cycles else None,
            work_s=self.work_s, verify_s=self.verify_s,
        )


def unworked_summary(pending: Pending) -> TraySummary:
    """The summary of a tray closed before any job: nothing culled, its first picture's counts."""
    ledger = TrayLedger(pending.decisions)
    ledger.record_job(PlcCellResults(frozenset(), frozenset(), frozenset()))
    return TraySummary(first_pass=ledger.first_pass(), final=ledger.final(), culled=0, replanted=0,
                       flagged=len(ledger.flagged), rounds=0, cycle_s_mean=None, work_s=None, verify_s=None)


def results_of(operations: list[OperationRow], round_no: int) -> PlcCellResults:
    """The PLC's per-cell results of one round as the records kept them (one operation per cell worked)."""
    ops = [op for op in operations if op.round == round_no]
    return PlcCellResults(
        frozenset(op.idx for op in ops),
        frozenset(op.idx for op in ops if op.cull_ok == 0),
        frozenset(op.idx for op in ops if op.cull_ok != 0 and op.replant_ok == 0),  # cull_ok None: replant only
    )


def name_of(value) -> str:
    """An enum member's name, or the raw value (a code this host does not know)."""
    return getattr(value, "name", str(value))


def captures_after(later: int, earlier: int) -> int:
    """How many captures `later` comes after `earlier` on the PLC's u16 capture counter (wrapping past 65535 to 1);
    a value of 0x8000 or more means `later` is in fact the earlier one (or of another numbering)."""
    return (later - earlier) & 0xFFFF
