"""PlcClient: the host's typed view of the PLC, the same over Modbus TCP, Modbus RTU and CANopen.

The transports only move raw point values (a PointIO); everything about the contract's
meaning lives here once: the command sequence handshake, the job hand-over, scaling, the
status record (reads in host/bus/reads.py). A command is sent by writing `command` and a new
`command_seq` in one request and waiting for the PLC to echo the sequence; a write is never
repeated, so a timed-out command is checked by reading the echo, not by sending it again.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable

from core.contract.job import JobRequest
from core.contract.points import Axis, point
from core.contract.vocabulary import Command, CommandResult
from host.bus.codec import STATUS_POINTS, CellResults, PointIO, RawValue, decode_enum, status_from_raw
from host.bus.errors import BusError, BusTimeout
from host.bus.reads import CELL_BITMAPS, INPUT_POINTS, PARAMETER_POINTS, PlcReads


class PlcClient(PlcReads):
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
                    return decode_enum(CommandResult, int(raw["command_result"]))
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
    # ---- lifetime -----------------------------------------------------------------------
    def close(self) -> None:
        self.stop_heartbeat()
        self.io.close()

    def __enter__(self) -> PlcClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["CELL_BITMAPS", "INPUT_POINTS", "PARAMETER_POINTS", "STATUS_POINTS", "CellResults", "PlcClient", "PointIO",
           "RawValue", "status_from_raw"]
