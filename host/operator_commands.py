"""The operator's commands, by their dashboard names: the PLC's own, the e-stop, and the host's 'start job'.

Each is recorded with the user who gave it and answered with a CommandReply: whether the
machine took it, the result's name, and a sentence for the operator. A command that cannot
be sent (link down, bad jog arguments) is answered NOT_SENT with the reason, never raised.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

from core.contract.vocabulary import Command, CommandResult, State
from core.errors import UserError
from host.work import name_of

if TYPE_CHECKING:
    from host.line import Line
    from host.plc_link import PlcLink
    from host.records import Records

# dashboard command name -> PLC command (start_job, estop and jog are handled by the host itself)
PLC_COMMANDS = {
    "auto_on": Command.AUTO_ON,
    "auto_off": Command.AUTO_OFF,
    "pause": Command.PAUSE,
    "resume": Command.RESUME,
    "stop": Command.STOP,
    "reset_alarm": Command.RESET_ALARM,
    "home": Command.HOME,
    "jog": Command.JOG,
    "manual_on": Command.MANUAL_ON,
    "manual_off": Command.MANUAL_OFF,
    "jaw_open": Command.JAW_OPEN,
    "jaw_close": Command.JAW_CLOSE,
    "supply_replaced": Command.SUPPLY_REPLACED,
}
COMMAND_NAMES = ("start_job", "let_pass", "estop", *PLC_COMMANDS)


@dataclass(frozen=True)
class CommandReply:
    ok: bool
    result: str  # ACCEPTED, a CommandResult name, UNKNOWN_COMMAND, NOT_SENT, NOTHING_TO_START
    message: str

    def to_dict(self) -> dict:
        return asdict(self)


class OperatorCommands:
    def __init__(self, plc: PlcLink, line: Line, records: Records) -> None:
        self.plc = plc
        self.line = line
        self.records = records

    def run(self, name: str, args: Mapping | None = None, *, user: str) -> CommandReply:
        args = dict(args or {})
        if name not in COMMAND_NAMES:
            return self._reply(name, args, user, False, "UNKNOWN_COMMAND",
                               f"unknown command {name!r}; commands: {', '.join(COMMAND_NAMES)}")
        try:
            if name == "estop":
                self.plc.estop()
                return self._reply(name, args, user, True, "ACCEPTED", "e-stop coil set")
            if name == "start_job":
                return self._reply(name, args, user, *self.line.start_now())
            if name == "let_pass":
                return self._reply(name, args, user, *self.line.let_pass())
            if name == "jog":
                args = _jog_args(args)
            view = self.plc.view
            if name == "reset_alarm" and view is not None and (view.estop_coil or view.status.state == State.ESTOP):
                # the coil is read less often than the state: one set a moment ago may not show in the view yet
                self.plc.release_estop_coil()
            result = self.plc.command(PLC_COMMANDS[name], args=args)
        except UserError as exc:
            return self._reply(name, args, user, False, "NOT_SENT", str(exc))
        ok = result == CommandResult.ACCEPTED
        return self._reply(name, args, user, ok, name_of(result), _result_text(result))

    def _reply(self, name: str, args: Mapping, user: str, ok: bool, result: str, message: str) -> CommandReply:
        self.records.record_command(name, args, user=user, ok=ok, result=result)
        return CommandReply(ok, result, message)


def _jog_args(args: dict) -> dict:
    axis = str(args.get("axis", "")).lower()
    if axis not in ("x", "y", "z"):
        raise UserError(f"jog: axis must be x, y or z, got {args.get('axis')!r}")
    distance = args.get("distance_mm")
    if isinstance(distance, bool) or not isinstance(distance, (int, float)) or not math.isfinite(distance):
        raise UserError(f"jog: distance_mm must be a number of millimetres, got {distance!r}")
    return {"axis": axis, "distance_mm": float(distance)}


_RESULT_TEXT = {
    CommandResult.ACCEPTED: "accepted",
    CommandResult.REFUSED_STATE: "not allowed in the machine's current state",
    CommandResult.REFUSED_NOT_HOMED: "home the machine first",
    CommandResult.REFUSED_BUSY: "a job is running",
    CommandResult.REFUSED_INVALID_JOB: "the job does not describe a job this machine can do",
    CommandResult.REFUSED_NO_SUPPLY: "no supply tray: put one in place and send 'supply tray replaced'",
    CommandResult.REFUSED_ALARM: "an alarm is active: reset it first",
    CommandResult.REFUSED_ESTOP: "e-stop is active: release it, reset the alarm, home",
    CommandResult.REFUSED_UNKNOWN_COMMAND: "the PLC does not know this command",
    CommandResult.REFUSED_BAD_ARGUMENT: "bad argument (e.g. a jog outside the stroke)",
    CommandResult.REFUSED_TRAY_DOES_NOT_FIT: "the tray does not fit the work station's strokes",
    CommandResult.REFUSED_NO_TRAY: "no tray at the work station",
}


def _result_text(result) -> str:
    return _RESULT_TEXT.get(result, f"result {result}")
