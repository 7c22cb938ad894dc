"""The words the PLC and the host share: machine states, commands, command results, alarms.

These codes travel on the bus (Modbus registers, CANopen objects) and appear in integrators'
PLC programs and scripts, so a code, once published, never changes meaning: add new ones,
never renumber. The point map (core/contract/points.py) and `cullreplant protocol --json`
publish them; the emulator, the host and the docs read them from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class State(IntEnum):
    """The PLC's main state (input register `state`)."""

    BOOT = 0  # powered up, axes not homed
    HOMING = 1
    IDLE = 2  # homed, waiting for auto or manual
    MANUAL = 3  # jog and jaw by command
    AUTO_WAIT_TRAY = 10  # belt runs, no tray at the work station yet
    AUTO_WAIT_JOB = 11  # tray stopped at the work station, waiting for the host's job
    AUTO_WORKING = 12  # cull-discard-replant sequence running
    AUTO_RELEASE = 13  # job done: belt runs until the tray has left the work station
    PAUSED = 20
    ALARM = 30
    ESTOP = 40

    @property
    def is_auto(self) -> bool:
        return 10 <= self.value < 20


class Command(IntEnum):
    """Held in `command`; executed when `command_seq` changes."""

    NONE = 0
    HOME = 1
    AUTO_ON = 2  # the conveyor runs and trays flow
    AUTO_OFF = 3  # finish the tray in hand, then stop the belt and go IDLE
    START_JOB = 4  # run the job held in job_id / tray_rows / tray_cols / cull_mask
    PAUSE = 5
    RESUME = 6
    STOP = 7  # finish the current cell safely, then abandon the job
    RESET_ALARM = 8
    JOG = 9  # jog_axis, jog_distance_mm (MANUAL only)
    SUPPLY_REPLACED = 10  # a fresh supply tray is in place
    MANUAL_ON = 11
    MANUAL_OFF = 12
    JAW_OPEN = 13  # MANUAL only
    JAW_CLOSE = 14  # MANUAL only
    ESTOP = 15  # software e-stop (the `estop` coil does the same)


class CommandResult(IntEnum):
    """Echoed in `command_result` together with `command_ack_seq`."""

    NONE = 0  # no command handled yet
    ACCEPTED = 1
    REFUSED_STATE = 2  # not allowed in the current state
    REFUSED_NOT_HOMED = 3
    REFUSED_BUSY = 4  # a job is running
    REFUSED_INVALID_JOB = 5  # tray spec or cull mask does not describe a job this machine can do
    REFUSED_NO_SUPPLY = 6
    REFUSED_ALARM = 7  # an alarm is active: reset it first
    REFUSED_ESTOP = 8
    REFUSED_UNKNOWN_COMMAND = 9
    REFUSED_BAD_ARGUMENT = 10  # e.g. a jog outside the stroke
    REFUSED_TRAY_DOES_NOT_FIT = 11  # the tray's cells fall outside the strokes at the work station
    REFUSED_NO_TRAY = 12  # no tray at the work station


class CellResult(IntEnum):
    """What the PLC knows about one cell of the job in hand (or the last job), from its own sensors.

    The jaw's closed-loop gripping input is all it has: a plug that slipped out during the lift
    is a cull failure, a seedling lost on the way from the supply a replant failure. A seedling
    that falls over after planting looks like a success here; the host's re-imaging finds it."""

    NOT_IN_JOB = 0  # not in the cull mask
    PENDING = 1  # in the mask, not worked yet
    OK = 2  # culled, dropped in the discard box, replanted
    CULL_FAILED = 3  # the plug stayed in the cell (not replanted)
    REPLANT_FAILED = 4  # culled, but the replant was lost on the way: the cell is empty
    ABANDONED = 5  # the job was stopped or aborted before this cell was worked


AXES = ("x", "y", "z")


@dataclass(frozen=True)
class AlarmInfo:
    """One row of the alarm table (after grbl's): what happened, where, and how to recover."""

    code: int
    name: str
    text: str
    device: str  # "x", "y", "z", "jaw", "conveyor", "sensor1", "sensor2", "host", "estop", "supply", "plc"
    position_trusted: bool  # False: the machine must re-home before it moves again
    clear: str  # what the operator does to clear it


def _axis_alarms() -> list[AlarmInfo]:
    """Per-axis alarms come from one template: the same fault on each axis, never pasted."""
    template = [
        (10, "SOFT_LIMIT", "move refused: target outside the {A} stroke", True, "reset alarm; send a move inside the stroke"),
        (20, "HARD_LIMIT", "{A} limit switch hit", False, "reset alarm, then home"),
        (30, "MOVE_TIMEOUT", "{A} move did not finish in time (stall or obstruction)", False, "clear the obstruction, reset alarm, home"),
        (40, "MISSED_STEPS", "{A} closed-loop driver reports position error (missed steps)", False, "reset alarm, then home"),
        (50, "HOMING_FAILED", "{A} home switch not found within 1.5 x stroke", False, "check the home switch and wiring, reset alarm, home"),
    ]
    alarms = []
    for base, name, text, trusted, clear in template:
        for offset, axis in enumerate(AXES):
            alarms.append(AlarmInfo(base + offset, f"{axis.upper()}_{name}", text.format(A=axis.upper()), axis, trusted, clear))
    return alarms


ALARMS: tuple[AlarmInfo, ...] = tuple(
    sorted(
        [
            AlarmInfo(0, "NONE", "no alarm", "plc", True, ""),
            AlarmInfo(1, "ESTOP", "emergency stop", "estop", False, "release the e-stop, reset alarm, home"),
            AlarmInfo(2, "HOST_WATCHDOG", "host heartbeat lost: head lifted to safe height and stopped", "host", True,
                      "restore the host link, reset alarm"),
            AlarmInfo(60, "JAW_FAULT", "jaw did not reach open/closed in time", "jaw", True, "check the jaw, reset alarm"),
            AlarmInfo(70, "SUPPLY_EXHAUSTED", "supply tray empty: the job waits", "supply", True,
                      "put a fresh supply tray in place and send 'supply tray replaced'"),
            AlarmInfo(71, "SUPPLY_WRONG_SIZE", "the supply tray holds another tray size than the job: the job waits", "supply",
                      True, "put a supply tray of the job's size in place and send 'supply tray replaced'"),
            AlarmInfo(80, "CONVEYOR_JAM", "tray did not reach or clear a sensor in time", "conveyor", True,
                      "clear the belt, reset alarm"),
            AlarmInfo(81, "SENSOR1_STUCK", "camera-station sensor stuck on or dead", "sensor1", True, "check sensor 1, reset alarm"),
            AlarmInfo(82, "SENSOR2_STUCK", "work-station sensor stuck on or dead", "sensor2", True, "check sensor 2, reset alarm"),
            AlarmInfo(90, "SCAN_OVERRUN", "PLC scan took longer than its cycle repeatedly", "plc", True, "reset alarm"),
            AlarmInfo(91, "PLC_FAULT", "controller program fault: motion halted (see the emulator log)", "plc", False,
                      "reset alarm, then home; report the log"),
        ]
        + _axis_alarms(),
        key=lambda a: a.code,
    )
)

ALARM_BY_CODE = {a.code: a for a in ALARMS}
ALARM_BY_NAME = {a.name: a for a in ALARMS}


def alarm(name: str) -> AlarmInfo:
    return ALARM_BY_NAME[name]
