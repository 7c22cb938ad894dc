"""The point map: every value host and PLC exchange, placed once on Modbus and on CANopen.

Integrators program their PLCs and scripts against these addresses, so this table is the
single source of truth: the Modbus and CANopen servers validate writes with it, the host's
clients take their addresses from it, and docs/protocol.md, the EDS file and
`cullreplant protocol --json` are generated from it (tests fail if the checked-in copies
drift). Addresses are 0-based PDU addresses per Modbus table; 32-bit values sit on even
addresses; values are scaled integers (engineering value = raw x scale). Published
addresses never move: add points in free space and bump CONTRACT_VERSION.

CANopen: every point is one object in the manufacturer area, index = table base + address
(holding 0x2000, input 0x2100, coil 0x2200, discrete input 0x2300), subindex 0, carrying the
same raw integer as the Modbus registers; bitmaps are OCTET_STRINGs (byte 0 bit 0 = cell 1),
u16 arrays OCTET_STRINGs of little-endian u16 entries. A point past address 255 of its table
(where the next table's base begins) names its own index from 0x2400 on.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import IntEnum

from core.contract.vocabulary import ALARMS, Command, CommandResult, State
from core.tray import MAX_CELLS, MAX_COLS, MAX_ROWS

CONTRACT_VERSION = 5  # 2: replant_mask; 3: cull order, PLC clock and cycle times, last_job_id; 4: cell_supply_cell; 5: power_ups
WORD_ORDER_PROBE = 0x12345678  # input registers 0-1: 0x1234 then 0x5678 when the word order is "big"
WORD_ORDERS = ("big", "little")
TABLES = ("coil", "discrete_input", "input_register", "holding_register")
TYPES = ("bool", "u16", "i16", "u32", "i32", "bitmap", "u16_array")
BITMAP_REGISTERS = MAX_CELLS // 16
ARRAY_REGISTERS = MAX_CELLS  # u16 arrays: one register per cell (or per list entry)
MAX_STROKE_MM = 5000.0  # the configuration's largest stroke: jog distances beyond it are never valid

# Modbus per-request limits (Modbus application protocol v1.1b3, 6.3 / 6.12 / 6.1 / 6.11)
MAX_READ_REGISTERS = 125
MAX_WRITE_REGISTERS = 123
MAX_READ_BITS = 2000
MAX_WRITE_BITS = 1968

CANOPEN_BASE = {"holding_register": 0x2000, "input_register": 0x2100, "coil": 0x2200, "discrete_input": 0x2300}
CANOPEN_TYPE = {"bool": 0x0001, "i16": 0x0003, "i32": 0x0004, "u16": 0x0006, "u32": 0x0007, "bitmap": 0x000A,
                "u16_array": 0x000A}
_TYPE_RANGE = {"bool": (0, 1), "u16": (0, 0xFFFF), "i16": (-0x8000, 0x7FFF), "u32": (0, 0xFFFFFFFF), "i32": (-0x80000000, 0x7FFFFFFF)}


class Axis(IntEnum):
    """Values of `jog_axis`."""

    X = 0
    Y = 1
    Z = 2


@dataclass(frozen=True)
class Point:
    """One named value on the bus. min/max are engineering units (raw x scale); None = the type's range."""

    name: str
    table: str
    address: int
    type: str
    scale: float = 1
    unit: str = ""
    min: float | None = None
    max: float | None = None
    doc: str = ""
    pdo: str | None = None  # "TPDO1".."TPDO4" or "RPDO1": carried in that PDO, in map order
    enum: str | None = None  # vocabulary table whose codes this point carries
    constant: int | None = None  # a fixed raw value (the word-order probe, the contract version)
    count: int = field(default=0)  # registers (1 or 2) or bits (1); bitmaps: BITMAP_REGISTERS; arrays: ARRAY_REGISTERS
    canopen: int | None = None  # own CANopen index (points past address 255); None: table base + address
    quantity: str = ""  # engineering name with its unit, as host and PLC call the value (x_speed_mm_s); "" = the name

    def __post_init__(self) -> None:
        if self.table not in TABLES or self.type not in TYPES:
            raise ValueError(f"point {self.name}: bad table {self.table!r} or type {self.type!r}")
        if not self.count:
            count = {"u32": 2, "i32": 2, "bitmap": BITMAP_REGISTERS, "u16_array": ARRAY_REGISTERS}.get(self.type, 1)
            object.__setattr__(self, "count", count)
        if self.is_bit != (self.type == "bool"):
            raise ValueError(f"point {self.name}: bool points live in the bit tables and only there")
        if self.count == 2 and self.address % 2:
            raise ValueError(f"point {self.name}: 32-bit values sit on even addresses")

    @property
    def engineering_name(self) -> str:
        """The value's name in engineering units on both sides of the bus (the runtime's parameter, the host's key)."""
        return self.quantity or self.name

    @property
    def is_array(self) -> bool:
        """A u16 array: one register per entry; its min/max bound each entry."""
        return self.type == "u16_array"

    @property
    def is_bit(self) -> bool:
        return self.table in ("coil", "discrete_input")

    @property
    def access(self) -> str:
        return "rw" if self.table in ("coil", "holding_register") else "r"

    @property
    def writable(self) -> bool:
        return self.access != "r"

    @property
    def end(self) -> int:
        """One past the last address."""
        return self.address + self.count

    @property
    def reference(self) -> int:
        """The 1-based reference of PLC manuals: 00001 coil, 10001 discrete input, 30001 input, 40001 holding."""
        return {"coil": 1, "discrete_input": 10001, "input_register": 30001, "holding_register": 40001}[self.table] + self.address

    @property
    def canopen_index(self) -> int:
        return self.canopen if self.canopen is not None else CANOPEN_BASE[self.table] + self.address

    @property
    def raw_range(self) -> tuple[int, int] | None:
        """Smallest and largest raw value accepted (None for bitmaps, whose limit is the tray; an array's entries)."""
        if self.type == "bitmap":
            return None
        low, high = _TYPE_RANGE["u16" if self.is_array else self.type]
        if self.min is not None:
            low = max(low, round(self.min / self.scale))
        if self.max is not None:
            high = min(high, round(self.max / self.scale))
        return low, high

    def to_raw(self, value: float) -> int:
        return round(value / self.scale)

    def from_raw(self, raw: int) -> float | int:
        if self.scale == 1:
            return int(raw)
        return raw * self.scale


def _h(name, address, type_, **kw) -> Point:
    return Point(name, "holding_register", address, type_, **kw)


def _i(name, address, type_, **kw) -> Point:
    return Point(name, "input_register", address, type_, **kw)


def _speed(name: str, address: int, axis: str) -> Point:
    return _h(name, address, "u16", scale=0.1, unit="mm/s", min=1, max=3000, quantity=f"{name}_mm_s",
              doc=f"{axis} cruise speed while the jaw carries a seedling (also capped by the axis' configured max_speed_mm_s)")


def _cell_bitmap(name: str, address: int, what: str) -> Point:
    return _i(name, address, "bitmap", doc=f"one bit per cell, row-major, bit 0 of the first register = cell (1,1): {what}")


POINTS: tuple[Point, ...] = (
    # ---- holding registers: what the host writes -------------------------------------------
    _h("command", 0, "u16", min=0, max=max(Command), enum="commands", pdo="RPDO1",
       doc="command to execute; held until command_seq changes"),
    _h("command_seq", 1, "u16", pdo="RPDO1",
       doc="write a new value (e.g. previous + 1) to execute `command`; the PLC echoes it in command_ack_seq"),
    _h("host_heartbeat", 2, "u16", pdo="RPDO1",
       doc="the host changes this at least every bus.host_heartbeat_timeout_s; otherwise alarm HOST_WATCHDOG"),
    _h("jog_axis", 3, "u16", min=0, max=2, enum="axes", doc="axis for the JOG command: 0 X, 1 Y, 2 Z"),
    _h("job_id", 4, "u32", min=1, doc="the host's id of the staged job (1 .. 2^32-1); echoed in job_id_active"),
    _h("tray_rows", 6, "u16", min=1, max=MAX_ROWS, doc="rows of the staged tray"),
    _h("tray_cols", 7, "u16", min=1, max=MAX_COLS, doc="columns of the staged tray"),
    _h("jog_distance", 8, "i32", scale=0.01, unit="mm", min=-MAX_STROKE_MM, max=MAX_STROKE_MM, quantity="jog_distance_mm",
       doc="relative move of the JOG command; must stay inside the stroke"),
    _speed("x_speed", 10, "X"),
    _speed("y_speed", 11, "Y"),
    _speed("z_speed", 12, "Z"),
    _h("picking_depth", 13, "u16", scale=0.1, unit="mm", min=5, max=100, quantity="picking_depth_mm",
       doc="jaw insertion below the cell top"),
    _h("safe_height", 14, "u16", scale=0.1, unit="mm", min=0, max=300, quantity="safe_height_mm",
       doc="jaw tip clearance above the tray tops for XY travel"),
    _h("substrate_moisture", 15, "u16", scale=0.1, unit="%", min=0, max=100, quantity="substrate_moisture_pct",
       doc="substrate water content (pick model)"),
    _h("cull_order_length", 16, "u16", min=0, max=MAX_CELLS,
       doc="cells of cull_order to use: writing it commits the order, whose first cull_order_length entries must be "
           "the cull_mask's cells, each once (03 otherwise); 0 = row-major (the paper's order). Writing cull_mask "
           "sets it to 0, so write it after cull_mask; refuses writes (06) while a job is in hand"),
    _h("cull_mask", 32, "bitmap",
       doc="cells to cull and replant: one bit per cell, row-major, bit 0 of the first register = cell (1,1); "
           "bits past rows x cols are refused (03); job_id, tray_rows, tray_cols and cull_mask refuse writes (06) "
           "while a job is in hand"),
    _h("replant_mask", 96, "bitmap",
       doc="cells of cull_mask to replant WITHOUT a cull, because their plug is known gone (a replant lost on the way "
           "left the cavity empty; the host retries it): the cycle starts at the supply. Writing cull_mask clears it, "
           "so write it after cull_mask; bits outside cull_mask make START_JOB refuse the job (INVALID_JOB); refuses "
           "writes (06) while a job is in hand"),
    _h("cull_order", 256, "u16_array", min=0, max=MAX_CELLS - 1, canopen=0x2400,
       doc="the job's cells in the order to work them: one row-major cell index (0-based, as the bitmaps) per "
           "register; longer than one request: write it in several (at most 123 registers each), then "
           "cull_order_length, which checks and commits it; entries past the length are ignored; refuses writes "
           "(06) while a job is in hand"),
    # ---- input registers: what the PLC reports ---------------------------------------------
    _i("word_order_probe", 0, "u32", constant=WORD_ORDER_PROBE,
       doc="always 0x12345678: reads 0x1234, 0x5678 when high word first (big), 0x5678, 0x1234 when low word first"),
    _i("contract_version", 2, "u16", constant=CONTRACT_VERSION, doc="version of this point map"),
    _i("state", 3, "u16", enum="states", pdo="TPDO1", doc="machine state"),
    _i("alarm_code", 4, "u16", enum="alarms", pdo="TPDO1", doc="active alarm (0 none)"),
    _i("command_ack_seq", 5, "u16", pdo="TPDO1", doc="command_seq of the last command handled (accepted or refused)"),
    _i("command_result", 6, "u16", enum="results", pdo="TPDO1", doc="result of that command"),
    _i("plc_heartbeat", 7, "u16", pdo="TPDO2", doc="changes every scan; stalled = PLC stopped"),
    _i("job_id_active", 8, "u32", pdo="TPDO2",
       doc="job_id of the job in hand; 0 once it has ended (or before the first): the counters and cell bitmaps "
           "then stay those of the last job until the next START_JOB is accepted"),
    _i("cells_done", 10, "u16", pdo="TPDO2",
       doc="cells of the job worked so far; always replanted_ok + cull_failed + replant_failed"),
    _i("culled_ok", 11, "u16", doc="plugs lifted out of their cells (the closed jaw felt them)"),
    _i("cull_failed", 12, "u16", doc="cells whose plug could not be pulled (left as they were, not replanted)"),
    _i("replanted_ok", 13, "u16", doc="cells culled and replanted with a seedling from the supply tray"),
    _i("replant_failed", 14, "u16",
       doc="cells culled whose replant was lost on the way (the cell is empty); a seedling that falls over after "
           "planting looks planted to the PLC, the host's re-image finds it"),
    _i("supply_remaining", 15, "u16", doc="seedlings left in the supply tray"),
    _i("x_pos", 16, "i32", scale=0.01, unit="mm", pdo="TPDO3", quantity="x_mm", doc="X position"),
    _i("y_pos", 18, "i32", scale=0.01, unit="mm", pdo="TPDO3", quantity="y_mm", doc="Y position"),
    _i("z_pos", 20, "i32", scale=0.01, unit="mm", pdo="TPDO4", quantity="z_mm", doc="Z position (down from home)"),
    _i("capture_seq", 22, "u16", pdo="TPDO4",
       doc="camera trigger: +1 each time a tray reaches the camera station (sensor 1); take a picture when it changes"),
    _i("station_capture_seq", 23, "u16", pdo="TPDO4",
       doc="capture_seq of the tray now at the work station (0 none): send the job classified from that picture"),
    _i("plc_time_ms", 24, "u32", unit="ms",
       doc="the PLC's clock: milliseconds since power-up (scans x scan time; at any emulator speed factor the "
           "emulated time); wraps after 49.7 days, take differences modulo 2^32"),
    _i("last_job_id", 26, "u32",
       doc="job_id of the job the counters, cell bitmaps, job_time_ms and cell_cycle_ms show: the job in hand, "
           "or once job_id_active is back to 0 the last job that ran (0 before the first)"),
    _i("job_time_ms", 28, "u32", unit="ms",
       doc="PLC time the job of last_job_id took from its START_JOB to its end (waits for the operator included); "
           "counting while it runs, then held"),
    _i("power_ups", 30, "u16",
       doc="the PLC's power-ups, +1 at every boot (kept in retained memory, wraps): a change means the PLC rebooted "
           "and lost its runtime memory (state, staged job, job and ledgers, parameters, homing); the supply count "
           "and capture_seq are retained"),
    _cell_bitmap("cell_done_mask", 64, "cells of the job worked so far"),
    _cell_bitmap("cell_cull_failed_mask", 128, "cells whose plug could not be pulled"),
    _cell_bitmap("cell_replant_failed_mask", 192, "cells whose replant was lost on the way (left empty)"),
    _i("cell_cycle_ms", 256, "u16_array", unit="ms", canopen=0x2500,
       doc="per cell (register = cell index) of the job of last_job_id: PLC time of its cycle (cull, discard, "
           "replant: the sum of its steps, waits excluded; 65535 = that or longer); 0 for a cell not worked. A "
           "value grows while its cell is worked (the release after a failed grip comes after the cell's result): "
           "it is final once the next cell has started or the job has ended"),
    _i("cell_supply_cell", 1280, "u16_array", canopen=0x2600,
       doc="per cell (register = cell index) of the job of last_job_id: 1 + the supply tray's cell index (row-major, "
           "0-based as the bitmaps) of the seedling the cell was last given (the PLC chooses it by cull.supply_order: "
           "the next row-major cell or the quickest to fetch and carry); 0 for a cell that got none"),
    # ---- coils and discrete inputs ---------------------------------------------------------------
    Point("estop", "coil", 0, "bool", doc="software e-stop: 1 stops everything at once (as the mushroom button); "
                                          "0 releases it, then RESET_ALARM and HOME"),
    Point("sensor1", "discrete_input", 0, "bool", doc="camera-station beam blocked by a tray"),
    Point("sensor2", "discrete_input", 1, "bool", doc="work-station beam blocked by a tray"),
    Point("estop_input", "discrete_input", 2, "bool", doc="e-stop button pressed (the hardware input)"),
    Point("x_home", "discrete_input", 3, "bool", doc="X home switch"),
    Point("y_home", "discrete_input", 4, "bool", doc="Y home switch"),
    Point("z_home", "discrete_input", 5, "bool", doc="Z home switch"),
    Point("jaw_gripping", "discrete_input", 6, "bool", doc="closed jaw holds a plug"),
    Point("supply_present", "discrete_input", 7, "bool", doc="a supply tray sits on the supply table"),
    Point("belt_moving", "discrete_input", 8, "bool", doc="conveyor belt running"),
)

BY_NAME: dict[str, Point] = {p.name: p for p in POINTS}
# The PLC's working parameters: set by the host between jobs, read back in force; jog_* are the JOG command's
# arguments (also parameters on the PLC, never part of the host's settings).
PARAMETER_POINTS: tuple[Point, ...] = tuple(BY_NAME[n] for n in (
    "x_speed", "y_speed", "z_speed", "picking_depth", "safe_height", "substrate_moisture", "jog_axis", "jog_distance"))
SETTING_POINTS: tuple[Point, ...] = tuple(p for p in PARAMETER_POINTS if not p.name.startswith("jog_"))

# PDO layout (CANopen): the points of each PDO in map order, with the event timer of the TPDOs.
TPDO_EVENT_TIMER_MS = 50
PDOS: dict[str, tuple[Point, ...]] = {
    pdo: tuple(p for p in POINTS if p.pdo == pdo) for pdo in ("TPDO1", "TPDO2", "TPDO3", "TPDO4", "RPDO1")
}
HOST_NODE_ID = 0x7F  # the host master's own node id: its NMT heartbeat is consumed by the PLC


def point(name: str) -> Point:
    try:
        return BY_NAME[name]
    except KeyError:
        raise KeyError(f"no point named {name!r}") from None


_BY_TABLE: dict[str, tuple[Point, ...]] = {t: tuple(sorted((p for p in POINTS if p.table == t), key=lambda p: p.address))
                                           for t in TABLES}
_TABLE_SIZE = {t: max(p.end for p in pts) for t, pts in _BY_TABLE.items()}


def points_in(table: str) -> list[Point]:
    return list(_BY_TABLE[table])


def table_size(table: str) -> int:
    """One past the highest mapped address of a table."""
    return _TABLE_SIZE[table]


def points_at(table: str, address: int, count: int) -> list[Point]:
    """Points overlapping [address, address + count); unmapped gaps are simply not in the list."""
    return [p for p in _BY_TABLE[table] if p.address < address + count and address < p.end]


# ---- encoding: one place for word order and bitmaps, used by servers and clients -------------


def raw_to_registers(point: Point, raw: int, word_order: str = "big") -> list[int]:
    """A scalar's raw value as it appears in its register(s)."""
    if point.count == 1:
        return [raw & 0xFFFF]
    value = raw & 0xFFFFFFFF
    words = [value >> 16, value & 0xFFFF]
    return words if word_order == "big" else words[::-1]


def registers_to_raw(point: Point, registers: list[int], word_order: str = "big") -> int:
    if point.count == 1:
        raw = registers[0] & 0xFFFF
        return raw - 0x10000 if point.type == "i16" and raw & 0x8000 else raw
    high, low = (registers[0], registers[1]) if word_order == "big" else (registers[1], registers[0])
    raw = (high & 0xFFFF) << 16 | (low & 0xFFFF)
    return raw - 0x100000000 if point.type == "i32" and raw & 0x80000000 else raw


def cells_to_registers(cells: Iterable[int], count: int = BITMAP_REGISTERS) -> list[int]:
    """Row-major cell indices -> bitmap registers (bit 0 of register 0 = cell index 0)."""
    registers = [0] * count
    for index in cells:
        if not 0 <= index < count * 16:
            raise ValueError(f"cell index {index} does not fit a {count}-register bitmap")
        registers[index // 16] |= 1 << (index % 16)
    return registers


def registers_to_cells(registers: Iterable[int], first_index: int = 0) -> frozenset[int]:
    cells = set()
    for offset, word in enumerate(registers):
        for bit in range(16):
            if word >> bit & 1:
                cells.add(first_index + offset * 16 + bit)
    return frozenset(cells)


def cells_to_bytes(cells: Iterable[int], size: int = BITMAP_REGISTERS * 2) -> bytes:
    """The CANopen OCTET_STRING form: byte k bit b = cell 8k + b (the registers' bytes, low byte first)."""
    data = bytearray(size)
    for index in cells:
        if not 0 <= index < size * 8:
            raise ValueError(f"cell index {index} does not fit a {size}-byte bitmap")
        data[index // 8] |= 1 << (index % 8)
    return bytes(data)


def bytes_to_cells(data: bytes) -> frozenset[int]:
    return frozenset(k * 8 + b for k, byte in enumerate(data) for b in range(8) if byte >> b & 1)


def array_to_bytes(entries: Iterable[int]) -> bytes:
    """A u16 array's CANopen OCTET_STRING form: entry k in bytes 2k, 2k + 1, low byte first."""
    entries = list(entries)
    return struct.pack(f"<{len(entries)}H", *entries)


def bytes_to_array(data: bytes) -> tuple[int, ...]:
    """Entries 0 .. len/2 - 1 of a u16 array; ValueError for an odd number of bytes."""
    if len(data) % 2:
        raise ValueError(f"{len(data)} bytes: a u16 array takes 2 bytes per entry")
    return struct.unpack(f"<{len(data) // 2}H", bytes(data))


# ---- the published contract ----------------------------------------------------------------


def _codes(enum_type) -> dict[str, int]:
    return {member.name: int(member) for member in enum_type}


def contract(word_order: str = "big", unit_id: int = 1) -> dict:
    """What `cullreplant protocol --json` prints; integrators' scripts read these keys."""
    return {
        "version": CONTRACT_VERSION,
        "word_order": word_order,
        "unit_id": unit_id,
        "points": [
            {
                "name": p.name,
                "table": p.table,
                "address": p.address,
                "reference": p.reference,
                "type": p.type,
                "count": p.count,
                "scale": p.scale,
                "unit": p.unit,
                "min": _limit(p, 0),
                "max": _limit(p, 1),
                "access": p.access,
                "canopen": {"index": p.canopen_index, "subindex": 0, "pdo": p.pdo},
                "doc": p.doc,
                **({"constant": p.constant} if p.constant is not None else {}),
            }
            for p in POINTS
        ],
        "commands": {name.lower(): code for name, code in _codes(Command).items()},
        "states": _codes(State),
        "results": _codes(CommandResult),
        "alarms": {str(a.code): {"name": a.name, "text": a.text, "device": a.device, "clear": a.clear} for a in ALARMS},
        "axes": _codes(Axis),
        "limits": {"max_cells": MAX_CELLS, "max_rows": MAX_ROWS, "max_cols": MAX_COLS},
    }


def _limit(p: Point, which: int) -> float | int | None:
    raw = p.raw_range
    if raw is None:
        return None
    value = p.from_raw(raw[which])
    return round(value, 6) if isinstance(value, float) else value
