"""The host's watch over the PLC's condition: its alarms mirrored into the records, the working parameters
brought to what the operator wants, and a host-watchdog alarm reset once the host beats again.

Owns the last alarm code mirrored, the parameters the PLC last refused, and the state the PLC
ran in before an alarm (so auto can be restored after a watchdog reset). May send RESET_ALARM,
AUTO_ON and parameter writes; never a job.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from core.contract.vocabulary import ALARM_BY_CODE, ALARM_BY_NAME, Command, State
from host.alarms import host_alarm
from host.bus.errors import BusRefused
from host.intake import LOST_AT_CONVEYOR_RESET
from host.parameters import PARAMETER_TOLERANCE
from host.plc_link import PlcView

if TYPE_CHECKING:
    from host.line import Line

WATCHDOG_CODE = ALARM_BY_NAME["HOST_WATCHDOG"].code
LINE_AUTO_KEY = "line_in_auto"  # host_state: whether the line last ran in auto (a restarted host restores it)
CONVEYOR_ALARMS = tuple(ALARM_BY_NAME[n] for n in ("CONVEYOR_JAM", "SENSOR1_STUCK", "SENSOR2_STUCK"))
BUSY_STATES = (State.AUTO_WORKING, State.HOMING, State.PAUSED)  # the PLC refuses parameter writes in these (or with a job)


class PlcSupervisor:
    def __init__(self, line: Line) -> None:
        self.line = line
        # the last state seen outside ALARM and ESTOP; a restarted host starts from the records' word on auto
        self._stored_auto = line.records.get_state(LINE_AUTO_KEY) == "1"
        self.run_state = State.AUTO_WAIT_TRAY if self._stored_auto else State.BOOT
        self._last_alarm = 0
        self._refused_parameters: dict | None = None
        self._watchdog_reset_t = 0.0
        self._restore_auto = False

    def mirror_alarm(self, view: PlcView) -> None:
        line = self.line
        code = view.status.alarm_code
        state = view.status.state
        if state not in (State.ALARM, State.ESTOP):
            if self._restore_auto and state == State.IDLE and view.epoch >= line.plc.epoch:
                self._restore_auto = False
                line.plc.call("AUTO_ON", lambda c: c.send_command(Command.AUTO_ON))
            elif state != State.IDLE:
                self._restore_auto = False
            self.run_state = state
            self._remember_auto(state.is_auto)
        if code == WATCHDOG_CODE and line.params.config.host.reset_watchdog and time.monotonic() > self._watchdog_reset_t:
            # the host's own heartbeat was missing (it was down, cut off or starved) and beats again: the PLC may
            # go on; a PLC that was in auto without a job in hand goes back to IDLE on the reset, so auto is restored
            self._watchdog_reset_t = time.monotonic() + 1.0
            self._restore_auto = self.run_state.is_auto
            line.plc.call("RESET_ALARM", lambda c: c.send_command(Command.RESET_ALARM))
        if code == self._last_alarm:
            return
        if self._last_alarm:
            line.records.clear_alarms("plc", self._last_alarm)
            if ALARM_BY_CODE.get(self._last_alarm) in CONVEYOR_ALARMS:
                # its reset re-synced the conveyor as at power-up: the trays on the belt are run out unworked
                line.intake.lose_all(view.status.capture_seq, LOST_AT_CONVEYOR_RESET)
        if code:
            info = ALARM_BY_CODE.get(code)
            line.records.raise_alarm("plc", code, info.name if info else f"UNKNOWN_{code}",
                                     info.text if info else "alarm code not in this host's table")
        self._last_alarm = code

    def _remember_auto(self, auto: bool) -> None:
        """Kept in the records, so a host started again turns auto back on when the line was in auto (whether or not
        a tray was in hand); back in auto after homing, a PLC restart is over (its alarm cleared)."""
        if auto == self._stored_auto:
            return
        self._stored_auto = auto
        self.line.records.set_state(LINE_AUTO_KEY, int(auto))
        if auto:
            self.line.records.clear_alarms("host", host_alarm("PLC_RESTARTED").code)

    def parameters_changed(self) -> None:
        self._refused_parameters = None

    def apply_parameters(self, view: PlcView) -> None:
        """Bring the PLC's working parameters to the desired values while it is not working a job. A change made
        during a job stays pending (the dashboard shows it waiting) and is written between jobs; a write the PLC
        still refuses as busy (a job started meanwhile) is simply written again at the next chance, no alarm."""
        status = view.status
        if status.state in BUSY_STATES or status.job_id_active or not view.parameters:
            return
        line = self.line
        desired = line.params.plc_desired()
        if desired == self._refused_parameters:
            return
        diff = {k: v for k, v in desired.items()
                if k in view.parameters and abs(view.parameters[k] - v) > PARAMETER_TOLERANCE}
        if not diff:
            return
        try:
            line.plc.set_parameters(diff)
        except BusRefused as exc:
            if exc.kind == "busy":
                return  # pending: tried again with the next reading between jobs
            self._refused_parameters = desired
            info = host_alarm("PARAMETER_REFUSED")
            name, value = next(iter(diff.items()))
            line.records.raise_alarm("host", info.code, info.name, info.text.format(name=name, value=value, error=exc))
            return
        line.records.clear_alarms("host", host_alarm("PARAMETER_REFUSED").code)
