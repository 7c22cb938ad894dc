"""Which command is allowed in which state, as a table; a refusal carries a code and a reason.

Read a row as: COMMAND runs in these states (needs homed axes: yes/no; may run while an alarm
or the e-stop is active: yes/no). Anything else is refused, with the most useful reason
first: the e-stop, then an active alarm, then missing homing, then a running job (busy),
then "no tray", then the plain "not in this state".
"""

from __future__ import annotations

from dataclasses import dataclass

from core.contract.vocabulary import Command, CommandResult, State

AUTO_STATES = frozenset(s for s in State if s.is_auto)
ALL_STATES = frozenset(State)
BUSY_STATES = frozenset({State.HOMING, State.AUTO_WORKING, State.PAUSED})


@dataclass(frozen=True)
class CommandRule:
    states: frozenset[State]
    needs_homed: bool = False
    in_alarm: bool = False  # allowed while an alarm is active
    in_estop: bool = False  # allowed during e-stop
    refusal_by_state: tuple[tuple[State, CommandResult], ...] = ()


RULES: dict[Command, CommandRule] = {
    Command.NONE: CommandRule(ALL_STATES, in_alarm=True, in_estop=True),
    Command.HOME: CommandRule(frozenset({State.BOOT, State.IDLE})),
    Command.AUTO_ON: CommandRule(frozenset({State.IDLE}), needs_homed=True),
    Command.AUTO_OFF: CommandRule(AUTO_STATES | {State.PAUSED}),
    Command.START_JOB: CommandRule(frozenset({State.AUTO_WAIT_JOB}), needs_homed=True,
                                   refusal_by_state=((State.AUTO_WAIT_TRAY, CommandResult.REFUSED_NO_TRAY),
                                                     (State.AUTO_RELEASE, CommandResult.REFUSED_NO_TRAY))),
    Command.PAUSE: CommandRule(AUTO_STATES),
    Command.RESUME: CommandRule(frozenset({State.PAUSED})),
    Command.STOP: CommandRule(frozenset({State.AUTO_WORKING, State.PAUSED})),
    Command.RESET_ALARM: CommandRule(frozenset({State.ALARM, State.ESTOP}), in_alarm=True, in_estop=True),
    Command.JOG: CommandRule(frozenset({State.MANUAL}), needs_homed=True),
    Command.SUPPLY_REPLACED: CommandRule(ALL_STATES - {State.ESTOP}, in_alarm=True),
    Command.MANUAL_ON: CommandRule(frozenset({State.IDLE}), needs_homed=True),
    Command.MANUAL_OFF: CommandRule(frozenset({State.MANUAL})),
    Command.JAW_OPEN: CommandRule(frozenset({State.MANUAL})),
    Command.JAW_CLOSE: CommandRule(frozenset({State.MANUAL})),
    Command.ESTOP: CommandRule(ALL_STATES, in_alarm=True, in_estop=True),
}


def check_command(command: Command, state: State, *, homed: bool) -> tuple[CommandResult, str]:
    """ACCEPTED (and "") when the command may run now, else the refusal code and its reason."""
    rule = RULES.get(command)
    if rule is None:
        return CommandResult.REFUSED_UNKNOWN_COMMAND, f"unknown command {int(command)}"
    name = command.name
    if state == State.ESTOP and not rule.in_estop:
        return CommandResult.REFUSED_ESTOP, f"{name} refused: e-stop active (release it, RESET_ALARM, HOME)"
    if state == State.ALARM and not rule.in_alarm:
        return CommandResult.REFUSED_ALARM, f"{name} refused: an alarm is active (clear it first)"
    if rule.needs_homed and not homed:
        return CommandResult.REFUSED_NOT_HOMED, f"{name} refused: the axes are not homed (send HOME)"
    if state in rule.states:
        return CommandResult.ACCEPTED, ""
    for refused_state, result in rule.refusal_by_state:
        if state == refused_state:
            return result, f"{name} refused in {state.name}: no tray stands at the work station"
    if state in BUSY_STATES:
        return CommandResult.REFUSED_BUSY, f"{name} refused: busy ({state.name})"
    allowed = ", ".join(s.name for s in sorted(rule.states))
    return CommandResult.REFUSED_STATE, f"{name} is not allowed in {state.name} (only in {allowed})"
