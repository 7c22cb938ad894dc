"""Safety and alarm priority: the e-stop, the host watchdog, scan overruns, program faults, alarms.

Owns the alarm in force and the e-stop and watchdog inputs; may stop the gantry, suspend or
abandon the job in hand and put the machine into ALARM or ESTOP. The first alarm stands
unless a worse one (position lost) follows.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from core.contract.vocabulary import ALARM_BY_CODE, ALARM_BY_NAME, AlarmInfo, State
from core.plant_io import PlantInputs

if TYPE_CHECKING:
    from plc_emulator.runtime import PlcRuntime

WATCHED_STATES = frozenset(State) - {State.ALARM, State.ESTOP}  # once armed, a lost host is an alarm wherever it happens
NO_ALARM = ALARM_BY_CODE[0]


def wall_clock_s() -> float:
    """Real time for the host watchdog (the host beats in the real world whatever the speed factor)."""
    return time.monotonic()


class Safety:
    def __init__(self, runtime: PlcRuntime) -> None:
        self.rt = runtime
        self.alarm: AlarmInfo = NO_ALARM
        self.estop_coil = False
        self.estop_command = False
        self._hb_value: int | None = None
        self._hb_changed_s = 0.0  # PLC time of the last change of host_heartbeat
        self._hb_changed_wall_s = 0.0  # and wall-clock time: the host lives in the real world

    # ---- inputs ---------------------------------------------------------------------------------
    def estop_active(self, inputs: PlantInputs) -> bool:
        return inputs.estop_pressed or self.estop_coil or self.estop_command

    def host_heartbeat(self, value: int) -> None:
        if value != self._hb_value:
            self._hb_value = value
            self.heard_host()

    def heard_host(self) -> None:
        self._hb_changed_s = self.rt.clock.now_s
        self._hb_changed_wall_s = wall_clock_s()

    # ---- checks each scan ---------------------------------------------------------------------------
    def check_watchdog(self, now_s: float) -> None:
        """The host is silent once the timeout has passed in PLC time AND in wall-clock time. At speed factor 1 the
        two agree; faster (or 0) a healthy host beating in real time would look silent by PLC time alone, slower
        the PLC's own time is what it waits for."""
        if self._hb_value is None or self.rt.state not in WATCHED_STATES:
            return
        timeout = self.rt.config.bus.host_heartbeat_timeout_s
        if now_s - self._hb_changed_s > timeout and wall_clock_s() - self._hb_changed_wall_s > timeout:
            self.raise_alarm("HOST_WATCHDOG", now_s, lift=True)

    def check_overruns(self, now_s: float) -> None:
        clock = self.rt.clock
        limit = self.rt.config.plc.overrun_alarm_scans
        if limit and clock.speed_factor == 1.0 and clock.consecutive_overruns >= limit and self.rt.state != State.ALARM:
            clock.consecutive_overruns = 0
            self.raise_alarm("SCAN_OVERRUN", now_s)

    # ---- what they do ---------------------------------------------------------------------------------
    def enter_estop(self) -> None:
        rt = self.rt
        rt.gantry.halt()
        rt.end_job_abandoned()
        for axis in rt.gantry.axes.values():
            axis.homed = False
        rt.cycle.forget_position()
        self.alarm = ALARM_BY_NAME["ESTOP"]
        rt.state = State.ESTOP

    def program_fault(self, now_s: float) -> None:
        """What a PLC does on a CPU fault: every axis and the jaw stop where they are, the job is
        abandoned, and the alarm says the position can no longer be trusted."""
        rt = self.rt
        rt.gantry.halt()
        if rt.sequencer is not None:
            rt.sequencer.abandon()
            rt.sequencer.ended_s = now_s  # retired at the reset (the position must be found again first)
        self.raise_alarm("PLC_FAULT", now_s)

    def raise_alarm(self, name: str, now_s: float, *, lift: bool = False) -> None:
        rt = self.rt
        info = ALARM_BY_NAME[name]
        if rt.state == State.ALARM and self.alarm.code:
            if info.position_trusted or not self.alarm.position_trusted:
                return  # the first alarm stands unless a worse one (position lost) follows
        else:
            rt.resume_state = rt.state
        self.alarm = info
        if rt.sequencer is not None and not name.startswith("SUPPLY_"):
            rt.sequencer.suspend()
        gantry = rt.gantry
        if not info.position_trusted:
            for axis in gantry.axes.values():
                axis.homed = False
        if lift and gantry.z.homed:
            holding = gantry.jaw.closed and rt.seen.jaw_gripping
            speed = rt.params["z_speed_mm_s"] if holding else rt.layouts.travel_speeds()[2]
            gantry.controlled_stop(now_s, lift_to_mm=rt.travel_z(), lift_speed_mm_s=speed)
        else:
            gantry.controlled_stop(now_s)
        rt.cycle.homing_phase = ""
        rt.state = State.ALARM

    def clear(self) -> None:
        self.alarm = NO_ALARM

    @property
    def supply_alarm(self) -> bool:
        """A supply alarm: cleared by SUPPLY_REPLACED, never by RESET_ALARM."""
        return self.alarm.name.startswith("SUPPLY_")
