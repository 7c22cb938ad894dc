"""The state handlers of the scan: homing, the automatic cycle (wait for a tray, wait for the job, work it,
release the tray), the pause, and parking the head off the belt in between.

Owns the homing phase, the pending AUTO_OFF and whether the head is parked; may move the gantry,
scan the job in hand and change the machine's state. One handler per state, as data.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from core.contract.vocabulary import State
from core.plant_io import PlantInputs

if TYPE_CHECKING:
    from plc_emulator.runtime import PlcRuntime

PARK_TOLERANCE_MM = 0.5
Handler = Callable[[float, PlantInputs], None]


class AutoCycle:
    def __init__(self, runtime: PlcRuntime) -> None:
        self.rt = runtime
        self.homing_phase = ""  # "z" | "xy" | "" (not homing)
        self.auto_off = False  # AUTO_OFF asked while a tray was in hand: go IDLE once it has left
        self.parked = False

    def handlers(self) -> dict[State, Handler]:
        return {
            State.HOMING: self.homing,
            State.AUTO_WAIT_TRAY: self.wait_tray,
            State.AUTO_WAIT_JOB: self.wait_job,
            State.AUTO_WORKING: self.working,
            State.AUTO_RELEASE: self.release,
            State.PAUSED: self.paused,
        }

    def forget_position(self) -> None:
        """After an e-stop: no homing in progress, the head no longer known to be parked."""
        self.homing_phase = ""
        self.parked = False

    def start_homing(self, now_s: float) -> None:
        self.rt.state = State.HOMING
        self.homing_phase = "z"
        self.parked = False
        self.rt.gantry.start_homing_z(now_s)

    # ---- the handlers ------------------------------------------------------------------------------
    def homing(self, now_s: float, inputs: PlantInputs) -> None:
        g = self.rt.gantry
        if self.homing_phase == "z" and g.z.homed and not g.z.busy:
            self.homing_phase = "xy"
            g.start_homing_xy(now_s)
        elif self.homing_phase == "xy" and g.homed and not g.busy:
            self.homing_phase = ""
            self.rt.state = State.IDLE

    def wait_tray(self, now_s: float, inputs: PlantInputs) -> None:
        if self.auto_off:
            self.go_idle()
            return
        if not self.park(now_s):
            return
        if self.rt.conveyor_link.decision.tray_at_station:
            self.rt.conveyor_link.tray_arrived()
            self.rt.state = State.AUTO_WAIT_JOB

    def wait_job(self, now_s: float, inputs: PlantInputs) -> None:
        if self.auto_off:
            self.go_idle()
            return
        self.park(now_s)

    def working(self, now_s: float, inputs: PlantInputs) -> None:
        rt = self.rt
        seq = rt.sequencer
        event = seq.scan(now_s, inputs.jaw_gripping, inputs.supply_present)
        if event == "done":
            rt.retire_job(now_s)
            self.parked = False
            # a stopped job leaves its tray for the host to decide; with closed-loop verification a finished one
            # waits for the host's re-image and retry job too. An empty job releases it.
            hold = seq.stop_requested or (rt.config.plc.hold_tray_after_job and bool(seq.cells))
            rt.state = State.AUTO_WAIT_JOB if hold else State.AUTO_RELEASE
        elif event is not None:
            rt.safety.raise_alarm(event, now_s)

    def paused(self, now_s: float, inputs: PlantInputs) -> None:
        rt = self.rt
        if rt.sequencer is not None:
            self.working(now_s, inputs)
            if rt.sequencer is None and rt.state != State.ALARM:  # the job ended with its last step: stay paused
                rt.resume_state = rt.state
                rt.state = State.PAUSED

    def release(self, now_s: float, inputs: PlantInputs) -> None:
        if not self.park(now_s):
            return
        if self.rt.conveyor_link.decision.tray_released:
            self.rt.conveyor_link.tray_left()
            if self.auto_off:
                self.go_idle()
            else:
                self.rt.state = State.AUTO_WAIT_TRAY

    # ---- between trays ---------------------------------------------------------------------------------
    def park(self, now_s: float) -> bool:
        """Raise Z to home height, then go to the park position off the belt; True once there."""
        if self.parked:
            return True
        rt = self.rt
        g = rt.gantry
        if g.busy:
            return False
        px, py, pz = rt.config.axes.park_x_mm, rt.config.axes.park_y_mm, 0.0
        x, y, z = g.position_mm()
        speeds = rt.layouts.travel_speeds()
        if z > pz + PARK_TOLERANCE_MM:
            g.move_z(pz, speeds[2], now_s)
            return False
        if abs(x - px) > PARK_TOLERANCE_MM or abs(y - py) > PARK_TOLERANCE_MM:
            g.move_xy(px, py, (speeds[0], speeds[1]), rt.travel_z(), now_s)
            return False
        self.parked = True
        return True

    def go_idle(self) -> None:
        self.auto_off = False
        self.rt.state = State.IDLE
