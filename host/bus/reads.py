"""The reads of the host's PLC client: the status, the inputs, the parameters, the per-cell results, all in
engineering units and decoded once here (host/bus/client.py writes).

The PlcReads part owns the time the PLC last showed life (its heartbeat seen changing)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable

from core.contract.points import BY_NAME, CONTRACT_VERSION, SETTING_POINTS, WORD_ORDER_PROBE
from core.contract.status import PlcStatus
from host.bus.codec import STATUS_POINTS, CellResults, PointIO, RawValue, status_from_raw
from host.bus.errors import BusError, BusTimeout

INPUT_POINTS = tuple(p.name for p in BY_NAME.values() if p.table == "discrete_input")
PARAMETER_POINTS = {p.engineering_name: p for p in SETTING_POINTS}  # x_speed_mm_s -> its point
CELL_BITMAPS = ("cell_done_mask", "cell_cull_failed_mask", "cell_replant_failed_mask")


class PlcReads:
    """The reading half of PlcClient; `io` and `_lock` come from the client."""

    io: PointIO
    _lock: threading.RLock
    _last_plc_heartbeat: tuple[int, float] | None

    @property
    def description(self) -> str:
        return self.io.description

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
        link_age = self.io.heartbeat_age_s()
        if link_age is not None:
            return link_age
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

