"""The PLC's answer to a command in its state: the refusal code from the shared rule table, and a reason.

The table itself (which command runs in which state, homed or not, during an alarm or the
e-stop) is part of the bus contract, core/contract/commands.py, so the dashboard greys its
buttons by the very rules this program applies; here each refusal gets its words for the log
and the bus adapters.
"""

from __future__ import annotations

from core.contract.commands import COMMAND_RULES, first_refusal
from core.contract.vocabulary import Command, CommandResult, State

_REASONS = {
    CommandResult.REFUSED_ESTOP: "{name} refused: e-stop active (release it, RESET_ALARM, HOME)",
    CommandResult.REFUSED_ALARM: "{name} refused: an alarm is active (clear it first)",
    CommandResult.REFUSED_NOT_HOMED: "{name} refused: the axes are not homed (send HOME)",
    CommandResult.REFUSED_NO_TRAY: "{name} refused in {state}: no tray stands at the work station",
    CommandResult.REFUSED_BUSY: "{name} refused: busy ({state})",
    CommandResult.REFUSED_STATE: "{name} is not allowed in {state} (only in {allowed})",
}


def check_command(command: Command, state: State, *, homed: bool) -> tuple[CommandResult, str]:
    """ACCEPTED (and "") when the command may run now, else the refusal code and its reason."""
    result = first_refusal(command, state, homed=homed)
    if result == CommandResult.ACCEPTED:
        return result, ""
    if result == CommandResult.REFUSED_UNKNOWN_COMMAND:
        return result, f"unknown command {int(command)}"
    allowed = ", ".join(s.name for s in sorted(COMMAND_RULES[command].states))
    return result, _REASONS[result].format(name=command.name, state=state.name, allowed=allowed)
