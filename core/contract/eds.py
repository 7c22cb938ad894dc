"""The CANopen object dictionary and its EDS file, both built from the point map.

The emulator's slave and the host's master load `object_dictionary()` directly; the EDS file
(core/contract/cullreplant.eds, exported with canopen's own writer) is for integrators'
tools. A test regenerates it and fails if the checked-in copy drifts from the map.
"""

from __future__ import annotations

import io
import struct
from pathlib import Path

from canopen import objectdictionary as od_mod
from canopen.objectdictionary import ObjectDictionary, ODArray, ODRecord, ODVariable
from canopen.objectdictionary.eds import export_eds

from core.contract.points import (
    CANOPEN_TYPE,
    CONTRACT_VERSION,
    PDOS,
    POINTS,
    TPDO_EVENT_TIMER_MS,
    Point,
    array_to_bytes,
    bytes_to_array,
    bytes_to_cells,
    cells_to_bytes,
)

EDS_PATH = Path(__file__).with_name("cullreplant.eds")
HEARTBEAT_PRODUCER_MS = 100
HOST_HEARTBEAT_CONSUMER_MS = 1000  # the PLC's limit on silence from the host master (node 0x7F)
TPDO_COB_BASE = (0x180, 0x280, 0x380, 0x480)
RPDO_COB_BASE = (0x200,)
FILE_INFO = {
    "FileName": "cullreplant.eds",
    "FileVersion": CONTRACT_VERSION,
    "FileRevision": 0,
    "EdsVersion": "4.0",
    "Description": "cullreplant gantry cell: cull and replant controller",
    "CreationDate": "01-01-2025",
    "CreationTime": "12:00AM",
    "ModificationDate": "01-01-2025",
    "ModificationTime": "12:00AM",
    "CreatedBy": "cullreplant protocol --eds",
}


def _var(name: str, index: int, subindex: int, data_type: int, access: str, default, *, mappable=False) -> ODVariable:
    var = ODVariable(name, index, subindex)
    var.data_type = data_type
    var.access_type = access
    if isinstance(default, str):
        var.default_raw = default
        var.default = default
    else:
        var.default = default
    var.pdo_mappable = mappable
    return var


def _record(name: str, index: int, members: list[tuple[str, int, str, object]]) -> ODRecord:
    record = ODRecord(name, index)
    record.add_member(_var("Highest sub-index supported", index, 0, od_mod.UNSIGNED8, "const", len(members)))
    for sub, (member, data_type, access, default) in enumerate(members, start=1):
        record.add_member(_var(member, index, sub, data_type, access, default))
    return record


def _point_object(p: Point) -> ODVariable:
    access = "rw" if p.writable else "ro"
    octets = p.type == "bitmap" or p.is_array
    default = b"" if octets else (p.constant or 0)
    var = _var(p.name, p.canopen_index, 0, CANOPEN_TYPE[p.type], access, default, mappable=p.pdo is not None)
    raw = p.raw_range
    if raw is not None and not octets and p.writable and raw != _full_range(p):
        var.min, var.max = raw
    var.description = p.doc
    if p.scale != 1:
        var.factor = p.scale
    var.unit = p.unit
    return var


def _full_range(p: Point) -> tuple[int, int]:
    bits = 16 if p.count == 1 else 32
    if p.type == "bool":
        return (0, 1)
    if p.type.startswith("i"):
        return (-(1 << (bits - 1)), (1 << (bits - 1)) - 1)
    return (0, (1 << bits) - 1)


def _pdo_objects(dictionary: ObjectDictionary) -> None:
    u8, u16, u32 = od_mod.UNSIGNED8, od_mod.UNSIGNED16, od_mod.UNSIGNED32
    tpdos = [name for name in PDOS if name.startswith("TPDO")]
    for n, name in enumerate(tpdos):
        dictionary.add_object(_record(f"TPDO{n + 1} communication parameter", 0x1800 + n, [
            ("COB-ID", u32, "rw", f"$NODEID+0x{TPDO_COB_BASE[n]:X}"),
            ("Transmission type", u8, "rw", 0xFE),
            ("Inhibit time", u16, "rw", 0),
            ("Reserved", u8, "rw", 0),
            ("Event timer", u16, "rw", TPDO_EVENT_TIMER_MS),
        ]))
        dictionary.add_object(_mapping(f"TPDO{n + 1} mapping parameter", 0x1A00 + n, PDOS[name]))
    dictionary.add_object(_record("RPDO1 communication parameter", 0x1400, [
        ("COB-ID", u32, "rw", f"$NODEID+0x{RPDO_COB_BASE[0]:X}"),
        ("Transmission type", u8, "rw", 0xFE),
    ]))
    dictionary.add_object(_mapping("RPDO1 mapping parameter", 0x1600, PDOS["RPDO1"]))


def _mapping(name: str, index: int, points: tuple[Point, ...]) -> ODRecord:
    members = [(f"Mapped object {k + 1}", od_mod.UNSIGNED32, "rw", pdo_map_entry(p)) for k, p in enumerate(points)]
    return _record(name, index, members)


def pdo_map_entry(p: Point) -> int:
    return p.canopen_index << 16 | 0 << 8 | (16 if p.count == 1 else 32)


def object_dictionary() -> ObjectDictionary:
    """The slave's object dictionary: communication area, then one object per point."""
    u8, u16, u32 = od_mod.UNSIGNED8, od_mod.UNSIGNED16, od_mod.UNSIGNED32
    d = ObjectDictionary()
    d.device_information.vendor_name = "cullreplant"
    d.device_information.product_name = "cullreplant cell controller"
    d.device_information.revision_number = CONTRACT_VERSION
    d.device_information.nr_of_RXPDO = 1
    d.device_information.nr_of_TXPDO = 4
    d.device_information.simple_boot_up_slave = True
    d.device_information.allowed_baudrates = {125e3, 250e3, 500e3, 1000e3}
    d.comments = "Generated from core/contract/points.py; do not edit. See docs/protocol.md."
    d.add_object(_var("Device type", 0x1000, 0, u32, "ro", 0))
    d.add_object(_var("Error register", 0x1001, 0, u8, "ro", 0, mappable=True))
    d.add_object(_var("COB-ID EMCY", 0x1014, 0, u32, "ro", "$NODEID+0x80"))
    consumer = ODArray("Consumer heartbeat time", 0x1016)
    consumer.add_member(_var("Highest sub-index supported", 0x1016, 0, u8, "const", 1))
    consumer.add_member(_var("Consumer heartbeat time 1", 0x1016, 1, u32, "rw", 0x7F << 16 | HOST_HEARTBEAT_CONSUMER_MS))
    d.add_object(consumer)
    d.add_object(_var("Producer heartbeat time", 0x1017, 0, u16, "rw", HEARTBEAT_PRODUCER_MS))
    d.add_object(_record("Identity object", 0x1018, [
        ("Vendor-ID", u32, "ro", 0),
        ("Product code", u32, "ro", 0),
        ("Revision number", u32, "ro", CONTRACT_VERSION),
        ("Serial number", u32, "ro", 0),
    ]))
    d.add_object(_record("SDO server parameter", 0x1200, [
        ("COB-ID client to server", u32, "ro", "$NODEID+0x600"),
        ("COB-ID server to client", u32, "ro", "$NODEID+0x580"),
    ]))
    _pdo_objects(d)
    for p in POINTS:
        d.add_object(_point_object(p))
    return d


def render_eds() -> str:
    buffer = io.StringIO()
    export_eds(object_dictionary(), buffer, file_info=dict(FILE_INFO))
    return buffer.getvalue()


# EMCY codes the slave sends (CiA 301 error codes; manufacturer bytes: alarm code u16 LE, state u16 LE)
EMCY_NO_ERROR = 0x0000  # sent when the alarm is cleared
EMCY_ESTOP = 0x9000  # external error: e-stop
EMCY_ALARM_BASE = 0xFF00  # device specific: 0xFF00 + alarm code

# SDO abort codes for refused writes (CiA 301)
SDO_ABORT = {
    "illegal_address": 0x06010002,  # attempt to write a read-only object
    "no_object": 0x06020000,
    "too_high": 0x06090031,
    "too_low": 0x06090032,
    "illegal_value": 0x06090030,  # invalid value for parameter (bits past the tray, job spec)
    "busy": 0x08000022,  # data cannot be transferred because of the present device state
    "length": 0x06070010,
}


# ---- values on CAN: little-endian raw integers, bitmaps as OCTET_STRINGs (both sides use these) -----------
_STRUCT = {"u16": "H", "i16": "h", "u32": "I", "i32": "i", "bool": "B"}


def pdo_struct(points) -> struct.Struct:
    """The byte layout of a PDO carrying these points in this order."""
    return struct.Struct("<" + "".join(_STRUCT[p.type] for p in points))


def encode_value(p: Point, raw) -> bytes:
    """A bitmap in full; an array's entries as given (a prefix writes entries 0 .. n-1)."""
    if p.type == "bitmap":
        return cells_to_bytes(raw, p.count * 2)
    if p.is_array:
        return array_to_bytes(raw)
    return struct.pack("<" + _STRUCT[p.type], int(raw))


def decode_value(p: Point, data: bytes):
    """Raw value from an SDO's bytes; ValueError when the length does not fit the point."""
    if p.type == "bitmap":
        if len(data) > p.count * 2:
            raise ValueError(f"{p.name}: {len(data)} bytes, at most {p.count * 2}")
        return bytes_to_cells(data)
    if p.is_array:
        if len(data) > p.count * 2:
            raise ValueError(f"{p.name}: {len(data)} bytes, at most {p.count * 2}")
        return bytes_to_array(data)
    size = struct.calcsize(_STRUCT[p.type])
    if len(data) != size:
        raise ValueError(f"{p.name}: {len(data)} bytes, expected {size}")
    return struct.unpack("<" + _STRUCT[p.type], data)[0]


def pdo_values(points, values) -> tuple:
    """Raw values ready for pdo_struct().pack (signed stay signed, unsigned wrap to their width)."""
    out = []
    for p in points:
        raw = int(values[p.name])
        out.append(raw if p.type.startswith("i") else raw & (0xFFFF if p.count == 1 else 0xFFFFFFFF))
    return tuple(out)
