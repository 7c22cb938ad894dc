"""The PLC's side of the conveyor: the rule-based controller scanned each PLC scan, and the trays it numbers.

Owns the belt command in force, the capture count (the camera trigger) and which capture's
tray stands at the work station; may raise the conveyor's alarm through the safety object.
The conveyor decides the belt from the sensors; the PLC only says whether auto is on, whether
the job is done and whether the belt must stop (an alarm, a pause, the head off its park).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from core.config import MachineConfig
from core.contract.vocabulary import State
from core.plant_io import Conveyor, ConveyorDecision, PlantInputs

if TYPE_CHECKING:
    from plc_emulator.runtime import PlcRuntime


def default_conveyor(config: MachineConfig) -> Conveyor:
    """The conveyor engineer's rule-based controller for this machine's line."""
    from conveyor.controller import ConveyorController

    return ConveyorController.for_machine(config)


class ConveyorLink:
    def __init__(self, runtime: PlcRuntime, conveyor: Conveyor) -> None:
        self.rt = runtime
        self.conveyor = conveyor
        self.decision: ConveyorDecision | None = None
        self.belt_command = (False, 0.0)  # (run, speed mm/s) as decided this scan
        self.captures = 0
        self.station_capture = 0
        self._alarm = False

    def scan(self, now_s: float, inputs: PlantInputs) -> None:
        rt = self.rt
        state, parked = rt.state, rt.cycle.parked
        stopped = state in (State.ALARM, State.PAUSED) or (rt.gantry.homed and not parked and state.is_auto)
        decision = self.conveyor.scan(now_s, inputs, auto_on=state.is_auto or state == State.PAUSED,
                                      job_done=state == State.AUTO_RELEASE and parked, stop=stopped)
        self.decision = decision
        self.belt_command = (bool(decision.belt_run), float(decision.belt_speed_mm_s)) if not stopped else (False, 0.0)
        if decision.capture:
            self.captures += 1
        if decision.alarm and not self._alarm:
            self._alarm = True
            rt.safety.raise_alarm(decision.alarm, now_s)

    def stop_belt(self) -> None:
        self.belt_command = (False, 0.0)

    def tray_arrived(self) -> None:
        """The tray now at the work station: its capture number as the conveyor tracked it."""
        self.station_capture = self.decision.station_capture_no

    def tray_left(self) -> None:
        self.station_capture = 0

    def reset_alarm(self) -> None:
        if self._alarm:
            self.conveyor.reset_alarm()
        self._alarm = False
