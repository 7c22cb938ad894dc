"""Closed-loop verification: what each round did to each cell, and what the next round must redo.

The paper's machine never checks its work; here, after each job the tray is imaged again at
the work station and re-classified. A cell the check still finds unqualified (a cull that did
not pull the plug, a replant dropped or fallen over, or a bad cell the first picture missed)
is worked again in a retry job, up to `cull.verify_rounds` rounds. Without a picture (camera
down, verification off) the PLC's own per-cell results are all there is, and the ledger says
so rather than guess.

The ledger keeps the paper's counts both ways: the first pass (what the paper would have
reported) and the final state after the retries.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from core.metrics import CullCounts
from host.policy import CellDecision

NOT_CULLED = ("not_culled", "skipped")


@dataclass(frozen=True)
class PlcCellResults:
    """The PLC's per-cell report of one job (its done / cull-failed / replant-failed bitmaps)."""

    done: frozenset[int]
    cull_failed: frozenset[int]
    replant_failed: frozenset[int]

    def outcome(self, index: int) -> str:
        if index not in self.done:
            return "skipped"
        if index in self.cull_failed:
            return "not_culled"
        if index in self.replant_failed:
            return "replant_failed"
        return "ok"


@dataclass
class _Round:
    targets: frozenset[int]
    resumes: bool = False  # this round finishes the cells a cut job left: the same pass, continued
    outcomes: dict[int, str] = field(default_factory=dict)
    plc_replant_failed: frozenset[int] = frozenset()
    check: frozenset[int] | None = None  # cells the re-image after this round finds unqualified; None: no picture


class TrayLedger:
    """Per-cell history of one tray over its job rounds."""

    def __init__(self, first_decisions: Iterable[CellDecision]):
        decisions = list(first_decisions)
        self.flagged = frozenset(d.index for d in decisions if d.unsure)
        self.rounds: list[_Round] = [_Round(frozenset(d.index for d in decisions if d.cull))]

    @property
    def round_no(self) -> int:
        return len(self.rounds) - 1

    @property
    def targets(self) -> frozenset[int]:
        return self.rounds[-1].targets

    def record_job(self, results: PlcCellResults) -> dict[int, str]:
        """The PLC's results for the current round's job; returns each target's outcome."""
        current = self.rounds[-1]
        current.outcomes = {i: results.outcome(i) for i in sorted(current.targets)}
        current.plc_replant_failed = frozenset(i for i, o in current.outcomes.items() if o == "replant_failed")
        return dict(current.outcomes)

    def record_check(self, decisions: Iterable[CellDecision] | None) -> dict[int, str]:
        """The re-image after the current round's job (None: no picture could be taken).

        A cell the PLC reports as culled and replanted but the picture shows unqualified is a
        replant failure the PLC could not sense (a seedling fallen over); returns the outcomes
        as they stand after the check."""
        current = self.rounds[-1]
        if decisions is None:
            current.check = None
            return dict(current.outcomes)
        decisions = list(decisions)
        current.check = frozenset(d.index for d in decisions if d.cull)
        self.flagged |= frozenset(d.index for d in decisions if d.unsure)
        for index, outcome in current.outcomes.items():
            if outcome == "ok" and index in current.check:
                current.outcomes[index] = "replant_failed"
        return dict(current.outcomes)

    def restore(self, outcomes: Mapping[int, str], check: Iterable[int] | None) -> None:
        """A past round as the records hold it (a restarted host rebuilding its ledger)."""
        current = self.rounds[-1]
        current.outcomes.update({i: o for i, o in outcomes.items() if i in current.targets})
        current.check = None if check is None else frozenset(check)

    def retry_targets(self) -> frozenset[int]:
        """What the next round must work: what the last check found, or without a check the PLC's failures."""
        current = self.rounds[-1]
        if current.check is not None:
            return current.check
        return frozenset(i for i, o in current.outcomes.items() if o != "ok")

    def holes(self) -> frozenset[int]:
        """Cells to retry whose plug the last job that worked them pulled but which got no seedling (the PLC's
        REPLANT_FAILED: lost on the way, or an e-stop with the plug out): an empty cavity, to be replanted without
        a cull. The last job of a cell, not the last job: a job cut by an e-stop and resumed leaves its cell in hand
        to the check after the resumed one. A seedling only the camera saw fall stays a cull."""
        holes = set()
        for index in self.retry_targets():
            worked = next((rnd for rnd in reversed(self.rounds) if index in rnd.targets), None)
            if worked is not None and index in worked.plc_replant_failed and worked.outcomes.get(index) == "replant_failed":
                holes.add(index)
        return frozenset(holes)

    def start_retry(self, targets: Iterable[int], *, resumes: bool = False) -> None:
        self.rounds.append(_Round(frozenset(targets), resumes=resumes))

    @property
    def verified(self) -> bool:
        """Whether the final state was seen by the camera (not only reported by the PLC)."""
        return self.rounds[-1].check is not None

    # --- the paper's counts -----------------------------------------------------------------
    def first_pass(self) -> CullCounts:
        """The first job's counts; a cut first job's cells finished after the recovery count as its own."""
        first = self.rounds[0]
        seen = {i: first.outcomes.get(i, "skipped") for i in first.targets}
        for rnd in self.rounds[1:]:
            if not rnd.resumes:
                break
            seen.update({i: o for i, o in rnd.outcomes.items() if seen.get(i) == "skipped"})
        outcomes = list(seen.values())
        return CullCounts(
            len(first.targets),
            sum(o in NOT_CULLED for o in outcomes),
            sum(o == "replant_failed" for o in outcomes),
        )

    def final(self) -> CullCounts:
        """Every cell any round targeted (or the last check found), judged by its last evidence."""
        last_outcome: dict[int, str] = {}
        for rnd in self.rounds:
            for index in rnd.targets:
                last_outcome[index] = rnd.outcomes.get(index, "skipped")
        last = self.rounds[-1]
        if last.check is not None:
            failures = set(last.check)
        else:
            failures = {i for i, o in last_outcome.items() if o != "ok"}
        worked = set(last_outcome) | failures
        not_culled = sum(1 for i in failures if last_outcome.get(i, "skipped") in NOT_CULLED)
        return CullCounts(len(worked), not_culled, len(failures) - not_culled)

    def culled_replanted(self) -> tuple[int, int]:
        """Plugs pulled and seedlings planted over all rounds (as the PLC reports them)."""
        culled = replanted = 0
        for rnd in self.rounds:
            for outcome in rnd.outcomes.values():
                culled += outcome not in NOT_CULLED
                replanted += outcome == "ok"
        return culled, replanted

    def outcomes(self, round_no: int) -> Mapping[int, str]:
        return dict(self.rounds[round_no].outcomes)
