"""A small stand-in for PlcRuntime's bus-facing facade (apis.md), for testing the bus adapters on their own.

It is not the PLC: no scan loop, no axes. It keeps just enough state to answer the binding's
calls the way the agreed API says (Refused kinds, the command echo, staged job checks), so
the adapters' own logic (ranges, atomic writes, word order, handshakes, transports) can be
tested here, and against the real runtime in the emulator-process tests.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field, replace

from core.contract.vocabulary import Command, CommandResult, State
from core.errors import UserError


class Refused(UserError):
    def __init__(self, kind, message):
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class Status:
    state: State = State.BOOT
    alarm_code: int = 0
    job_id_active: int = 0
    cells_done: int = 0
    culled_ok: int = 0
    cull_failed: int = 0
    replanted_ok: int = 0
    replant_failed: int = 0
    supply_remaining: int = 50
    x_mm: float = 0.0
    y_mm: float = 0.0
    z_mm: float = 0.0
    plc_heartbeat: int = 0
    command_ack_seq: int = 0
    command_result: CommandResult = CommandResult.NONE
    capture_seq: int = 0
    station_capture_seq: int = 0
    cell_results: tuple = ()
    inputs: dict = field(default_factory=lambda: {"sensor1": False, "sensor2": True, "x_home": True})
    parameters: dict = field(default_factory=lambda: {"x_speed_mm_s": 230.0, "y_speed_mm_s": 230.0, "z_speed_mm_s": 130.0,
                                                      "picking_depth_mm": 40.0, "safe_height_mm": 15.0,
                                                      "substrate_moisture_pct": 61.0, "jog_axis": 0, "jog_distance_mm": 0.0})
    estop_coil: bool = False


class PlcDouble:
    MAX_SPEED = 3000.0

    def __init__(self):
        self._lock = threading.Lock()
        self._status = Status()
        self.job = {"job_id": 0, "tray_rows": 5, "tray_cols": 10, "cull_mask": frozenset()}
        self.heartbeats = []
        self.calls = []

    def status(self):
        with self._lock:
            self._status = replace(self._status, plc_heartbeat=(self._status.plc_heartbeat + 1) & 0xFFFF)
            return self._status

    def _set(self, **changes):
        self._status = replace(self._status, **changes)

    def stage_job(self, **fields):
        with self._lock:
            if self._status.state == State.AUTO_WORKING:
                raise Refused("busy", "a job is running")
            staged = {**self.job, **{k: v for k, v in fields.items() if v is not None}}
            if any(i >= staged["tray_rows"] * staged["tray_cols"] for i in staged["cull_mask"]):
                raise Refused("illegal_value", "cull mask has cells past the tray")
            self.job = staged
            self.calls.append(("stage_job", fields))

    def set_parameter(self, name, value):
        with self._lock:
            if self._status.state == State.AUTO_WORKING and name.endswith("_mm_s"):
                raise Refused("busy", "parameters are fixed while a job runs")
            if name.endswith("_mm_s") and value > self.MAX_SPEED - 1000:
                raise Refused("illegal_value", f"{name} over the axis limit")
            self._set(parameters={**self._status.parameters, name: value})
            self.calls.append(("set_parameter", name, value))

    def host_heartbeat(self, value):
        self.heartbeats.append(value)

    def set_estop_coil(self, on):
        with self._lock:
            self._set(estop_coil=on, state=State.ESTOP if on else self._status.state, alarm_code=1 if on else self._status.alarm_code)

    def command(self, seq, command, args=None):
        with self._lock:
            if seq == self._status.command_ack_seq:
                return self._status.command_result
            result = self._execute(Command(command))
            self._set(command_ack_seq=seq, command_result=result)
            self.calls.append(("command", seq, command))
            return result

    def _execute(self, command):
        state = self._status.state
        if command == Command.HOME:
            self._set(state=State.IDLE)
        elif command == Command.AUTO_ON and state == State.IDLE:
            self._set(state=State.AUTO_WAIT_JOB, station_capture_seq=1, capture_seq=1)
        elif command == Command.START_JOB:
            if state == State.AUTO_WORKING:
                return CommandResult.REFUSED_BUSY
            if state != State.AUTO_WAIT_JOB:
                return CommandResult.REFUSED_STATE
            if not self.job["job_id"]:
                return CommandResult.REFUSED_INVALID_JOB
            self._set(state=State.AUTO_WORKING, job_id_active=self.job["job_id"])
        elif command == Command.STOP and state == State.AUTO_WORKING:
            self.finish()
        elif command == Command.RESET_ALARM:
            self._set(alarm_code=0, state=State.BOOT if state == State.ESTOP else state)
        else:
            return CommandResult.REFUSED_STATE
        return CommandResult.ACCEPTED

    def finish(self, failed_cull=frozenset()):
        """Mark every masked cell worked (the double's whole 'job')."""
        cells = sorted(self.job["cull_mask"])
        results = ["none"] * (self.job["tray_rows"] * self.job["tray_cols"])
        for i in cells:
            results[i] = "cull_failed" if i in failed_cull else "ok"
        self._set(state=State.AUTO_RELEASE, cells_done=len(cells), culled_ok=len(cells) - len(failed_cull),
                  cull_failed=len(failed_cull), replanted_ok=len(cells) - len(failed_cull), cell_results=tuple(results),
                  x_mm=-12.34, y_mm=456.78)
