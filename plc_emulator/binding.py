"""The point map bound onto PlcRuntime: raw point values in and out, the same for Modbus and CANopen.

Everything a bus adapter needs goes through here: reads come from one runtime status
snapshot, writes are checked against the map's ranges first and then handed to the runtime
in one go, so a refused request changes nothing. Which status field or runtime call serves
which point is data (the tables below), not code per point.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping

from core.contract.points import (
    BITMAP_REGISTERS,
    POINTS,
    Point,
    cells_to_registers,
    point,
    points_at,
    raw_to_registers,
    registers_to_cells,
    registers_to_raw,
    table_size,
)
from core.contract.vocabulary import Command, CommandResult

RawValue = int | frozenset  # a scalar's raw integer, or a bitmap's set of cell indices


class Refusal(Exception):
    """A write (or read) the PLC refuses; kind is illegal_address | illegal_value | busy (-> Modbus 02/03/06, SDO aborts)."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


# holding point -> runtime parameter (set_parameter name); engineering units = raw x scale
PARAMETERS = {
    "x_speed": "x_speed_mm_s",
    "y_speed": "y_speed_mm_s",
    "z_speed": "z_speed_mm_s",
    "picking_depth": "picking_depth_mm",
    "safe_height": "safe_height_mm",
    "substrate_moisture": "substrate_moisture_pct",
    "jog_axis": "jog_axis",
    "jog_distance": "jog_distance_mm",
}
JOB_FIELDS = {"job_id": "job_id", "tray_rows": "tray_rows", "tray_cols": "tray_cols", "cull_mask": "cull_mask"}


def _mm(name: str) -> Callable:
    return lambda s: round(getattr(s, name) / 0.01)


def _cells(status, wanted: tuple[str, ...]) -> frozenset[int]:
    return frozenset(i for i, result in enumerate(getattr(status, "cell_results", ()) or ()) if _result_name(result) in wanted)


def _result_name(result) -> str:
    return getattr(result, "name", str(result)).lower()


# input point / discrete input -> status field
STATUS = {
    "state": lambda s: int(s.state),
    "alarm_code": lambda s: int(s.alarm_code),
    "command_ack_seq": lambda s: int(s.command_ack_seq),
    "command_result": lambda s: int(s.command_result),
    "plc_heartbeat": lambda s: int(s.plc_heartbeat) & 0xFFFF,
    "job_id_active": lambda s: int(s.job_id_active or 0),
    "cells_done": lambda s: int(s.cells_done),
    "culled_ok": lambda s: int(s.culled_ok),
    "cull_failed": lambda s: int(s.cull_failed),
    "replanted_ok": lambda s: int(s.replanted_ok),
    "replant_failed": lambda s: int(s.replant_failed),
    "supply_remaining": lambda s: int(s.supply_remaining),
    "x_pos": _mm("x_mm"),
    "y_pos": _mm("y_mm"),
    "z_pos": _mm("z_mm"),
    "capture_seq": lambda s: int(s.capture_seq) & 0xFFFF,
    "station_capture_seq": lambda s: int(getattr(s, "station_capture_seq", 0) or 0) & 0xFFFF,
    "cell_done_mask": lambda s: frozenset(getattr(s, "cells_done_set", None) or _cells(s, ("ok", "cull_failed", "replant_failed",
                                                                                             "dropped", "fell", "done"))),
    "cell_cull_failed_mask": lambda s: _cells(s, ("cull_failed",)),
    "cell_replant_failed_mask": lambda s: _cells(s, ("replant_failed", "dropped", "fell")),
    "estop": lambda s: int(bool(getattr(s, "estop_coil", False))),
}
INPUTS = ("sensor1", "sensor2", "estop_input", "x_home", "y_home", "z_home", "jaw_gripping", "supply_present", "belt_moving")


class RuntimeBinding:
    """Protocol-neutral point access over a PlcRuntime (thread-safe: servers call from their own threads)."""

    def __init__(self, runtime, word_order: str = "big"):
        self.runtime = runtime
        self.word_order = word_order
        self._lock = threading.Lock()
        self._held: dict[str, RawValue] = {p.name: (frozenset() if p.type == "bitmap" else 0) for p in POINTS if p.writable}
        status = runtime.status()
        for name, param in PARAMETERS.items():
            value = _parameter(status, param)
            if value is not None:
                self._held[name] = point(name).to_raw(value)

    # ---- points ------------------------------------------------------------------------
    def snapshot(self) -> dict[str, RawValue]:
        """Every point's raw value from one status snapshot."""
        status = self.runtime.status()
        values: dict[str, RawValue] = {}
        inputs = getattr(status, "inputs", None)
        for p in POINTS:
            if p.constant is not None:
                values[p.name] = p.constant
            elif p.name in STATUS:
                values[p.name] = STATUS[p.name](status)
            elif p.table == "discrete_input":
                values[p.name] = int(bool(_field(inputs, p.name)))
            elif p.name in PARAMETERS and _parameter(status, PARAMETERS[p.name]) is not None:
                values[p.name] = p.to_raw(_parameter(status, PARAMETERS[p.name]))
            else:
                values[p.name] = self._held.get(p.name, 0)
        return values

    def read_point(self, name: str) -> RawValue:
        return self.snapshot()[name]

    def write_points(self, values: Mapping[str, RawValue]) -> None:
        """Check every value, then apply them all (command_seq last); raises Refusal and then nothing has changed."""
        with self._lock:
            for name, raw in values.items():
                check(point(name), raw)
            job = {JOB_FIELDS[n]: (raw if n == "cull_mask" else int(raw)) for n, raw in values.items() if n in JOB_FIELDS}
            params = {n: raw for n, raw in values.items() if n in PARAMETERS}
            if job:
                self._call(lambda: self.runtime.stage_job(**job))
            self._set_parameters(params)
            for name, raw in values.items():
                self._held[name] = raw
            if "estop" in values:
                self.runtime.set_estop_coil(bool(values["estop"]))
            if "host_heartbeat" in values:
                self.runtime.host_heartbeat(int(values["host_heartbeat"]))
            if "command_seq" in values:
                self.runtime.command(int(values["command_seq"]), Command(int(self._held["command"])))

    def _set_parameters(self, params: Mapping[str, int]) -> None:
        done: list[tuple[str, int]] = []
        try:
            for name, raw in params.items():
                self._call(lambda name=name, raw=raw: self.runtime.set_parameter(PARAMETERS[name], point(name).from_raw(raw)))
                done.append((name, int(self._held[name])))
        except Refusal:
            for name, old in reversed(done):  # put back what this request already changed
                self.runtime.set_parameter(PARAMETERS[name], point(name).from_raw(old))
            raise

    def _call(self, action: Callable) -> None:
        try:
            action()
        except Exception as exc:
            kind = getattr(exc, "kind", None)
            if kind not in ("illegal_address", "illegal_value", "busy"):
                raise
            raise Refusal(kind, str(exc)) from None

    # ---- Modbus registers ----------------------------------------------------------------
    def read_table(self, table: str, address: int, count: int) -> list[int]:
        """Registers (or 0/1 bits) [address, address + count) of a table; gaps read 0."""
        if address < 0 or count < 1 or address + count > table_size(table):
            raise Refusal("illegal_address", f"{table} {address}+{count} is outside the map (0..{table_size(table) - 1})")
        out = [0] * count
        values = self.snapshot()
        for p in points_at(table, address, count):
            words = self._encode(p, values[p.name])
            for k, word in enumerate(words):
                if address <= p.address + k < address + count:
                    out[p.address + k - address] = word
        return out

    def write(self, table: str, address: int, registers: list[int]) -> None:
        self.write_table(table, address, registers)

    def write_table(self, table: str, address: int, registers: list[int]) -> None:
        end = address + len(registers)
        covered = points_at(table, address, len(registers))
        if table in ("input_register", "discrete_input") or not covered:
            raise Refusal("illegal_address", f"{table} {address}+{len(registers)} is not writable")
        if any(not any(p.address <= a < p.end for p in covered) for a in range(address, end)):
            raise Refusal("illegal_address", f"{table} {address}+{len(registers)} writes an unmapped address")
        values: dict[str, RawValue] = {}
        held = self.snapshot()
        for p in covered:
            if p.type == "bitmap":
                words = cells_to_registers(held[p.name], BITMAP_REGISTERS)
                for k in range(p.count):
                    if address <= p.address + k < end:
                        words[k] = registers[p.address + k - address]
                values[p.name] = registers_to_cells(words)
            elif p.address < address or p.end > end:
                raise Refusal("illegal_address", f"{p.name} is {p.count} registers from {p.address}: write them together")
            else:
                values[p.name] = registers_to_raw(p, registers[p.address - address: p.end - address], self.word_order)
        self.write_points(values)

    def _encode(self, p: Point, raw: RawValue) -> list[int]:
        if p.is_bit:
            return [int(bool(raw))]
        if p.type == "bitmap":
            return cells_to_registers(raw, p.count)
        return raw_to_registers(p, int(raw), self.word_order)

    # the RegisterBank the Modbus servers serve
    def read(self, table: str, address: int, count: int) -> list[int]:
        return self.read_table(table, address, count)


def check(p: Point, raw: RawValue) -> None:
    """The map's own limits: type, range, writability (the runtime adds its state-dependent checks)."""
    if not p.writable:
        raise Refusal("illegal_address", f"{p.name} is read-only")
    if p.type == "bitmap":
        if any(not 0 <= i < p.count * 16 for i in raw):
            raise Refusal("illegal_value", f"{p.name}: cell index outside 0..{p.count * 16 - 1}")
        return
    low, high = p.raw_range
    if not low <= int(raw) <= high:
        raise Refusal("illegal_value", f"{p.name} = {p.from_raw(int(raw))} {p.unit} is out of range "
                                       f"{p.from_raw(low)} .. {p.from_raw(high)}")


def _field(obj, name: str):
    if obj is None:
        return 0
    if isinstance(obj, Mapping):
        return obj.get(name, 0)
    return getattr(obj, name, 0)


def _parameter(status, name: str):
    params = getattr(status, "parameters", None)
    if params is None:
        return None
    return params.get(name) if isinstance(params, Mapping) else getattr(params, name, None)


__all__ = ["CommandResult", "JOB_FIELDS", "PARAMETERS", "Refusal", "RuntimeBinding", "check"]
