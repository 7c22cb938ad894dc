"""PlcRuntime: the emulated PLC, one fixed scan after another, protocol-neutral.

Each scan reads the inputs (from the plant, through any injected fault), runs safety
(e-stop, host watchdog), the axes, the conveyor's rule table, the state machine and the
sequencer, and writes the outputs to the plant. Nothing else passes between PLC and plant.

The bus adapters (Modbus, CANopen) call command / stage_job / set_parameter / host_heartbeat /
set_estop_coil / status from their own threads while the scan loop runs: every entry point
takes the same lock as the scan, so a scan never sees half an update. Commands are decided
at once (the answer is returned and kept for status); the motion they start happens in the
following scans.

This module only ties the parts together; each concept has its own: the working parameters
(parameters.py), the staged job and its checks (staged_job.py), the command table
(commands.py), safety and alarm priority (safety.py), the state handlers of the automatic
cycle (auto_cycle.py), the conveyor (conveyor_link.py) and the status builder (status_report.py).
"""

from __future__ import annotations

import logging
import random
import threading
from collections.abc import Callable, Mapping

from core.config import MachineConfig
from core.contract.job import JobRequest
from core.contract.vocabulary import Command, CommandResult, State
from core.errors import UserError
from core.plant_io import Conveyor, PlantInputs, PlantOutputs, TerminalBlock
from plc_emulator.auto_cycle import AutoCycle
from plc_emulator.bus_image import BusImage, bus_entry
from plc_emulator.clock import ScanClock
from plc_emulator.commands import CommandAnswer, execute
from plc_emulator.conveyor_link import ConveyorLink, default_conveyor
from plc_emulator.faults import Faults
from plc_emulator.gantry import AXIS_NAMES, Gantry
from plc_emulator.layout import Layouts
from plc_emulator.parameters import ParameterTable
from plc_emulator.refused import Refused
from plc_emulator.safety import Safety
from plc_emulator.sequencer import Sequencer
from plc_emulator.staged_job import NOTHING_STAGED, restage
from plc_emulator.status import EmulatorStatus
from plc_emulator.status_report import StatusReport
from plc_emulator.supply import SupplyTray

_log = logging.getLogger(__name__)


class PlcRuntime:
    def __init__(self, config: MachineConfig, plant: TerminalBlock, *, seed: int = 0, conveyor: Conveyor | None = None,
                 start_mm: Mapping[str, float] | None = None, speed_factor: float | None = None) -> None:
        self.config = config
        self.plant = plant
        self._lock = threading.RLock()
        self.clock = ScanClock(config.plc.scan_s, config.plc.speed_factor if speed_factor is None else speed_factor)
        rng = random.Random(seed)
        if start_mm is None:  # the head is wherever it was left at power-off
            start_mm = {a: rng.uniform(0.1, 0.9) * getattr(config.axes, a).stroke_mm for a in AXIS_NAMES}
        self.gantry = Gantry(config.axes, config.jaw, dict(start_mm))
        self.faults = Faults(self.gantry, seed)
        self.faults.on_power_cycle = self.power_up
        self.state = State.BOOT
        self.resume_state = State.IDLE  # where RESUME (or the end of an alarm) goes back to
        self.params = ParameterTable(config)
        self.layouts = Layouts(config, self.params)
        self.staged: JobRequest = NOTHING_STAGED
        self.sequencer: Sequencer | None = None
        self.last_job: Sequencer | None = None
        self.supply = SupplyTray(config.tray.tray_spec())
        self.safety = Safety(self)
        self.cycle = AutoCycle(self)
        self.conveyor_link = ConveyorLink(self, conveyor if conveyor is not None else default_conveyor(config))
        self.handlers = self.cycle.handlers()
        self.report = StatusReport(self)
        self._plant_inputs = PlantInputs()
        self.seen = PlantInputs()  # the inputs as the last scan's logic saw them
        self.ack_seq = 0
        self.ack = CommandAnswer(CommandResult.NONE)
        self.heartbeat = 0
        self.powered_up_s = 0.0  # PLC time of the last power-up: plc_time_ms counts from it
        self.power_ups = 1  # boots, retained memory (the contract's power_ups)
        self._thread: threading.Thread | None = None
        self._stop_event = threading.Event()
        self._bus = BusImage(self.report.build)  # what the bus reads while the loop runs (plc_emulator.bus_image)

    # ==== the bus-facing API =====================================================================
    @bus_entry
    def command(self, seq: int, command: Command | int, args: Mapping | None = None) -> CommandResult:
        """Run `command` if `seq` differs from the last one handled; the (seq, answer) pair is kept for status.

        `args` may carry parameters for this command (e.g. jog_axis, jog_distance_mm), set first."""
        with self._lock:
            if seq == self.ack_seq:
                return self.ack.result
            self.ack_seq = seq
            self.ack = self._answer(command, dict(args or {}))
            return self.ack.result

    def _answer(self, command: Command | int, args: dict) -> CommandAnswer:
        try:
            command = Command(int(command))
        except ValueError:
            return CommandAnswer(CommandResult.REFUSED_UNKNOWN_COMMAND, f"unknown command {int(command)}")
        try:
            for name, value in args.items():
                self.set_parameter(name, value)
        except Refused as exc:
            return CommandAnswer(CommandResult.REFUSED_BAD_ARGUMENT, f"{command.name} refused: {exc}")
        return execute(self, command, args)

    @bus_entry
    def stage_job(self, **parts) -> None:
        """Update part of the staged job (job_id, tray_rows, tray_cols, cull_mask, replant_mask, cull_order);
        Refused and nothing changes if a part is wrong. START_JOB checks the job as a whole (staged_job.py)."""
        with self._lock:
            self.staged = restage(self.staged, **parts)

    @bus_entry
    def set_parameter(self, name: str, value: float) -> None:
        with self._lock:
            self.params.set(name, value, job_in_hand=self.sequencer.job_id if self.sequencer is not None else 0)

    @bus_entry
    def host_heartbeat(self, value: int) -> None:
        with self._lock:
            self.safety.host_heartbeat(value)

    @bus_entry
    def set_estop_coil(self, on: bool) -> None:
        with self._lock:
            self.safety.estop_coil = bool(on)

    def status(self) -> EmulatorStatus:
        """While the scan loop runs, the status it last published (lock-free for the bus threads); else a fresh one."""
        published = self._bus.read()
        if published is not None:
            return published
        with self._lock:
            return self.report.build()

    # ==== time ====================================================================================
    def scan(self) -> None:
        """One PLC scan: inputs, logic, outputs."""
        with self._lock:
            now_s = self.clock.begin_scan()
            self.faults.tick(now_s)
            inputs = self.faults.apply(self._plant_inputs)
            self.seen = inputs
            try:
                if not self.faults.booting():  # a booting PLC runs no program: its outputs stay off
                    self._logic(now_s, inputs)
            except Exception:  # a program fault must stop the machine, not the scan (the bus keeps answering)
                _log.exception("PLC program fault at t=%.3f s in state %s: motion halted", now_s, self.state.name)
                self.safety.program_fault(now_s)
            self._plant_inputs = self.plant.exchange(self._outputs(), self.clock.scan_s)
            self.clock.end_scan()
            if self._thread is not None:
                self._bus.publish_if_due()

    def run_for(self, seconds: float) -> None:
        end = self.clock.now_s + seconds
        while self.clock.now_s < end - 1e-9:
            self.scan()

    def run_until(self, predicate: Callable[[PlcRuntime], bool], timeout_s: float) -> bool:
        """Scan until predicate(runtime) holds (True) or timeout_s of emulated time pass (False)."""
        end = self.clock.now_s + timeout_s
        while not predicate(self):
            if self.clock.now_s >= end - 1e-9:
                return False
            self.scan()
        return True

    def start(self) -> None:
        """Run the scan loop in a thread, paced by the speed factor."""
        if self._thread is not None:
            return
        self._stop_event.clear()
        self.clock.restart_pacing()
        self._thread = threading.Thread(target=self._loop, name="plc-scan", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        thread = self._thread
        if thread is None:
            return
        self._stop_event.set()
        thread.join()
        self._thread = None
        self._bus.withdraw()

    def _loop(self) -> None:
        while not self._stop_event.is_set():
            self.scan()
            self._bus.give_way()
            self.clock.pace()

    @bus_entry
    def set_speed_factor(self, factor: float) -> None:
        """1 real time, N scaled, 0 as fast as possible; the logic is the same at every factor."""
        if not 0 <= factor <= 1000:
            raise UserError(f"speed factor {factor:g} must lie in 0 .. 1000")
        with self._lock:
            self.clock.speed_factor = float(factor)
            self.clock.restart_pacing()

    @property
    def speed_factor(self) -> float:
        return self.clock.speed_factor

    @property
    def now_s(self) -> float:
        return self.clock.now_s

    # ==== power ==================================================================================
    def power_up(self) -> None:
        """The state of a PLC just powered up (Faults.power_cycle): the runtime's memory is gone, what is physical stays.

        Lost: the state (BOOT), the staged job, the job in hand and the last job's ledger, the alarm, the e-stop coil
        and command, the watchdog (unarmed until the host beats), the command handshake, the parameters (back to
        their stored values: the configuration's), the homing (every axis unhomed, its step counter and driver alarm
        cleared, the jaw's command off: it opens) and the conveyor's tracking (conveyor.controller power_up).
        Kept as retained memory (docs/plc.md): the supply tray's count of seedlings taken, the capture counter
        (the camera numbers its pictures by it) and the count of power-ups (+1 here: the host tells a reboot by it).
        Kept because physical: the carriages where they stand, the trays, the bench faults. The clock goes on (it
        stands for the bench's time, which a reboot does not reset); `plc_time_ms`, the contract's time since
        power-up, begins again at 0."""
        with self._lock:
            self.gantry.halt()
            for axis in self.gantry.axes.values():
                axis.reset()
                axis.homed = False
                axis.steps = 0
                axis.drive.sync_counter(0)
            self.gantry.jaw.reset()
            self.gantry.jaw.closed = False
            captures = self.conveyor_link.captures
            conveyor = self.conveyor_link.conveyor
            if hasattr(conveyor, "power_up"):
                conveyor.power_up()
            self.state = State.BOOT
            self.resume_state = State.IDLE
            self.params = ParameterTable(self.config)
            self.layouts = Layouts(self.config, self.params)
            self.staged = NOTHING_STAGED
            self.sequencer = None
            self.last_job = None
            self.safety = Safety(self)
            self.cycle = AutoCycle(self)
            self.conveyor_link = ConveyorLink(self, conveyor)
            self.conveyor_link.captures = captures
            self.handlers = self.cycle.handlers()
            self.report = StatusReport(self)
            self.ack_seq = 0
            self.ack = CommandAnswer(CommandResult.NONE)
            self.heartbeat = 0
            self.powered_up_s = self.clock.now_s
            self.power_ups = (self.power_ups + 1) & 0xFFFF

    # ==== the scan's logic ===============================================================================
    def _logic(self, now_s: float, inputs: PlantInputs) -> None:
        self.heartbeat = (self.heartbeat + 1) & 0xFFFFFFFF
        if self.safety.estop_active(inputs):
            if self.state != State.ESTOP:
                self.safety.enter_estop()
            self.conveyor_link.stop_belt()
            return
        if self.state == State.ESTOP:
            self.conveyor_link.stop_belt()
            return
        self.safety.check_watchdog(now_s)
        self.safety.check_overruns(now_s)
        for name in self.gantry.update(now_s):
            self.safety.raise_alarm(name, now_s)
        self.conveyor_link.scan(now_s, inputs)
        handler = self.handlers.get(self.state)
        if handler is not None:
            handler(now_s, inputs)

    def _outputs(self) -> PlantOutputs:
        x, y, z = self.gantry.true_position_mm()
        belt_run, belt_speed = self.conveyor_link.belt_command if self.state not in (State.ESTOP, State.ALARM) else (False, 0.0)
        return PlantOutputs(
            belt_run=belt_run,
            belt_speed_mm_s=belt_speed if belt_run else 0.0,
            x_mm=x,
            y_mm=y,
            z_mm=z,
            jaw_closed=self.gantry.jaw.closed,
            carry_speed_x_mm_s=self.params["x_speed_mm_s"],
            carry_speed_z_mm_s=self.params["z_speed_mm_s"],
            picking_depth_mm=self.params["picking_depth_mm"],
            capture_seq=self.conveyor_link.captures,
        )

    # ==== what the parts share ============================================================================
    def input_image(self) -> PlantInputs:
        """The input image as of the last scan's I/O update (what a command handled between scans sees)."""
        return self.faults.apply(self._plant_inputs)

    def end_job_abandoned(self) -> None:
        if self.sequencer is not None:
            self.sequencer.abandon()
            self.retire_job(self.clock.now_s)

    def retire_job(self, now_s: float) -> None:
        """The job in hand has ended: it becomes the last job, whose results the status keeps."""
        seq = self.sequencer
        if seq.ended_s is None:
            seq.ended_s = now_s
        self.last_job = seq
        self.sequencer = None

    def travel_z(self) -> float:
        """The travel plane of the job in hand, else of the line's default tray."""
        return self.layouts.travel_z(self.sequencer.layout if self.sequencer is not None else None)
