"""Which control buttons make sense now, and in plain words why one is greyed out.

The PLC decides whether a command runs (its answer is shown when the button is pressed);
this table only spares the operator buttons that cannot work in the machine's state, and
tells them what to do instead. Rows are data: the command, its label, the PLC states it is
meant for, and whether it needs homed axes.
"""

from __future__ import annotations

from dataclasses import dataclass

AUTO = frozenset({"AUTO_WAIT_TRAY", "AUTO_WAIT_JOB", "AUTO_WORKING", "AUTO_RELEASE"})
EVERY = AUTO | {"BOOT", "HOMING", "IDLE", "MANUAL", "PAUSED", "ALARM", "ESTOP"}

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
    "BOOT": "not homed", "HOMING": "homing", "IDLE": "stopped", "MANUAL": "in manual mode", "AUTO_WAIT_TRAY": "waiting for a tray",
    "AUTO_WAIT_JOB": "a tray waits for its job", "AUTO_WORKING": "replacing cells", "AUTO_RELEASE": "releasing a tray",
    "PAUSED": "paused", "ALARM": "in alarm", "ESTOP": "e-stopped",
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


@dataclass(frozen=True)
class Control:
    command: str
    label: str
    states: frozenset[str]
    needs_homed: bool = False
    in_alarm: bool = False  # meant for the alarm / e-stop states themselves


CONTROLS: tuple[Control, ...] = (
    Control("home", "Home", frozenset({"BOOT", "IDLE"})),
    Control("auto_on", "Start", frozenset({"IDLE"}), needs_homed=True),
    Control("pause", "Pause", AUTO),
    Control("resume", "Resume", frozenset({"PAUSED"})),
    Control("stop", "Stop job", frozenset({"AUTO_WORKING", "PAUSED"})),
    Control("auto_off", "Stop after this tray", AUTO | {"PAUSED"}),
    Control("start_job", "Send job again", frozenset({"AUTO_WAIT_JOB"}), needs_homed=True),
    Control("reset_alarm", "Reset alarm", frozenset({"ALARM", "ESTOP"}), in_alarm=True),
    Control("supply_replaced", "Supply tray replaced", EVERY - {"ESTOP"}, in_alarm=True),
    Control("manual_on", "Manual mode", frozenset({"IDLE"}), needs_homed=True),
    Control("manual_off", "Leave manual mode", frozenset({"MANUAL"})),
    Control("jog", "Jog", frozenset({"MANUAL"}), needs_homed=True),
    Control("jaw_open", "Open jaw", frozenset({"MANUAL"})),
    Control("jaw_close", "Close jaw", frozenset({"MANUAL"})),
)


def controls(snapshot: dict) -> dict[str, dict]:
    """{command: {label, enabled, why}} for the snapshot's machine; the e-stop is always enabled."""
    machine = snapshot.get("machine")
    plc_ok = bool(((snapshot.get("links") or {}).get("plc") or {}).get("ok"))
    state = machine.get("state") if machine else None
    tray = snapshot.get("tray") or {}
    out = {"estop": {"label": "E-STOP", "enabled": True, "why": ""}}
    for control in CONTROLS:
        why = _why_not(control, state, plc_ok, tray)
        out[control.command] = {"label": control.label, "enabled": not why, "why": why}
    return out


def _why_not(control: Control, state: str | None, plc_ok: bool, tray: dict) -> str:
    """Short, so it fits under a button; the state line above the buttons says what to do in full."""
    if not plc_ok or state is None:
        return "no connection to the machine's controller (PLC)"
    if state in control.states:
        if control.command == "start_job" and tray.get("phase") != "starting":
            return "no job is waiting: the host sends each tray's job by itself"
        return ""
    if state == "ESTOP":
        return "e-stop is active"
    if state == "ALARM":
        return "an alarm is active"
    if control.needs_homed and state in ("BOOT", "HOMING"):
        return "not homed: press Home first"
    states = control.states - AUTO if AUTO <= control.states else control.states
    allowed = sorted({SHORT_WORDS[s] for s in states} | ({"running"} if AUTO <= control.states else set()))
    return f"only when {_or(allowed)}"


def _or(words: list[str]) -> str:
    if len(words) <= 2:
        return " or ".join(words)
    return ", ".join(words[:-1]) + " or " + words[-1]


def state_text(state: str | None) -> dict:
    """The state in words and what the operator can do about it."""
    if state is None:
        return {"words": "unknown (no connection)", "help": "The host cannot reach the PLC; it keeps trying by itself."}
    return {"words": STATE_WORDS.get(state, state), "help": STATE_HELP.get(state, "")}
