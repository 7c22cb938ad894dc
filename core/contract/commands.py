"""Which command the PLC takes in which state: the rule table, shared by the PLC and the dashboard.

The PLC program refuses a command by this table (plc_emulator/states.py adds its messages) and
the dashboard greys a button by the same table and says why (web/controls.py adds the words),
so the two cannot drift: a button is enabled exactly when the PLC would take its command.

Read a row as: COMMAND runs in these states (needs homed axes: yes/no; may run while an alarm
or the e-stop is active: yes/no). Anything else is refused with the most useful reason first:
the e-stop, then an active alarm, then missing homing, then a state-specific refusal (no tray),
then a running job (busy), then the plain "not in this state". `first_refusal` is that order,
written once; it reads the table and nothing else.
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
    refusal_by_state: tuple[tuple[State, CommandResult], ...] = ()  # a more telling refusal than "busy" there


COMMAND_RULES: dict[Command, CommandRule] = {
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

# the same table read the other way: in each state, the commands it may take (homed axes given)
ALLOWED_BY_STATE: dict[State, frozenset[Command]] = {
    state: frozenset(c for c, rule in COMMAND_RULES.items() if state in rule.states) for state in State
}


def first_refusal(command: Command, state: State, *, homed: bool) -> CommandResult:
    """ACCEPTED when the table lets `command` run in `state`, else the refusal that tells the most."""
    rule = COMMAND_RULES.get(command)
    if rule is None:
        return CommandResult.REFUSED_UNKNOWN_COMMAND
    if state == State.ESTOP and not rule.in_estop:
        return CommandResult.REFUSED_ESTOP
    if state == State.ALARM and not rule.in_alarm:
        return CommandResult.REFUSED_ALARM
    if rule.needs_homed and not homed:
        return CommandResult.REFUSED_NOT_HOMED
    if state in rule.states:
        return CommandResult.ACCEPTED
    for refused_state, result in rule.refusal_by_state:
        if state == refused_state:
            return result
    if state in BUSY_STATES:
        return CommandResult.REFUSED_BUSY
    return CommandResult.REFUSED_STATE
