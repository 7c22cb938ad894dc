"""The emulated PLC's status as one immutable snapshot: what the bus adapters publish and tests read."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from core.contract.status import PlcStatus
from core.contract.vocabulary import CellResult
from plc_emulator.clock import ScanStats


@dataclass(frozen=True)
class PlcInputs:
    """The inputs as the PLC's logic saw them this scan (after any injected sensor fault)."""

    sensor1: bool = False
    sensor2: bool = False
    estop_input: bool = False
    x_home: bool = False
    y_home: bool = False
    z_home: bool = False
    jaw_gripping: bool = False
    supply_present: bool = False
    belt_moving: bool = False


@dataclass(frozen=True)
class StepTiming:
    cell_index: int
    step: str
    start_s: float
    duration_s: float


@dataclass(frozen=True, kw_only=True)
class EmulatorStatus(PlcStatus):
    """The contract's status (core.contract.status.PlcStatus) and what only the emulator can show."""

    homed: bool
    job_tray: str  # "ROWSxCOLS" of the job in hand or the last job
    supply_tray: str
    jaw_closed: bool
    belt_run: bool
    command_message: str  # why the last command was refused ("" when accepted)
    cell_results: tuple[CellResult, ...]  # per cell of the job in hand (or the last job), row-major
    cells_done_set: frozenset[int]
    estop_coil: bool
    inputs: PlcInputs
    parameters: Mapping[str, float]
    scan: ScanStats
    now_s: float
    step: str  # the sequencer's step in progress ("" none)
    step_timings: tuple[StepTiming, ...] = ()
    cell_cycle_s: Mapping[int, float] = field(default_factory=dict)  # per cell: sum of its steps (waits excluded)
    cell_supply_cell: Mapping[int, int] = field(default_factory=dict)  # per cell: the supply cell it was last given

    def step_breakdown_s(self) -> dict[str, float]:
        """Mean duration of each step over the cells worked (in the order first seen)."""
        totals: dict[str, list[float]] = {}
        for t in self.step_timings:
            totals.setdefault(t.step, []).append(t.duration_s)
        return {name: sum(v) / len(v) for name, v in totals.items()}
