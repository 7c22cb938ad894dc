"""The I/O image between the PLC (controller) and the plant it controls (belt, trays, jaw, sensors).

On a real machine this is the PLC's terminal block: the controller only ever sees sensor
inputs and drives outputs; it never knows what is really in a cell. The emulator keeps the
same split: `plc_emulator` is the controller, `conveyor` is the plant (the bench world), and
every scan they exchange exactly these two records. Nothing else passes between them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class PlantOutputs:
    """What the controller drives this scan."""

    belt_run: bool = False
    belt_speed_mm_s: float = 0.0
    # Head position as the axes have actually moved it (the plant needs it to know what the jaw reaches).
    x_mm: float = 0.0
    y_mm: float = 0.0
    z_mm: float = 0.0
    jaw_closed: bool = False  # commanded jaw position; the plant decides what it grips
    # Working parameters in force, for the plant's pick physics (speeds used while carrying).
    carry_speed_x_mm_s: float = 0.0
    carry_speed_z_mm_s: float = 0.0
    picking_depth_mm: float = 0.0
    capture_seq: int = 0  # increments once per capture trigger (tray seen by sensor 1)


@dataclass(frozen=True)
class PlantInputs:
    """What the controller reads this scan."""

    sensor1: bool = False  # camera-station beam blocked by a tray
    sensor2: bool = False  # work-station beam blocked by a tray
    estop_pressed: bool = False  # latched mushroom button (the input, not the coil)
    jaw_gripping: bool = False  # closed-loop jaw stopped on material (a plug is held)
    supply_present: bool = True  # a supply tray sits on the supply table
    belt_moving: bool = False


class TerminalBlock(Protocol):
    """The controlled machine (the bench world, or a scripted one) seen through the terminal block."""

    def exchange(self, outputs: PlantOutputs, dt_s: float) -> PlantInputs:
        """Apply the outputs for dt_s of (emulated) time and return the inputs at its end."""
        ...


class ConveyorDecision(Protocol):
    """What the conveyor's logic wants this scan (conveyor.controller.ConveyorDecision is the product's)."""

    belt_run: bool
    belt_speed_mm_s: float
    capture: bool  # one scan per tray: it has just met sensor 1 (the camera station)
    tray_at_station: bool
    tray_released: bool  # one-scan pulse: the released tray has cleared sensor 2
    alarm: str | None  # a core.contract.vocabulary alarm name; latched until reset_alarm
    station_capture_no: int  # capture number of the tray at the work station (0: none, or never imaged)


class Conveyor(Protocol):
    """The conveyor's controller as the PLC scans it."""

    def scan(self, now_s: float, inputs: PlantInputs, *, auto_on: bool, job_done: bool, stop: bool) -> ConveyorDecision: ...

    def reset_alarm(self) -> None: ...
