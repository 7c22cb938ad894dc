"""PlcRuntime: the emulated PLC, one fixed scan after another, protocol-neutral.

Each scan reads the inputs (from the plant, through any injected fault), runs safety
(e-stop, host watchdog), the axes, the conveyor's rule table, the state machine and the
sequencer, and writes the outputs to the plant. Nothing else passes between PLC and plant.

The bus adapters (Modbus, CANopen) call command / stage_job / set_parameter / host_heartbeat /
set_estop_coil / status from their own threads while the scan loop runs: every entry point
takes the same lock as the scan, so a scan never sees half an update. Commands are decided
at once (the result is returned and kept for status); the motion they start happens in the
following scans.
"""

from __future__ import annotations

import logging
import math
import random
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from core.config import MachineConfig
from core.contract.vocabulary import ALARM_BY_CODE, ALARM_BY_NAME, AlarmInfo, CellResult, Command, CommandResult, State
from core.errors import UserError
from core.plant_io import Plant, PlantInputs, PlantOutputs
from core.tray import MAX_CELLS, MAX_COLS, MAX_ROWS, TraySpec, TraySpecError
from plc_emulator.axis import AxisRefused
from plc_emulator.blend import discard_release_half_mm
from plc_emulator.bus_image import BusImage, bus_entry
from plc_emulator.clock import ScanClock
from plc_emulator.faults import Faults
from plc_emulator.gantry import AXIS_NAMES, Gantry
from plc_emulator.layout import Layout, LayoutError
from plc_emulator.sequencer import Sequencer, SequencerOptions
from plc_emulator.states import check_command
from plc_emulator.status import PlcInputs, PlcStatus, StepTiming
from plc_emulator.supply import SupplyTray

_log = logging.getLogger(__name__)

WATCHED_STATES = frozenset(State) - {State.ALARM, State.ESTOP}  # once armed, a lost host is an alarm wherever it happens
PARK_TOLERANCE_MM = 0.5
NO_ALARM = ALARM_BY_CODE[0]


class Refused(UserError):
    """A write the PLC will not take; kind: illegal_address | illegal_value | busy (Modbus 02 / 03 / 06, SDO aborts)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class Parameter:
    """A working parameter the host may set: its range comes from the machine's configuration."""

    name: str
    unit: str
    low: Callable[[MachineConfig], float]
    high: Callable[[MachineConfig], float]
    default: Callable[[MachineConfig], float]
    locked_during_job: bool = True
    integer: bool = False


def _speed(axis: str) -> Parameter:
    return Parameter(f"{axis}_speed_mm_s", "mm/s", lambda c: 1.0, lambda c: getattr(c.axes, axis).max_speed_mm_s,
                     lambda c: getattr(c.axes, axis).working_speed_mm_s)


PARAMETERS: dict[str, Parameter] = {
    p.name: p
    for p in (
        _speed("x"),
        _speed("y"),
        _speed("z"),
        Parameter("picking_depth_mm", "mm", lambda c: 5.0,
                  lambda c: min(100.0, c.axes.z.stroke_mm - max(c.work_station.z_top_mm, c.supply.z_top_mm)),
                  lambda c: c.pick.picking_depth_mm),
        Parameter("safe_height_mm", "mm", lambda c: 0.0, lambda c: min(300.0, c.work_station.z_top_mm, c.supply.z_top_mm),
                  lambda c: c.pick.safe_height_mm),
        Parameter("substrate_moisture_pct", "%", lambda c: 0.0, lambda c: 100.0, lambda c: c.pick.substrate_moisture_pct),
        Parameter("jog_axis", "", lambda c: 0, lambda c: 2, lambda c: 0, locked_during_job=False, integer=True),
        Parameter("jog_distance_mm", "mm", lambda c: -max(getattr(c.axes, a).stroke_mm for a in AXIS_NAMES),
                  lambda c: max(getattr(c.axes, a).stroke_mm for a in AXIS_NAMES), lambda c: 0.0, locked_during_job=False),
    )
}


def default_conveyor(config: MachineConfig):
    """The conveyor engineer's rule-based controller for this machine's line."""
    from conveyor.controller import ConveyorController

    if hasattr(ConveyorController, "for_machine"):
        return ConveyorController.for_machine(config)
    return ConveyorController(config.conveyor)


class PlcRuntime:
    def __init__(self, config: MachineConfig, plant: Plant, *, seed: int = 0, conveyor=None,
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
        self.conveyor = conveyor if conveyor is not None else default_conveyor(config)
        self.state = State.BOOT
        self.alarm: AlarmInfo = NO_ALARM
        self._params = {name: float(p.default(config)) for name, p in PARAMETERS.items()}
        self._staged: dict = {"job_id": 0, "tray_rows": 0, "tray_cols": 0, "cull_mask": frozenset(),
                              "replant_mask": frozenset(), "cull_order": ()}
        self.sequencer: Sequencer | None = None
        self.last_job: Sequencer | None = None
        self.supply = SupplyTray(config.tray.tray_spec())
        self._plant_inputs = PlantInputs()
        self._seen = PlantInputs()
        self._ack_seq = 0
        self._ack_result = CommandResult.NONE
        self._ack_message = ""
        self._estop_coil = False
        self._estop_command = False
        self._hb_value: int | None = None
        self._hb_changed_s = 0.0  # PLC time of the last change of host_heartbeat
        self._hb_changed_wall_s = 0.0  # and wall-clock time: the host lives in the real world
        self._homing_phase = ""
        self._resume_state = State.IDLE
        self._auto_off = False
        self._parked = False
        self._belt = (False, 0.0)
        self._decision = None
        self._captures = 0
        self._between: list[int] = []  # capture numbers of trays between sensor 1 and the work station
        self._station_capture = 0
        self._conveyor_alarm = False
        self.heartbeat = 0
        self._thread: threading.Thread | None = None
        self._stop_event = threading.Event()
        self._layouts: dict[tuple, Layout] = {}
        self._timings_cache: tuple[int, int, tuple[StepTiming, ...]] = (0, 0, ())
        self._bus = BusImage(self._build_status)  # what the bus reads while the loop runs (plc_emulator.bus_image)

    # ==== the bus-facing API =====================================================================
    @bus_entry
    def command(self, seq: int, command: Command | int, args: Mapping | None = None) -> CommandResult:
        """Run `command` if `seq` differs from the last one handled; the (seq, result) pair is kept for status.

        `args` may carry parameters for this command (e.g. jog_axis, jog_distance_mm), set first."""
        with self._lock:
            if seq == self._ack_seq:
                return self._ack_result
            self._ack_seq = seq
            self._ack_result, self._ack_message = self._command(command, dict(args or {}))
            return self._ack_result

    def _command(self, command: Command | int, args: dict) -> tuple[CommandResult, str]:
        try:
            command = Command(int(command))
        except ValueError:
            return CommandResult.REFUSED_UNKNOWN_COMMAND, f"unknown command {int(command)}"
        try:
            for name, value in args.items():
                self.set_parameter(name, value)
        except Refused as exc:
            return CommandResult.REFUSED_BAD_ARGUMENT, f"{command.name} refused: {exc}"
        return self._execute(command, args)

    @bus_entry
    def stage_job(self, *, job_id: int | None = None, tray_rows: int | None = None, tray_cols: int | None = None,
                  cull_mask: frozenset[int] | None = None, replant_mask: frozenset[int] | None = None,
                  cull_order: tuple[int, ...] | None = None) -> None:
        """Update part of the staged job; START_JOB checks it as a whole.

        replant_mask: cells of the cull mask to replant without a cull (their plug is known gone);
        cull_order: the staged cull mask's cells, each once, in the order to work them (empty: row-major,
        the paper's); anything else is refused. A new cull_mask clears both unless given in the same
        call, so a host that never uses them is never surprised."""
        with self._lock:
            staged = dict(self._staged)
            if job_id is not None:
                if not 1 <= int(job_id) <= 0xFFFFFFFF:
                    raise Refused("illegal_value", f"job_id {job_id} must lie in 1 .. 4294967295")
                staged["job_id"] = int(job_id)
            for key, value, high in (("tray_rows", tray_rows, MAX_ROWS), ("tray_cols", tray_cols, MAX_COLS)):
                if value is not None:
                    if not 1 <= int(value) <= high:
                        raise Refused("illegal_value", f"{key} {value} must lie in 1 .. {high}")
                    staged[key] = int(value)
            if staged["tray_rows"] * staged["tray_cols"] > MAX_CELLS:
                raise Refused("illegal_value", f"a {staged['tray_rows']}x{staged['tray_cols']} tray has more than {MAX_CELLS} cells")
            if cull_mask is not None:
                staged["cull_mask"] = _cells_in_tray("cull_mask", cull_mask, staged)
                staged["replant_mask"] = frozenset()
                staged["cull_order"] = ()
            if replant_mask is not None:
                staged["replant_mask"] = _cells_in_tray("replant_mask", replant_mask, staged)
            if cull_order is not None:
                staged["cull_order"] = _checked_order(tuple(int(i) for i in cull_order), staged["cull_mask"])
            self._staged = staged

    @bus_entry
    def set_parameter(self, name: str, value: float) -> None:
        with self._lock:
            p = PARAMETERS.get(name)
            if p is None:
                raise Refused("illegal_address", f"no parameter {name!r}; parameters: {', '.join(PARAMETERS)}")
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise Refused("illegal_value", f"{name} must be a number, got {value!r}") from None
            low, high = p.low(self.config), p.high(self.config)
            if not math.isfinite(value) or not low <= value <= high or (p.integer and value != int(value)):
                raise Refused("illegal_value", f"{name} = {value:g} {p.unit} is out of range {low:g} .. {high:g}".rstrip())
            if p.locked_during_job and self.sequencer is not None and self._params[name] != value:
                raise Refused("busy", f"{name} cannot change while job {self.sequencer.job_id} runs")
            self._params[name] = value

    @bus_entry
    def host_heartbeat(self, value: int) -> None:
        with self._lock:
            if value != self._hb_value:
                self._hb_value = value
                self._heard_host()

    @bus_entry
    def set_estop_coil(self, on: bool) -> None:
        with self._lock:
            self._estop_coil = bool(on)

    # ==== time ====================================================================================
    def scan(self) -> None:
        """One PLC scan: inputs, logic, outputs."""
        with self._lock:
            now = self.clock.begin_scan()
            self.faults.tick(now)
            inputs = self.faults.apply(self._plant_inputs)
            self._seen = inputs
            try:
                self._logic(now, inputs)
            except Exception:  # a program fault must stop the machine, not the scan (the bus keeps answering)
                _log.exception("PLC program fault at t=%.3f s in state %s: motion halted", now, self.state.name)
                self._program_fault(now)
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
    def now_s(self) -> float:
        return self.clock.now_s

    # ==== the scan's logic ===============================================================================
    def _logic(self, now: float, inputs: PlantInputs) -> None:
        self.heartbeat = (self.heartbeat + 1) & 0xFFFFFFFF
        if inputs.estop_pressed or self._estop_coil or self._estop_command:
            if self.state != State.ESTOP:
                self._enter_estop()
            self._belt = (False, 0.0)
            return
        if self.state == State.ESTOP:
            self._belt = (False, 0.0)
            return
        self._check_watchdog(now)
        self._check_overruns(now)
        for name in self.gantry.update(now):
            self._raise(name, now)
        self._conveyor_scan(now, inputs)
        handler = self._HANDLERS.get(self.state)
        if handler is not None:
            handler(self, now, inputs)

    def _conveyor_scan(self, now: float, inputs: PlantInputs) -> None:
        state = self.state
        stopped = state in (State.ALARM, State.PAUSED) or (self.gantry.homed and not self._parked and state.is_auto)
        decision = self.conveyor.scan(now, inputs, auto_on=state.is_auto or state == State.PAUSED,
                                      job_done=state == State.AUTO_RELEASE and self._parked, stop=stopped)
        self._decision = decision
        self._belt = (bool(decision.belt_run), float(decision.belt_speed_mm_s)) if not stopped else (False, 0.0)
        if decision.capture:
            self._captures += 1
            self._between.append(getattr(decision, "capture_no", 0) or self._captures)
        if decision.alarm and not self._conveyor_alarm:
            self._conveyor_alarm = True
            self._raise(decision.alarm, now)

    def _on_station(self, decision) -> None:
        number = getattr(decision, "station_capture_no", None)
        if number is None:
            number = self._between.pop(0) if self._between else 0
        else:
            self._between = [c for c in self._between if c > number]
        self._station_capture = number

    # ---- state handlers -----------------------------------------------------------------------
    def _homing(self, now: float, inputs: PlantInputs) -> None:
        g = self.gantry
        if self._homing_phase == "z" and g.z.homed and not g.z.busy:
            self._homing_phase = "xy"
            g.start_homing_xy(now)
        elif self._homing_phase == "xy" and g.homed and not g.busy:
            self._homing_phase = ""
            self.state = State.IDLE

    def _wait_tray(self, now: float, inputs: PlantInputs) -> None:
        if self._auto_off:
            self._go_idle()
            return
        if not self._park(now):
            return
        if self._decision.tray_at_station:
            self._on_station(self._decision)
            self.state = State.AUTO_WAIT_JOB

    def _wait_job(self, now: float, inputs: PlantInputs) -> None:
        if self._auto_off:
            self._go_idle()
            return
        self._park(now)

    def _working(self, now: float, inputs: PlantInputs) -> None:
        seq = self.sequencer
        event = seq.scan(now, inputs.jaw_gripping, inputs.supply_present)
        if event == "done":
            self._retire_job(now)
            self._parked = False
            # a stopped job leaves its tray for the host to decide; with closed-loop verification a finished one
            # waits for the host's re-image and retry job too. An empty job releases it.
            hold = seq.stop_requested or (self.config.plc.hold_tray_after_job and bool(seq.cells))
            self.state = State.AUTO_WAIT_JOB if hold else State.AUTO_RELEASE
        elif event is not None:
            self._raise(event, now)

    def _paused(self, now: float, inputs: PlantInputs) -> None:
        if self.sequencer is not None:
            self._working(now, inputs)
            if self.sequencer is None and self.state != State.ALARM:  # the job ended with its last step: stay paused
                self._resume_state = self.state
                self.state = State.PAUSED

    def _release(self, now: float, inputs: PlantInputs) -> None:
        if not self._park(now):
            return
        if self._decision.tray_released:
            self._station_capture = 0
            if self._auto_off:
                self._go_idle()
            else:
                self.state = State.AUTO_WAIT_TRAY

    _HANDLERS = {
        State.HOMING: _homing,
        State.AUTO_WAIT_TRAY: _wait_tray,
        State.AUTO_WAIT_JOB: _wait_job,
        State.AUTO_WORKING: _working,
        State.AUTO_RELEASE: _release,
        State.PAUSED: _paused,
    }

    def _park(self, now: float) -> bool:
        """Raise Z to home height, then go to the park position off the belt; True once there."""
        if self._parked:
            return True
        g = self.gantry
        if g.busy:
            return False
        px, py, pz = self.config.axes.park_x_mm, self.config.axes.park_y_mm, 0.0
        x, y, z = g.position_mm()
        speeds = self._travel_speeds()
        if z > pz + PARK_TOLERANCE_MM:
            g.move_z(pz, speeds[2], now)
            return False
        if abs(x - px) > PARK_TOLERANCE_MM or abs(y - py) > PARK_TOLERANCE_MM:
            g.move_xy(px, py, (speeds[0], speeds[1]), self._travel_z(), now)
            return False
        self._parked = True
        return True

    def _go_idle(self) -> None:
        self._auto_off = False
        self.state = State.IDLE

    # ---- safety --------------------------------------------------------------------------------
    def _enter_estop(self) -> None:
        self.gantry.halt()
        if self.sequencer is not None:
            self.sequencer.abandon()
            self._retire_job(self.clock.now_s)
        for axis in self.gantry.axes.values():
            axis.homed = False
        self._homing_phase = ""
        self._parked = False
        self.alarm = ALARM_BY_NAME["ESTOP"]
        self.state = State.ESTOP

    def _heard_host(self) -> None:
        self._hb_changed_s = self.clock.now_s
        self._hb_changed_wall_s = wall_clock_s()

    def _check_watchdog(self, now: float) -> None:
        """The host is silent once the timeout has passed in PLC time AND in wall-clock time. At speed factor 1 the
        two agree; faster (or 0) a healthy host beating in real time would look silent by PLC time alone, slower
        the PLC's own time is what it waits for."""
        if self._hb_value is None or self.state not in WATCHED_STATES:
            return
        timeout = self.config.bus.host_heartbeat_timeout_s
        if now - self._hb_changed_s > timeout and wall_clock_s() - self._hb_changed_wall_s > timeout:
            self._raise("HOST_WATCHDOG", now, lift=True)

    def _check_overruns(self, now: float) -> None:
        limit = self.config.plc.overrun_alarm_scans
        if limit and self.clock.speed_factor == 1.0 and self.clock.consecutive_overruns >= limit and self.state != State.ALARM:
            self.clock.consecutive_overruns = 0
            self._raise("SCAN_OVERRUN", now)

    def _program_fault(self, now: float) -> None:
        """What a PLC does on a CPU fault: every axis and the jaw stop where they are, the job is
        abandoned, and the alarm says the position can no longer be trusted."""
        self.gantry.halt()
        if self.sequencer is not None:
            self.sequencer.abandon()
            self.sequencer.ended_s = now  # retired at the reset (the position must be found again first)
        self._raise("PLC_FAULT", now)

    def _raise(self, name: str, now: float, *, lift: bool = False) -> None:
        info = ALARM_BY_NAME[name]
        if self.state == State.ALARM and self.alarm.code:
            if info.position_trusted or not self.alarm.position_trusted:
                return  # the first alarm stands unless a worse one (position lost) follows
        else:
            self._resume_state = self.state
        self.alarm = info
        seq = self.sequencer
        if seq is not None and not name.startswith("SUPPLY_"):
            seq.suspend()
        if not info.position_trusted:
            for axis in self.gantry.axes.values():
                axis.homed = False
        if lift and self.gantry.z.homed:
            holding = self.gantry.jaw.closed and self._seen.jaw_gripping
            speed = self._params["z_speed_mm_s"] if holding else self._travel_speeds()[2]
            self.gantry.controlled_stop(now, lift_to_mm=self._travel_z(), lift_speed_mm_s=speed)
        else:
            self.gantry.controlled_stop(now)
        self._homing_phase = ""
        self.state = State.ALARM

    # ---- outputs -------------------------------------------------------------------------------
    def _outputs(self) -> PlantOutputs:
        x, y, z = self.gantry.true_position_mm()
        belt_run, belt_speed = self._belt if self.state not in (State.ESTOP, State.ALARM) else (False, 0.0)
        return PlantOutputs(
            belt_run=belt_run,
            belt_speed_mm_s=belt_speed if belt_run else 0.0,
            x_mm=x,
            y_mm=y,
            z_mm=z,
            jaw_closed=self.gantry.jaw.closed,
            carry_speed_x_mm_s=self._params["x_speed_mm_s"],
            carry_speed_z_mm_s=self._params["z_speed_mm_s"],
            picking_depth_mm=self._params["picking_depth_mm"],
            capture_seq=self._captures,
        )

    # ==== commands ===================================================================================
    def _input_image(self) -> PlantInputs:
        """The input image as of the last scan's I/O update (what a command handled between scans sees)."""
        return self.faults.apply(self._plant_inputs)

    def _execute(self, command: Command, args: dict) -> tuple[CommandResult, str]:
        result, message = check_command(command, self.state, homed=self.gantry.homed)
        if result != CommandResult.ACCEPTED:
            return result, message
        return self._COMMANDS[command](self, args)

    def _cmd_none(self, args) -> tuple[CommandResult, str]:
        return CommandResult.ACCEPTED, ""

    def _cmd_home(self, args) -> tuple[CommandResult, str]:
        self.state = State.HOMING
        self._homing_phase = "z"
        self._parked = False
        self.gantry.start_homing_z(self.clock.now_s)
        return CommandResult.ACCEPTED, ""

    def _cmd_auto_on(self, args) -> tuple[CommandResult, str]:
        self._auto_off = False
        self._parked = False
        self.state = State.AUTO_WAIT_TRAY
        return CommandResult.ACCEPTED, ""

    def _cmd_auto_off(self, args) -> tuple[CommandResult, str]:
        if self.state in (State.AUTO_WAIT_TRAY, State.AUTO_WAIT_JOB):
            self._go_idle()
        else:
            self._auto_off = True
        return CommandResult.ACCEPTED, ""

    def _cmd_start_job(self, args) -> tuple[CommandResult, str]:
        staged = self._staged
        if not staged["job_id"]:
            return CommandResult.REFUSED_INVALID_JOB, "START_JOB refused: no job_id staged"
        if not staged["tray_rows"] or not staged["tray_cols"]:
            return CommandResult.REFUSED_INVALID_JOB, "START_JOB refused: tray_rows and tray_cols are not staged"
        try:
            spec = self.config.tray.tray_spec(f"{staged['tray_rows']}x{staged['tray_cols']}")
        except TraySpecError as exc:
            return CommandResult.REFUSED_INVALID_JOB, f"START_JOB refused: {exc}"
        outside = sorted(i for i in staged["cull_mask"] if i >= spec.cell_count)
        if outside:
            return CommandResult.REFUSED_INVALID_JOB, f"START_JOB refused: cull_mask cell {outside[0]} is outside tray {spec.name}"
        stray = sorted(staged["replant_mask"] - staged["cull_mask"])
        if stray:
            return CommandResult.REFUSED_INVALID_JOB, f"START_JOB refused: replant_mask cell {stray[0]} is not in cull_mask"
        try:
            layout = self._layout(spec)
        except LayoutError as exc:
            return CommandResult.REFUSED_TRAY_DOES_NOT_FIT, f"START_JOB refused: {exc}"
        if staged["cull_mask"] and not self._input_image().supply_present:
            return CommandResult.REFUSED_NO_SUPPLY, "START_JOB refused: no supply tray on the supply table"
        p = self._params
        pick = self.config.pick
        options = SequencerOptions(
            travel_speeds_mm_s=self._travel_speeds(),
            working_speeds_mm_s=(p["x_speed_mm_s"], p["y_speed_mm_s"], p["z_speed_mm_s"]),
            cull_carry=pick.cull_carry,
            cull_retries=pick.cull_retries,
            replant_retries=pick.replant_retries,
            motion=self.config.plc.motion,
            supply_order=self.config.cull.supply_order,
            safe_height_mm=p["safe_height_mm"],
            plug_clearance_mm=pick.plug_clearance_mm,
            picking_depth_mm=p["picking_depth_mm"],
            discard_half_mm=discard_release_half_mm(self.config.discard),
        )
        self.sequencer = Sequencer(staged["job_id"], layout, list(staged["cull_mask"]), self.gantry, self.supply, options,
                                   replant_only=staged["replant_mask"], order=staged["cull_order"] or None)
        self.sequencer.started_s = self.clock.now_s
        self.state = State.AUTO_WORKING
        return CommandResult.ACCEPTED, ""

    def _cmd_pause(self, args) -> tuple[CommandResult, str]:
        self._resume_state = self.state
        if self.sequencer is not None:
            self.sequencer.pause_requested = True
        self.state = State.PAUSED
        return CommandResult.ACCEPTED, ""

    def _cmd_resume(self, args) -> tuple[CommandResult, str]:
        if self.sequencer is not None:
            self.sequencer.pause_requested = False
            self.state = State.AUTO_WORKING
        else:
            self.state = self._resume_state if self._resume_state.is_auto else State.AUTO_WAIT_TRAY
        return CommandResult.ACCEPTED, ""

    def _cmd_stop(self, args) -> tuple[CommandResult, str]:
        if self.sequencer is None:
            return CommandResult.ACCEPTED, ""
        self.sequencer.stop_requested = True
        self.sequencer.pause_requested = False
        self.state = State.AUTO_WORKING
        return CommandResult.ACCEPTED, ""

    def _cmd_reset(self, args) -> tuple[CommandResult, str]:
        if self.state == State.ESTOP:
            if self._input_image().estop_pressed or self._estop_coil:
                return CommandResult.REFUSED_ESTOP, "RESET_ALARM refused: release the e-stop (button and coil) first"
            self._estop_command = False
            self._reset_devices()
            self.alarm = NO_ALARM
            self.state = State.BOOT
            return CommandResult.ACCEPTED, ""
        if self.alarm.name.startswith("SUPPLY_"):
            return CommandResult.REFUSED_ALARM, f"RESET_ALARM refused: {self.alarm.name}: {self.alarm.clear}"
        self._reset_devices()
        self.alarm = NO_ALARM
        self._heard_host()
        if not self.gantry.homed:
            self._end_job_abandoned()
            self.state = State.BOOT
        elif self.sequencer is not None:
            self.sequencer.resume(self.gantry.jaw.closed, self._input_image().jaw_gripping)
            self.sequencer.pause_requested = False
            self.state = State.AUTO_WORKING
        else:
            self.state = State.IDLE
        return CommandResult.ACCEPTED, ""

    def _reset_devices(self) -> None:
        for axis in self.gantry.axes.values():
            axis.reset()
        self.gantry.jaw.reset()
        if self._conveyor_alarm and hasattr(self.conveyor, "reset_alarm"):
            self.conveyor.reset_alarm()
        self._conveyor_alarm = False
        self._parked = False

    def _end_job_abandoned(self) -> None:
        if self.sequencer is not None:
            self.sequencer.abandon()
            self._retire_job(self.clock.now_s)

    def _retire_job(self, now: float) -> None:
        """The job in hand has ended: it becomes the last job, whose results the status keeps."""
        seq = self.sequencer
        if seq.ended_s is None:
            seq.ended_s = now
        self.last_job = seq
        self.sequencer = None

    def _cmd_jog(self, args) -> tuple[CommandResult, str]:
        axis = AXIS_NAMES[int(self._params["jog_axis"])]
        distance = self._params["jog_distance_mm"]
        speed = self._params[f"{axis}_speed_mm_s"]
        try:
            self.gantry.jog(axis, distance, speed, self._travel_z(), self.clock.now_s)
        except AxisRefused as exc:
            return CommandResult.REFUSED_BAD_ARGUMENT, f"JOG refused: {exc}"
        return CommandResult.ACCEPTED, ""

    def _cmd_supply_replaced(self, args) -> tuple[CommandResult, str]:
        seq = self.sequencer
        spec = seq.spec if seq is not None else self._staged_spec() or self.config.tray.tray_spec()
        self.supply.replace(spec)
        if self.state == State.ALARM and self.alarm.name.startswith("SUPPLY_") and seq is not None:
            seq.supply_replaced()
            self.alarm = NO_ALARM
            self.state = State.PAUSED if seq.pause_requested else State.AUTO_WORKING
        return CommandResult.ACCEPTED, ""

    def _staged_spec(self) -> TraySpec | None:
        rows, cols = self._staged["tray_rows"], self._staged["tray_cols"]
        if not rows or not cols:
            return None
        try:
            return self.config.tray.tray_spec(f"{rows}x{cols}")
        except TraySpecError:
            return None

    def _cmd_manual_on(self, args) -> tuple[CommandResult, str]:
        self.state = State.MANUAL
        return CommandResult.ACCEPTED, ""

    def _cmd_manual_off(self, args) -> tuple[CommandResult, str]:
        self.state = State.IDLE
        return CommandResult.ACCEPTED, ""

    def _cmd_jaw(self, close: bool) -> tuple[CommandResult, str]:
        self.gantry.jaw.command(close, self.clock.now_s)
        return CommandResult.ACCEPTED, ""

    def _cmd_estop(self, args) -> tuple[CommandResult, str]:
        self._estop_command = True
        if self.state != State.ESTOP:
            self._enter_estop()
        return CommandResult.ACCEPTED, ""

    _COMMANDS = {
        Command.NONE: _cmd_none,
        Command.HOME: _cmd_home,
        Command.AUTO_ON: _cmd_auto_on,
        Command.AUTO_OFF: _cmd_auto_off,
        Command.START_JOB: _cmd_start_job,
        Command.PAUSE: _cmd_pause,
        Command.RESUME: _cmd_resume,
        Command.STOP: _cmd_stop,
        Command.RESET_ALARM: _cmd_reset,
        Command.JOG: _cmd_jog,
        Command.SUPPLY_REPLACED: _cmd_supply_replaced,
        Command.MANUAL_ON: _cmd_manual_on,
        Command.MANUAL_OFF: _cmd_manual_off,
        Command.JAW_OPEN: lambda self, args: self._cmd_jaw(False),
        Command.JAW_CLOSE: lambda self, args: self._cmd_jaw(True),
        Command.ESTOP: _cmd_estop,
    }

    # ==== geometry helpers ==============================================================================
    def _travel_speeds(self) -> tuple[float, float, float]:
        return tuple(getattr(self.config.axes, a).travel_speed_mm_s for a in AXIS_NAMES)

    def _layout(self, spec: TraySpec) -> Layout:
        key = (spec, self._params["picking_depth_mm"], self._params["safe_height_mm"])
        layout = self._layouts.get(key)
        if layout is None:
            layout = Layout.for_tray(self.config, spec, picking_depth_mm=key[1], safe_height_mm=key[2])
            self._layouts[key] = layout
        return layout

    def _travel_z(self) -> float:
        """The travel plane of the job in hand, else of the line's default tray."""
        if self.sequencer is not None:
            return self.sequencer.layout.travel_z_mm
        try:
            return self._layout(self.config.tray.tray_spec()).travel_z_mm
        except LayoutError:
            return 0.0

    # ==== status =========================================================================================
    def status(self) -> PlcStatus:
        """While the scan loop runs, the status it last published (lock-free for the bus threads); else a fresh one."""
        published = self._bus.read()
        return published if published is not None else self._build_status()

    def _build_status(self) -> PlcStatus:
        with self._lock:
            g = self.gantry
            job = self.sequencer or self.last_job
            counts = job.counts if job is not None else {}
            results = tuple(job.results) if job is not None else ()
            inputs = self._seen
            x, y, z = g.position_mm()
            return PlcStatus(
                state=self.state,
                alarm_code=self.alarm.code,
                alarm_name=self.alarm.name,
                alarm_text=self.alarm.text,
                homed=g.homed,
                job_id_active=self.sequencer.job_id if self.sequencer is not None else 0,
                last_job_id=job.job_id if job is not None else 0,
                job_time_s=job.elapsed_s(self.clock.now_s) if job is not None else 0.0,
                job_tray=f"{job.spec.rows}x{job.spec.cols}" if job is not None else "",
                cells_done=job.cells_done if job is not None else 0,
                culled_ok=counts.get("culled_ok", 0),
                cull_failed=counts.get("cull_failed", 0),
                replanted_ok=counts.get("replanted_ok", 0),
                replant_failed=counts.get("replant_failed", 0),
                supply_remaining=self.supply.remaining,
                supply_tray=f"{self.supply.spec.rows}x{self.supply.spec.cols}",
                x_mm=x,
                y_mm=y,
                z_mm=z,
                jaw_closed=g.jaw.closed,
                belt_run=self._belt[0] and self.state not in (State.ESTOP, State.ALARM),
                plc_heartbeat=self.heartbeat & 0xFFFF,
                command_ack_seq=self._ack_seq,
                command_result=self._ack_result,
                command_message=self._ack_message,
                cell_results=results,
                cells_done_set=frozenset(i for i, r in enumerate(results)
                                         if r in (CellResult.OK, CellResult.CULL_FAILED, CellResult.REPLANT_FAILED)),
                capture_seq=self._captures,
                station_capture_seq=self._station_capture,
                estop_coil=self._estop_coil,
                inputs=PlcInputs(
                    sensor1=inputs.sensor1, sensor2=inputs.sensor2, estop_input=inputs.estop_pressed,
                    x_home=g.x.drive.home_switch, y_home=g.y.drive.home_switch, z_home=g.z.drive.home_switch,
                    jaw_gripping=inputs.jaw_gripping, supply_present=inputs.supply_present, belt_moving=inputs.belt_moving,
                ),
                parameters=dict(self._params),
                scan=self.clock.stats(),
                now_s=self.clock.now_s,
                step=self.sequencer.step_name if self.sequencer is not None else "",
                step_timings=self._timings(job),
                cell_cycle_s=dict(job.cycle_s) if job is not None else {},
                cell_supply_cell=dict(job.supply_cells) if job is not None else {},
            )

    def _timings(self, job: Sequencer | None) -> tuple[StepTiming, ...]:
        if job is None:
            return ()
        key_id, length, cached = self._timings_cache
        if key_id == id(job) and length == len(job.timings):
            return cached
        timings = tuple(StepTiming(*t) for t in job.timings)
        self._timings_cache = (id(job), len(job.timings), timings)
        return timings


def wall_clock_s() -> float:
    """Real time for the host watchdog (the host beats in the real world whatever the speed factor)."""
    return time.monotonic()


def _cells_in_tray(name: str, mask, staged: dict) -> frozenset[int]:
    """The mask's cells, refused (naming the first cell outside) unless all lie in the staged tray."""
    cells = frozenset(int(i) for i in mask)
    limit = staged["tray_rows"] * staged["tray_cols"]
    outside = sorted(i for i in cells if not 0 <= i < limit)
    if outside:
        raise Refused("illegal_value", f"{name} cell {outside[0]} is outside the staged "
                                       f"{staged['tray_rows']}x{staged['tray_cols']} tray (cells 0 .. {limit - 1})")
    return cells


def _checked_order(order: tuple[int, ...], cull_mask: frozenset[int]) -> tuple[int, ...]:
    """An order to work a job in: the cull mask's cells, each once (empty: row-major)."""
    if not order:
        return order
    twice = sorted(i for i, n in Counter(order).items() if n > 1)
    stray = sorted(set(order) - cull_mask)
    missing = sorted(cull_mask - set(order))
    if twice or stray or missing:
        what = (f"lists cell {twice[0]} twice" if twice else f"cell {stray[0]} is not in the staged cull_mask" if stray
                else f"leaves out cell {missing[0]} of the cull_mask")
        raise Refused("illegal_value", f"cull_order {what}: give the cull_mask's {len(cull_mask)} cells, each once "
                                       "(or none: row-major)")
    return order
