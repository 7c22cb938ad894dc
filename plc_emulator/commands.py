"""The command table: what each accepted command does, one handler per command.

Whether a command may run in the machine's state is decided first by the contract's rule
table (plc_emulator/states.py); a handler only does the work, or refuses for a reason only
it can see (nothing staged, no supply, the e-stop still pressed). The answer is a
CommandAnswer: the result code on the bus and the reason for the log.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

from core.contract.vocabulary import Command, CommandResult, State
from plc_emulator.axis import AxisRefused
from plc_emulator.blend import discard_release_half_mm
from plc_emulator.gantry import AXIS_NAMES, Z_TOLERANCE_MM
from plc_emulator.layout import LayoutError
from plc_emulator.sequencer import Sequencer, SequencerOptions
from plc_emulator.staged_job import JobRefused, staged_spec, startable
from plc_emulator.states import check_command

if TYPE_CHECKING:
    from plc_emulator.runtime import PlcRuntime


@dataclass(frozen=True)
class CommandAnswer:
    result: CommandResult
    message: str = ""  # why it was refused ("" when accepted)


ACCEPTED = CommandAnswer(CommandResult.ACCEPTED)
Handler = Callable[["PlcRuntime", Mapping], CommandAnswer]


def execute(rt: PlcRuntime, command: Command, args: Mapping) -> CommandAnswer:
    result, message = check_command(command, rt.state, homed=rt.gantry.homed)
    if result != CommandResult.ACCEPTED:
        return CommandAnswer(result, message)
    return COMMANDS[command](rt, args)


def _none(rt: PlcRuntime, args: Mapping) -> CommandAnswer:
    return ACCEPTED


def _home(rt: PlcRuntime, args: Mapping) -> CommandAnswer:
    rt.cycle.start_homing(rt.clock.now_s)
    return ACCEPTED


def _auto_on(rt: PlcRuntime, args: Mapping) -> CommandAnswer:
    rt.cycle.auto_off = False
    rt.cycle.parked = False
    rt.state = State.AUTO_WAIT_TRAY
    return ACCEPTED


def _auto_off(rt: PlcRuntime, args: Mapping) -> CommandAnswer:
    if rt.state in (State.AUTO_WAIT_TRAY, State.AUTO_WAIT_JOB):
        rt.cycle.go_idle()
    else:
        rt.cycle.auto_off = True
    return ACCEPTED


def _start_job(rt: PlcRuntime, args: Mapping) -> CommandAnswer:
    staged = rt.staged
    try:
        spec = startable(staged, rt.config)
    except JobRefused as exc:
        return CommandAnswer(exc.result, str(exc))
    try:
        layout = rt.layouts.for_tray(spec)
    except LayoutError as exc:
        return CommandAnswer(CommandResult.REFUSED_TRAY_DOES_NOT_FIT, f"START_JOB refused: {exc}")
    if staged.cull_mask and not rt.input_image().supply_present:
        return CommandAnswer(CommandResult.REFUSED_NO_SUPPLY, "START_JOB refused: no supply tray on the supply table")
    p = rt.params
    pick = rt.config.pick
    options = SequencerOptions(
        travel_speeds_mm_s=rt.layouts.travel_speeds(),
        working_speeds_mm_s=(p["x_speed_mm_s"], p["y_speed_mm_s"], p["z_speed_mm_s"]),
        cull_carry=pick.cull_carry,
        cull_retries=pick.cull_retries,
        replant_retries=pick.replant_retries,
        motion=rt.config.plc.motion,
        supply_order=rt.config.cull.supply_order,
        safe_height_mm=p["safe_height_mm"],
        plug_clearance_mm=pick.plug_clearance_mm,
        picking_depth_mm=p["picking_depth_mm"],
        discard_half_mm=discard_release_half_mm(rt.config.discard),
    )
    rt.sequencer = Sequencer(staged.job_id, layout, list(staged.cull_mask), rt.gantry, rt.supply, options,
                             replant_only=staged.replant_mask, order=staged.cull_order or None)
    rt.sequencer.started_s = rt.clock.now_s
    rt.state = State.AUTO_WORKING
    return ACCEPTED


def _pause(rt: PlcRuntime, args: Mapping) -> CommandAnswer:
    rt.resume_state = rt.state
    if rt.sequencer is not None:
        rt.sequencer.pause_requested = True
    rt.state = State.PAUSED
    return ACCEPTED


def _resume(rt: PlcRuntime, args: Mapping) -> CommandAnswer:
    if rt.sequencer is not None:
        rt.sequencer.pause_requested = False
        rt.state = State.AUTO_WORKING
    else:
        rt.state = rt.resume_state if rt.resume_state.is_auto else State.AUTO_WAIT_TRAY
    return ACCEPTED


def _stop(rt: PlcRuntime, args: Mapping) -> CommandAnswer:
    if rt.sequencer is None:
        return ACCEPTED
    rt.sequencer.stop_requested = True
    rt.sequencer.pause_requested = False
    rt.state = State.AUTO_WORKING
    return ACCEPTED


def _reset(rt: PlcRuntime, args: Mapping) -> CommandAnswer:
    safety = rt.safety
    if rt.state == State.ESTOP:
        if rt.input_image().estop_pressed or safety.estop_coil:
            return CommandAnswer(CommandResult.REFUSED_ESTOP, "RESET_ALARM refused: release the e-stop (button and coil) first")
        safety.estop_command = False
        _reset_devices(rt)
        safety.clear()
        rt.state = State.BOOT
        return ACCEPTED
    if safety.supply_alarm:
        return CommandAnswer(CommandResult.REFUSED_ALARM, f"RESET_ALARM refused: {safety.alarm.name}: {safety.alarm.clear}")
    _reset_devices(rt)
    safety.clear()
    safety.heard_host()
    if not rt.gantry.homed:
        rt.end_job_abandoned()
        rt.state = State.BOOT
    elif rt.sequencer is not None:
        _lift_to_travel(rt)
        rt.sequencer.resume(rt.gantry.jaw.closed, rt.input_image().jaw_gripping)
        rt.sequencer.pause_requested = False
        rt.state = State.AUTO_WORKING
    else:
        rt.state = State.IDLE
    return ACCEPTED


def _lift_to_travel(rt: PlcRuntime) -> None:
    """The reset halted the axes, a lift to the travel plane (the watchdog's, an alarm's) included: the job resumes
    only once Z is up again (the sequencer waits for the gantry), never with an XY move over a low jaw."""
    travel = rt.travel_z()
    if rt.gantry.z.mm > travel + Z_TOLERANCE_MM:
        holding = rt.gantry.jaw.closed and rt.input_image().jaw_gripping
        speed = rt.params["z_speed_mm_s"] if holding else rt.layouts.travel_speeds()[2]
        rt.gantry.controlled_stop(rt.clock.now_s, lift_to_mm=travel, lift_speed_mm_s=speed)


def _reset_devices(rt: PlcRuntime) -> None:
    for axis in rt.gantry.axes.values():
        axis.reset()
    rt.gantry.jaw.reset()
    rt.conveyor_link.reset_alarm()
    rt.cycle.parked = False


def _jog(rt: PlcRuntime, args: Mapping) -> CommandAnswer:
    axis = AXIS_NAMES[int(rt.params["jog_axis"])]
    distance = rt.params["jog_distance_mm"]
    speed = rt.params[f"{axis}_speed_mm_s"]
    try:
        rt.gantry.jog(axis, distance, speed, rt.travel_z(), rt.clock.now_s)
    except AxisRefused as exc:
        return CommandAnswer(CommandResult.REFUSED_BAD_ARGUMENT, f"JOG refused: {exc}")
    return ACCEPTED


def _supply_replaced(rt: PlcRuntime, args: Mapping) -> CommandAnswer:
    seq = rt.sequencer
    spec = seq.spec if seq is not None else staged_spec(rt.staged, rt.config) or rt.config.tray.tray_spec()
    rt.supply.replace(spec)
    if rt.state == State.ALARM and rt.safety.supply_alarm and seq is not None:
        seq.supply_replaced()
        rt.safety.clear()
        rt.state = State.PAUSED if seq.pause_requested else State.AUTO_WORKING
    return ACCEPTED


def _manual_on(rt: PlcRuntime, args: Mapping) -> CommandAnswer:
    rt.state = State.MANUAL
    return ACCEPTED


def _manual_off(rt: PlcRuntime, args: Mapping) -> CommandAnswer:
    rt.state = State.IDLE
    return ACCEPTED


def _jaw(close: bool) -> Handler:
    def handler(rt: PlcRuntime, args: Mapping) -> CommandAnswer:
        rt.gantry.jaw.command(close, rt.clock.now_s)
        return ACCEPTED

    return handler


def _estop(rt: PlcRuntime, args: Mapping) -> CommandAnswer:
    rt.safety.estop_command = True
    if rt.state != State.ESTOP:
        rt.safety.enter_estop()
    return ACCEPTED


COMMANDS: dict[Command, Handler] = {
    Command.NONE: _none,
    Command.HOME: _home,
    Command.AUTO_ON: _auto_on,
    Command.AUTO_OFF: _auto_off,
    Command.START_JOB: _start_job,
    Command.PAUSE: _pause,
    Command.RESUME: _resume,
    Command.STOP: _stop,
    Command.RESET_ALARM: _reset,
    Command.JOG: _jog,
    Command.SUPPLY_REPLACED: _supply_replaced,
    Command.MANUAL_ON: _manual_on,
    Command.MANUAL_OFF: _manual_off,
    Command.JAW_OPEN: _jaw(False),
    Command.JAW_CLOSE: _jaw(True),
    Command.ESTOP: _estop,
}
if set(COMMANDS) != set(Command):
    raise RuntimeError(f"commands without a handler: {sorted(c.name for c in set(Command) - set(COMMANDS))}")
