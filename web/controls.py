"""Which control buttons make sense now, and in plain words why one is greyed out.

The PLC decides whether a command runs (its answer is shown when the button is pressed); a
button is greyed exactly when the PLC would refuse its command in the machine's state, by the
PLC's own rule table (core/contract/commands.py), and says what to do instead. What is the
dashboard's own: the buttons' labels, the words, and the host's part (the start-up link, a job
the host holds back).
"""

from __future__ import annotations

from dataclasses import dataclass

from core.contract.commands import AUTO_STATES, COMMAND_RULES, first_refusal
from core.contract.vocabulary import Command, CommandResult, State

# the machine's state as an operator would say it (the top bar), and the short form of "only when ..."
STATE_WORDS = {
    "BOOT": "not homed yet",
    "HOMING": "homing",
    "IDLE": "stopped (homed)",
    "MANUAL": "in manual mode",
    "AUTO_WAIT_TRAY": "running: waiting for a tray",
    "AUTO_WAIT_JOB": "running: tray at the work station",
    "AUTO_WORKING": "running: replacing cells",
    "AUTO_RELEASE": "running: releasing the tray",
    "PAUSED": "paused",
    "ALARM": "stopped by an alarm",
    "ESTOP": "emergency-stopped",
}
SHORT_WORDS = {
    State.BOOT: "stopped", State.HOMING: "homing", State.IDLE: "stopped", State.MANUAL: "in manual mode",
    State.AUTO_WAIT_TRAY: "waiting for a tray", State.AUTO_WAIT_JOB: "a tray waits for its job",
    State.AUTO_WORKING: "replacing cells", State.AUTO_RELEASE: "releasing a tray", State.PAUSED: "paused",
    State.ALARM: "in alarm", State.ESTOP: "e-stopped",
}
STATE_HELP = {
    "BOOT": "Press Home so the machine finds its axes.",
    "HOMING": "The axes are finding their home switches.",
    "IDLE": "Press Start to run trays, or Manual mode to move the head by hand.",
    "MANUAL": "Jog the head or work the jaw; press Leave manual mode when done.",
    "AUTO_WAIT_TRAY": "The belt runs; the next tray is on its way.",
    "AUTO_WAIT_JOB": "A tray stands at the work station; its job starts by itself.",
    "AUTO_WORKING": "The head culls the bad cells and replants them from the supply tray.",
    "AUTO_RELEASE": "The finished tray leaves the work station.",
    "PAUSED": "Press Resume to continue, or Stop job to abandon this tray.",
    "ALARM": "Read the alarm, fix its cause, then press Reset alarm.",
    "ESTOP": "Release the e-stop, press Reset alarm, then Home.",
}
REFUSAL_WORDS = {
    CommandResult.REFUSED_ESTOP: "e-stop is active",
    CommandResult.REFUSED_ALARM: "an alarm is active",
    CommandResult.REFUSED_NOT_HOMED: "not homed: press Home first",
    CommandResult.REFUSED_NO_TRAY: "no tray at the work station",
}
RUNNING = AUTO_STATES | {State.PAUSED}
NO_PLC = "no connection to the machine's controller (PLC)"


@dataclass(frozen=True)
class Control:
    command: str  # the host's command name (Command's name in lower case)
    label: str
    not_now: str = ""  # instead of "only when ...", where a plainer reason exists


CONTROLS: tuple[Control, ...] = (
    Control("home", "Home"),
    Control("auto_on", "Start"),
    Control("pause", "Pause"),
    Control("resume", "Resume"),
    Control("stop", "Stop job"),
    Control("auto_off", "Stop after this tray"),
    Control("start_job", "Send job again"),
    Control("let_pass", "Let the tray pass"),  # the host's: a tray whose job was cut goes with its cells undone
    Control("reset_alarm", "Reset alarm", not_now="no alarm to reset"),
    Control("supply_replaced", "Supply tray replaced"),
    Control("manual_on", "Manual mode"),
    Control("manual_off", "Leave manual mode"),
    Control("jog", "Jog"),
    Control("jaw_open", "Open jaw"),
    Control("jaw_close", "Close jaw"),
)
ESTOP_LABEL = "E-STOP"
LABELS = {"estop": ESTOP_LABEL} | {control.command: control.label for control in CONTROLS}


def controls(snapshot: dict) -> dict[str, dict]:
    """{command: {label, enabled, why}} for the snapshot's machine; the e-stop is always enabled."""
    machine = snapshot.get("machine") or {}
    plc_ok = bool(((snapshot.get("links") or {}).get("plc") or {}).get("ok"))
    state = State[machine["state"]] if plc_ok and machine.get("state") in State.__members__ else None
    # the host derives `homed` from the state and the alarm (the bus has no homed flag); a bare state: from it alone
    homed = machine.get("homed", state not in (State.BOOT, State.HOMING, State.ESTOP))
    tray = snapshot.get("tray") or {}
    out = {"estop": {"label": ESTOP_LABEL, "enabled": True, "why": ""}}
    for control in CONTROLS:
        if control.command in HOST_ONLY:
            why = NO_PLC if state is None else HOST_ONLY[control.command](tray)
        else:
            why = NO_PLC if state is None else _why_not(control, state, bool(homed), tray)
        out[control.command] = {"label": control.label, "enabled": not why, "why": why}
    return out


# the host's own commands (no PLC command behind them): why each is not available now, from the tray in hand
HOST_ONLY = {
    "let_pass": lambda tray: "" if tray.get("phase") == "interrupted" else "no tray has its job cut off",
}


def _why_not(control: Control, state: State, homed: bool, tray: dict) -> str:
    """Short, so it fits under a button; the state line above the buttons says what to do in full."""
    command = Command[control.command.upper()]
    result = first_refusal(command, state, homed=homed)
    if result == CommandResult.ACCEPTED:
        if command == Command.START_JOB and tray.get("phase") not in ("starting", "interrupted"):
            return "no job is waiting: the host sends each tray's job by itself"
        return ""
    if result == CommandResult.REFUSED_NOT_HOMED and state == State.HOMING:
        return "wait: the machine is homing"
    if result in REFUSAL_WORDS:
        return REFUSAL_WORDS[result]
    states = COMMAND_RULES[command].states
    if State.IDLE in states and state in RUNNING:  # a command for a stopped machine: say how to get there
        if command == Command.AUTO_ON and state in AUTO_STATES:
            return "already running"
        return "only when stopped (press Stop after this tray)"
    if State.IDLE in states and state == State.MANUAL:
        return "leave manual mode first"
    return control.not_now or f"only when {_only_when(states)}"


def _only_when(states: frozenset[State]) -> str:
    """The states in the machine's own order, every running state as one word."""
    running = AUTO_STATES <= states
    words = list(dict.fromkeys("running" if running and s in AUTO_STATES else SHORT_WORDS[s] for s in sorted(states)))
    if len(words) <= 2:
        return " or ".join(words)
    return ", ".join(words[:-1]) + " or " + words[-1]


def state_text(state: str | None) -> dict:
    """The state in words and what the operator can do about it."""
    if state is None:
        return {"words": "unknown (no connection)", "help": "The host cannot reach the PLC; it keeps trying by itself."}
    return {"words": STATE_WORDS.get(state, state), "help": STATE_HELP.get(state, "")}
