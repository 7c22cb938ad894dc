"""PlcClient: the host's typed view of the PLC, the same over Modbus TCP, Modbus RTU and CANopen.

The transports only move raw point values (a PointIO); everything about the contract's
meaning lives here once: the command sequence handshake, the job hand-over, scaling, the
status record. A command is sent by writing `command` and a new `command_seq` in one
request and waiting for the PLC to echo the sequence; a write is never repeated, so a
timed-out command is checked by reading the echo, not by sending it again.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Protocol

from core.contract.job import JobRequest
from core.contract.points import BY_NAME, CONTRACT_VERSION, SETTING_POINTS, WORD_ORDER_PROBE, Axis, point
from core.contract.status import PlcStatus
from core.contract.vocabulary import Command, CommandResult, State
from host.bus.errors import BusError, BusTimeout

RawValue = int | frozenset | tuple

STATUS_POINTS = ("state", "alarm_code", "command_ack_seq", "command_result", "plc_heartbeat", "job_id_active", "cells_done",
                 "culled_ok", "cull_failed", "replanted_ok", "replant_failed", "supply_remaining", "x_pos", "y_pos", "z_pos",
                 "capture_seq", "station_capture_seq", "plc_time_ms", "last_job_id", "job_time_ms")
INPUT_POINTS = tuple(p.name for p in BY_NAME.values() if p.table == "discrete_input")
PARAMETER_POINTS = {p.engineering_name: p for p in SETTING_POINTS}  # x_speed_mm_s -> its point
CELL_BITMAPS = ("cell_done_mask", "cell_cull_failed_mask", "cell_replant_failed_mask")


class PointIO(Protocol):
    """A transport: raw values of named points; `write` keeps the order given (one request where it can).
    An array's raw value is a tuple of entries: a write gives entries 0 .. n-1, `read_area` reads part of one."""

    description: str

    def read(self, names: Iterable[str]) -> dict[str, RawValue]: ...

    def read_area(self, name: str, first: int, count: int) -> list[int]: ...

    def write(self, values: Mapping[str, RawValue]) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class CellResults:
    done: frozenset[int]
    cull_failed: frozenset[int]
    replant_failed: frozenset[int]

    @property
    def ok(self) -> frozenset[int]:
        return self.done - self.cull_failed - self.replant_failed


def _enum(enum_type, value: int):
    try:
        return enum_type(value)
    except ValueError:
        return value


def status_from_raw(raw: Mapping[str, RawValue]) -> PlcStatus:
    return PlcStatus(
        state=_enum(State, int(raw["state"])),
        alarm_code=int(raw["alarm_code"]),
        command_ack_seq=int(raw["command_ack_seq"]),
        command_result=_enum(CommandResult, int(raw["command_result"])),
        plc_heartbeat=int(raw["plc_heartbeat"]),
        job_id_active=int(raw["job_id_active"]),
        cells_done=int(raw["cells_done"]),
        culled_ok=int(raw["culled_ok"]),
        cull_failed=int(raw["cull_failed"]),
        replanted_ok=int(raw["replanted_ok"]),
        replant_failed=int(raw["replant_failed"]),
        supply_remaining=int(raw["supply_remaining"]),
        x_mm=point("x_pos").from_raw(int(raw["x_pos"])),
        y_mm=point("y_pos").from_raw(int(raw["y_pos"])),
        z_mm=point("z_pos").from_raw(int(raw["z_pos"])),
        capture_seq=int(raw["capture_seq"]),
        station_capture_seq=int(raw["station_capture_seq"]),
        plc_time_ms=int(raw["plc_time_ms"]),
        last_job_id=int(raw["last_job_id"]),
        job_time_s=int(raw["job_time_ms"]) / 1000,
    )


class PlcClient:
    """Typed methods over one transport. Not thread-safe by itself: one lock serialises callers."""

    def __init__(self, io: PointIO, *, command_timeout_s: float = 5.0, poll_s: float = 0.005):
        self.io = io
        self.command_timeout_s = command_timeout_s
        self.poll_s = poll_s
        self._lock = threading.RLock()
        self._seq: int | None = None
        self._heartbeat = 0
        self._heartbeat_thread: threading.Thread | None = None
        self._heartbeat_stop = threading.Event()
        self._last_plc_heartbeat: tuple[int, float] | None = None

    @property
    def description(self) -> str:
        return self.io.description

    # ---- reads --------------------------------------------------------------------------
    def check_contract(self) -> None:
        """Refuse to work with a PLC of another contract version or word order, with a message that says which."""
        raw = self._read(["word_order_probe", "contract_version"])
        if raw["word_order_probe"] != WORD_ORDER_PROBE:
            raise BusError(f"{self.description}: word-order probe reads 0x{raw['word_order_probe']:08X}, expected "
                           f"0x{WORD_ORDER_PROBE:08X}: the PLC uses the other word order (set word_order= in the URL)")
        if raw["contract_version"] != CONTRACT_VERSION:
            raise BusError(f"{self.description}: PLC speaks contract version {raw['contract_version']}, "
                           f"this host {CONTRACT_VERSION}")

    def read_status(self) -> PlcStatus:
        raw = self._read(STATUS_POINTS)
        now = time.monotonic()
        beat = int(raw["plc_heartbeat"])
        if self._last_plc_heartbeat is None or self._last_plc_heartbeat[0] != beat:
            self._last_plc_heartbeat = (beat, now)
        return status_from_raw(raw)

    def plc_heartbeat_age_s(self) -> float:
        """Seconds since the PLC last showed life: its CANopen heartbeat, or (Modbus) plc_heartbeat seen changing by
        read_status; inf before the first."""
        link_age = getattr(self.io, "heartbeat_age_s", None)
        if link_age is not None:
            return link_age()
        if self._last_plc_heartbeat is None:
            return float("inf")
        return time.monotonic() - self._last_plc_heartbeat[1]

    def read_inputs(self) -> dict[str, bool]:
        return {name: bool(value) for name, value in self._read(INPUT_POINTS).items()}

    def read_estop(self) -> bool:
        return bool(self._read(["estop"])["estop"])

    def read_parameters(self) -> dict[str, float]:
        """The working parameters in force, by engineering name (x_speed_mm_s, picking_depth_mm, ...)."""
        raw = self._read([p.name for p in PARAMETER_POINTS.values()])
        return {name: p.from_raw(int(raw[p.name])) for name, p in PARAMETER_POINTS.items()}

    def read_cell_results(self) -> CellResults:
        raw = self._read(CELL_BITMAPS)
        return CellResults(*(frozenset(raw[name]) for name in CELL_BITMAPS))

    def read_cell_cycles_s(self, cells: Iterable[int]) -> dict[int, float]:
        """The PLC's cycle time (s) of these cells in the job of last_job_id; cells not worked are left out.
        Only the registers from the lowest to the highest cell are read."""
        cells = sorted(set(cells))
        if not cells:
            return {}
        with self._lock:
            entries = self.io.read_area("cell_cycle_ms", cells[0], cells[-1] - cells[0] + 1)
        return {i: entries[i - cells[0]] / 1000 for i in cells if entries[i - cells[0]]}

    def read_points(self, names: Iterable[str]) -> dict[str, RawValue]:
        return self._read(list(names))

    def _read(self, names) -> dict[str, RawValue]:
        with self._lock:
            return self.io.read(names)

    # ---- writes -------------------------------------------------------------------------
    def stage_job(self, job: JobRequest) -> None:
        """Stage a job in the contract's order: the mask is cleared first so a smaller tray never meets the old
        mask's bits; the tray, the mask (which resets the order and the replant mask on the PLC), the order if
        it is not row-major, the replant mask if any, then the job id. START_JOB checks the whole."""
        with self._lock:
            self.write_job(job.job_id, job.tray_rows, job.tray_cols, job.cull_mask)
            if job.reordered:
                self.write_order(job.cull_order)
            if job.replant_mask:
                self.io.write({"replant_mask": frozenset(job.replant_mask)})

    def write_job(self, job_id: int, rows: int, cols: int, cells: Iterable[int]) -> None:
        """The row-major part of a hand-over (stage_job is the whole): tray, cull mask, job id."""
        cells = frozenset(cells)
        with self._lock:
            self.io.write({"cull_mask": frozenset()})
            self.io.write({"tray_rows": rows, "tray_cols": cols})
            self.io.write({"cull_mask": cells})
            self.io.write({"job_id": job_id})

    def write_order(self, order: Iterable[int]) -> None:
        """The order to work the staged cull mask in (after write_job, before START_JOB): the entries in as many
        requests as the transport needs, then the length, which the PLC checks against the mask and commits.
        An empty order is row-major (as after every write of the mask)."""
        order = tuple(int(i) for i in order)
        with self._lock:
            if order:
                self.io.write({"cull_order": order})
            self.io.write({"cull_order_length": len(order)})

    def submit_job(self, job_id: int, rows: int, cols: int, cells: Iterable[int]) -> CommandResult:
        """Stage a row-major job and start it; returns the PLC's answer (ACCEPTED or why not)."""
        return self.start_job(JobRequest(job_id, rows, cols, frozenset(cells)))

    def start_job(self, job: JobRequest) -> CommandResult:
        """stage_job, then START_JOB; the PLC's answer."""
        with self._lock:
            self.stage_job(job)
            return self.send_command(Command.START_JOB)

    def set_parameters(self, **values: float) -> None:
        """x_speed_mm_s=..., picking_depth_mm=... (engineering names and units: mm/s, mm, %), in one write."""
        unknown = set(values) - set(PARAMETER_POINTS)
        if unknown:
            raise BusError(f"unknown parameter {sorted(unknown)[0]!r}; known: {', '.join(PARAMETER_POINTS)}")
        with self._lock:
            self.io.write({PARAMETER_POINTS[name].name: PARAMETER_POINTS[name].to_raw(value) for name, value in values.items()})

    def jog(self, axis: str | Axis, distance_mm: float) -> CommandResult:
        axis = Axis[axis.upper()] if isinstance(axis, str) else Axis(axis)
        with self._lock:
            self.io.write({"jog_axis": int(axis), "jog_distance": point("jog_distance").to_raw(distance_mm)})
            return self.send_command(Command.JOG)

    def set_estop(self, on: bool) -> None:
        with self._lock:
            self.io.write({"estop": int(bool(on))})

    def send_command(self, command: Command, *, timeout_s: float | None = None) -> CommandResult:
        """Write command + a new sequence number in one request, then wait for the PLC's echo and return its result."""
        timeout_s = self.command_timeout_s if timeout_s is None else timeout_s
        with self._lock:
            seq = self._next_seq()
            try:
                self.io.write({"command": int(command), "command_seq": seq})
            except BusTimeout:
                pass  # the write may have landed: the echo below tells (a write is never sent twice)
            deadline = time.monotonic() + timeout_s
            while True:
                raw = self.io.read(["command_ack_seq", "command_result"])
                if raw["command_ack_seq"] == seq:
                    return _enum(CommandResult, int(raw["command_result"]))
                if time.monotonic() > deadline:
                    raise BusTimeout(f"{self.description}: {command.name} (seq {seq}) not acknowledged in {timeout_s:g} s")
                time.sleep(self.poll_s)

    def _next_seq(self) -> int:
        if self._seq is None:
            self._seq = int(self.io.read(["command_ack_seq"])["command_ack_seq"])
        self._seq = (self._seq + 1) & 0xFFFF or 1
        return self._seq

    # ---- heartbeat ----------------------------------------------------------------------
    def heartbeat(self) -> None:
        """Change host_heartbeat once (the PLC's watchdog wants a change every bus.host_heartbeat_timeout_s)."""
        with self._lock:
            self._heartbeat = (self._heartbeat + 1) & 0xFFFF
            self.io.write({"host_heartbeat": self._heartbeat})

    def start_heartbeat(self, interval_s: float = 0.5) -> None:
        """Keep the heartbeat going from a thread; bus errors are survived (the link may come back)."""
        if self._heartbeat_thread is not None:
            return
        self._heartbeat_stop.clear()

        def beat() -> None:
            while not self._heartbeat_stop.wait(interval_s):
                try:
                    self.heartbeat()
                except BusError:
                    pass

        self._heartbeat_thread = threading.Thread(target=beat, name="host-heartbeat", daemon=True)
        self._heartbeat_thread.start()

    def stop_heartbeat(self) -> None:
        self._heartbeat_stop.set()
        if self._heartbeat_thread is not None:
            self._heartbeat_thread.join(2)
            self._heartbeat_thread = None

    # ---- lifetime -----------------------------------------------------------------------
    def wait_for(self, predicate, *, timeout_s: float, poll_s: float = 0.02) -> PlcStatus:
        """Poll read_status until predicate(status) holds; BusTimeout with the last status otherwise."""
        deadline = time.monotonic() + timeout_s
        while True:
            status = self.read_status()
            if predicate(status):
                return status
            if time.monotonic() > deadline:
                raise BusTimeout(f"{self.description}: condition not met in {timeout_s:g} s; last state "
                                 f"{getattr(status.state, 'name', status.state)}, alarm {status.alarm_name}")
            time.sleep(poll_s)

    def close(self) -> None:
        self.stop_heartbeat()
        self.io.close()

    def __enter__(self) -> PlcClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
