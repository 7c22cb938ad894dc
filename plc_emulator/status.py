"""The PLC's status as one immutable snapshot: what the bus adapters publish and tests read."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from core.contract.vocabulary import CellResult, CommandResult, State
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


@dataclass(frozen=True)
class PlcStatus:
    state: State
    alarm_code: int
    alarm_name: str
    alarm_text: str
    homed: bool
    job_id_active: int  # 0: no job in hand
    last_job_id: int  # the job in hand, or the last one: whose counters, results and times these are (0: none yet)
    job_time_s: float  # PLC time that job took from START_JOB to its end (so far, while it runs)
    job_tray: str  # "ROWSxCOLS" of the job in hand or the last job
    cells_done: int
    culled_ok: int
    cull_failed: int
    replanted_ok: int
    replant_failed: int
    supply_remaining: int
    supply_tray: str
    x_mm: float
    y_mm: float
    z_mm: float
    jaw_closed: bool
    belt_run: bool
    plc_heartbeat: int
    command_ack_seq: int
    command_result: CommandResult
    command_message: str  # why the last command was refused ("" when accepted)
    cell_results: tuple[CellResult, ...]  # per cell of the job in hand (or the last job), row-major
    cells_done_set: frozenset[int]
    capture_seq: int
    station_capture_seq: int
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
