"""The point map bound onto PlcRuntime: raw point values in and out, the same for Modbus and CANopen.

Everything a bus adapter needs goes through here. Reads come from one EmulatorStatus snapshot;
writes are checked against the map's ranges first and then handed to the runtime
(set_parameter, stage_job, command, ...) so that a refused request changes nothing: the
parameters of a request are put back if a later part of it is refused. Which status field
or runtime call serves which point is data (READERS and PARAMETERS below), and every point
of the map must have a source here or the module refuses to load.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Mapping
from dataclasses import fields
from operator import attrgetter

from core.contract.points import (
    ARRAY_REGISTERS,
    PARAMETER_POINTS,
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
from core.contract.vocabulary import CellResult
from plc_emulator.parameters import PARAMETERS as RUNTIME_PARAMETERS
from plc_emulator.refused import Refused
from plc_emulator.runtime import PlcRuntime
from plc_emulator.status import EmulatorStatus, PlcInputs

RawValue = int | frozenset | tuple  # a scalar's raw integer, a bitmap's set of cell indices, an array's entries
Refusal = Refused  # one refusal type for the map's own checks and the runtime's: kind -> Modbus 02/03/06, SDO aborts

# holding point -> runtime parameter (PlcRuntime.set_parameter name, EmulatorStatus.parameters key): its engineering name
PARAMETERS = {p.name: p.engineering_name for p in PARAMETER_POINTS}
JOB_FIELDS = ("job_id", "tray_rows", "tray_cols", "cull_mask", "replant_mask")  # PlcRuntime.stage_job keywords
# the order: its entries are kept here (written in several requests), the length commits them (stage_job(cull_order=))
ORDER_FIELDS = ("cull_order", "cull_order_length")
HELD = ("command", "command_seq", "host_heartbeat", *JOB_FIELDS, *ORDER_FIELDS)  # written values kept for read-back


def _cells_with(result: CellResult) -> Callable[[EmulatorStatus], frozenset[int]]:
    return lambda s: frozenset(i for i, r in enumerate(s.cell_results) if r == result)


def _input(name: str) -> Callable[[EmulatorStatus], bool]:
    return lambda s: getattr(s.inputs, name)


def _cycle_ms(s: EmulatorStatus) -> tuple[int, ...]:
    """Per cell index: its cycle in ms (saturating at the register's 65535), 0 for cells not worked."""
    values = [0] * ARRAY_REGISTERS
    for index, cycle_s in s.cell_cycle_s.items():
        values[index] = min(0xFFFF, round(cycle_s * 1000))
    return tuple(values)


def _supply_cells(s: EmulatorStatus) -> tuple[int, ...]:
    """Per cell index: 1 + the supply cell its seedling came from, 0 for cells that got none."""
    values = [0] * ARRAY_REGISTERS
    for index, supply in s.cell_supply_cell.items():
        values[index] = supply + 1
    return tuple(values)


# input register / coil / discrete input -> its value in engineering units from the status snapshot
_STATUS_FIELDS = {f.name for f in fields(EmulatorStatus)}
READERS: dict[str, Callable[[EmulatorStatus], float | int | bool | frozenset]] = {
    # an input register named (in engineering units) as a status field reads that field
    **{p.name: attrgetter(p.engineering_name) for p in POINTS
       if p.table == "input_register" and p.constant is None and p.engineering_name in _STATUS_FIELDS},
    "job_time_ms": lambda s: s.job_time_s * 1000,
    "cell_cycle_ms": _cycle_ms,
    "cell_supply_cell": _supply_cells,
    "cell_done_mask": attrgetter("cells_done_set"),
    "cell_cull_failed_mask": _cells_with(CellResult.CULL_FAILED),
    "cell_replant_failed_mask": _cells_with(CellResult.REPLANT_FAILED),
    "estop": attrgetter("estop_coil"),
    **{p.name: _input(p.name) for p in POINTS if p.table == "discrete_input"},
}


def _unserved() -> list[str]:
    """Points the binding has no source for, or that name a status input or runtime parameter that does not exist."""
    inputs = {f.name for f in fields(PlcInputs)}
    problems = [f"{p.name}: no source" for p in POINTS
                if p.constant is None and p.name not in READERS and p.name not in PARAMETERS and p.name not in HELD]
    problems += [f"{p.name}: PlcInputs has no field {p.name!r}" for p in POINTS
                 if p.table == "discrete_input" and p.name not in inputs]
    problems += [f"{name}: the runtime has no parameter {param!r}" for name, param in PARAMETERS.items()
                 if param not in RUNTIME_PARAMETERS]
    return problems


if _unserved():
    raise RuntimeError("the point map and the runtime binding disagree: " + "; ".join(_unserved()))


def _fit(p: Point, raw: int) -> int:
    """Counters wrap like a PLC's (u16/u32); signed values are what they are."""
    if p.type == "u16":
        return raw & 0xFFFF
    if p.type == "u32":
        return raw & 0xFFFFFFFF
    return raw


class RuntimeBinding:
    """Protocol-neutral point access over a PlcRuntime (thread-safe: servers call from their own threads)."""

    def __init__(self, runtime: PlcRuntime, word_order: str = "big"):
        self.runtime = runtime
        self.word_order = word_order
        self._lock = threading.Lock()
        self._held: dict[str, RawValue] = {name: _empty(point(name)) for name in HELD}

    # ---- points ------------------------------------------------------------------------
    def _raw(self, p: Point, status: EmulatorStatus) -> RawValue:
        if p.constant is not None:
            return p.constant
        if p.name in PARAMETERS:
            return _fit(p, p.to_raw(status.parameters[PARAMETERS[p.name]]))
        if p.name in self._held:
            return self._held[p.name]
        value = READERS[p.name](status)
        if p.type == "bitmap":
            return frozenset(value)
        if p.is_array:
            return tuple(value)
        return _fit(p, p.to_raw(value))

    def snapshot(self) -> dict[str, RawValue]:
        """Every point's raw value from one status snapshot."""
        status = self.runtime.status()
        return {p.name: self._raw(p, status) for p in POINTS}

    def read_point(self, name: str) -> RawValue:
        return self._raw(point(name), self.runtime.status())

    def write_points(self, values: Mapping[str, RawValue]) -> None:
        """Check every value, then apply them all (command_seq last); raises Refusal and then nothing has changed."""
        with self._lock:
            for name, raw in values.items():
                check(point(name), raw)
            values = {name: self._merged(name, raw) for name, raw in values.items()}
            status = self.runtime.status()
            touched = [name for name in (*JOB_FIELDS, *ORDER_FIELDS) if name in values]
            if touched and status.job_id_active:
                raise Refusal("busy", f"{', '.join(touched)}: job {status.job_id_active} is in hand; stage the next job "
                                      "when it has ended (job_id_active 0)")
            job = {name: frozenset(values[name]) if point(name).type == "bitmap" else int(values[name])
                   for name in JOB_FIELDS if name in values}
            if "cull_order_length" in values:  # commit the entries (as written in this request or before)
                entries = values.get("cull_order", self._held["cull_order"])
                job["cull_order"] = tuple(int(i) for i in entries[:int(values["cull_order_length"])])
            undo = self._set_parameters({PARAMETERS[n]: point(n).from_raw(int(raw)) for n, raw in values.items()
                                         if n in PARAMETERS}, status.parameters)
            if job:
                try:
                    self.runtime.stage_job(**job)
                except Refused:
                    undo()
                    raise
            self._held.update({name: raw for name, raw in values.items() if name in self._held})
            if "cull_mask" in values:  # the runtime clears these with a new cull mask
                for name in ("replant_mask", "cull_order_length"):
                    if name not in values:
                        self._held[name] = _empty(point(name))
            if "estop" in values:
                self.runtime.set_estop_coil(bool(values["estop"]))
            if "host_heartbeat" in values:
                self.runtime.host_heartbeat(int(values["host_heartbeat"]))
            if "command_seq" in values:
                self.runtime.command(int(values["command_seq"]), int(self._held["command"]))

    def _merged(self, name: str, raw: RawValue) -> RawValue:
        """An array written in part (entries 0 .. n-1, as a CANopen download of 2n bytes) keeps its other entries."""
        if not point(name).is_array:
            return raw
        return tuple(int(v) for v in raw) + tuple(self._held[name][len(raw):])

    def _set_parameters(self, params: Mapping[str, float], before: Mapping[str, float]) -> Callable[[], None]:
        """Set them in order; if one is refused put back the ones already set and re-raise. Returns the undo."""
        done: list[str] = []

        def undo() -> None:
            for name in reversed(done):
                self.runtime.set_parameter(name, before[name])

        try:
            for name, value in params.items():
                self.runtime.set_parameter(name, value)
                done.append(name)
        except Refused:
            undo()
            raise
        return undo

    def raw_range(self, p: Point) -> tuple[int, int] | None:
        """The raw values this machine accepts: the map's range, narrowed for a working parameter by the runtime's
        limit from the configuration (e.g. an axis' max_speed_mm_s below the map's 3000 mm/s)."""
        if p.raw_range is None or p.name not in PARAMETERS:
            return p.raw_range
        limits, config = RUNTIME_PARAMETERS[PARAMETERS[p.name]], self.runtime.config
        low = math.ceil(limits.low(config) / p.scale - 1e-9)
        high = math.floor(limits.high(config) / p.scale + 1e-9)
        return max(p.raw_range[0], low), min(p.raw_range[1], high)

    # ---- Modbus registers (the RegisterBank the servers serve) -------------------------------
    def read(self, table: str, address: int, count: int) -> list[int]:
        """Registers (or 0/1 bits) [address, address + count) of a table; gaps read 0."""
        if address < 0 or count < 1 or address + count > table_size(table):
            raise Refusal("illegal_address", f"{table} {address}+{count} is outside the map (0..{table_size(table) - 1})")
        out = [0] * count
        status = self.runtime.status()
        for p in points_at(table, address, count):
            for k, word in enumerate(self._encode(p, self._raw(p, status))):
                if address <= p.address + k < address + count:
                    out[p.address + k - address] = word
        return out

    def write(self, table: str, address: int, registers: list[int]) -> None:
        end = address + len(registers)
        covered = points_at(table, address, len(registers))
        if table in ("input_register", "discrete_input") or not covered:
            raise Refusal("illegal_address", f"{table} {address}+{len(registers)} is not writable")
        if any(not any(p.address <= a < p.end for p in covered) for a in range(address, end)):
            raise Refusal("illegal_address", f"{table} {address}+{len(registers)} writes an unmapped address")
        values: dict[str, RawValue] = {}
        for p in covered:
            if p.type == "bitmap" or p.is_array:  # a partial write keeps the other registers
                words = self._encode(p, self.read_point(p.name))
                for k in range(p.count):
                    if address <= p.address + k < end:
                        words[k] = registers[p.address + k - address]
                values[p.name] = registers_to_cells(words) if p.type == "bitmap" else tuple(words)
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
        if p.is_array:
            return list(raw) + [0] * (p.count - len(raw))
        return raw_to_registers(p, int(raw), self.word_order)


def _empty(p: Point) -> RawValue:
    """A held point's power-up value."""
    return frozenset() if p.type == "bitmap" else (0,) * p.count if p.is_array else 0


def check(p: Point, raw: RawValue) -> None:
    """The map's own limits: type, range, writability (the runtime adds its own, state-dependent checks)."""
    if not p.writable:
        raise Refusal("illegal_address", f"{p.name} is read-only")
    if p.type == "bitmap":
        if any(not 0 <= i < p.count * 16 for i in raw):
            raise Refusal("illegal_value", f"{p.name}: cell index outside 0..{p.count * 16 - 1}")
        return
    low, high = p.raw_range
    if p.is_array:
        if len(raw) > p.count:
            raise Refusal("illegal_address", f"{p.name} has {p.count} entries, not {len(raw)}")
        bad = [(k, int(v)) for k, v in enumerate(raw) if not low <= int(v) <= high]
        if bad:
            raise Refusal("illegal_value", f"{p.name} entry {bad[0][0]} = {bad[0][1]} is out of range {low} .. {high}")
        return
    if not low <= int(raw) <= high:
        raise Refusal("illegal_value", f"{p.name} = {p.from_raw(int(raw))} {p.unit} is out of range "
                                       f"{p.from_raw(low)} .. {p.from_raw(high)}".replace("  ", " "))


__all__ = ["HELD", "JOB_FIELDS", "PARAMETERS", "READERS", "Refusal", "RuntimeBinding", "check"]
