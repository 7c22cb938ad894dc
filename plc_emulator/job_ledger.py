"""The per-cell record of one job: each cell's result, the tallies the status reports, step timings
and the supply cell each work cell was given. The sequencer decides; this only keeps the books."""

from __future__ import annotations

from core.contract.vocabulary import CellResult

_TALLY = {CellResult.OK: "replanted_ok", CellResult.CULL_FAILED: "cull_failed", CellResult.REPLANT_FAILED: "replant_failed"}


class JobLedger:
    def __init__(self, cells: list[int], cell_count: int) -> None:
        self.cells = cells
        self.results = [CellResult.NOT_IN_JOB] * cell_count
        for index in cells:
            self.results[index] = CellResult.PENDING
        self.supply_cells: dict[int, int] = {}  # work cell -> supply cell of the seedling it was last given
        self.counts = {"culled_ok": 0, "cull_failed": 0, "replanted_ok": 0, "replant_failed": 0, "supply_empty_cells": 0}
        self.timings: list[tuple[int, str, float, float]] = []  # (cell index, step, start s, duration s)
        self.cycle_s: dict[int, float] = {}

    @property
    def cells_done(self) -> int:
        return sum(1 for i in self.cells if self.results[i] not in (CellResult.PENDING, CellResult.ABANDONED))

    def record_step(self, cell: int, step_name: str, started_s: float, duration_s: float) -> None:
        self.timings.append((cell, step_name, started_s, duration_s))
        self.cycle_s[cell] = self.cycle_s.get(cell, 0.0) + duration_s

    def finish_cell(self, cell: int, result: CellResult) -> None:
        self.results[cell] = result
        self.counts[_TALLY[result]] += 1

    def abandon_pending(self) -> None:
        """Every cell not finished is abandoned."""
        for index in self.cells:
            if self.results[index] == CellResult.PENDING:
                self.results[index] = CellResult.ABANDONED
