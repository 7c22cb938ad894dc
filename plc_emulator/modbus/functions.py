"""The Modbus function codes the PLC serves, as the specification's tables: request PDU in, response PDU out.

Modbus Application Protocol v1.1b3 (sections 6.1-6.21, 7) decides every answer here, in the
spec's own order of checks: an unserved function code is 01; a request whose length, quantity,
byte count or FC05 value is not what the function allows is 03 and nothing is written; an
address range outside the table (reads: past the table's end; writes: onto any register that
is not a writable point) is 02; then the register bank (the PLC binding) decides, with its own
02/03/06 refusals, and anything else it raises is 04. The transports (tcp.py, rtu.py) only
frame these PDUs.

pymodbus' server decoded FC05's value as a boolean, answered bad quantities as `80 01` and
unknown codes with 04 or with serial diagnostics we do not have; this table is small enough
to be exact. The quantity limits and the identification objects come from core.contract.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from core.contract import modbus_device
from core.contract.modbus_device import MAX_READ_WRITE_REGISTERS
from core.contract.points import table_size
from plc_emulator.binding import Refusal

log = logging.getLogger(__name__)

ILLEGAL_FUNCTION, ILLEGAL_ADDRESS, ILLEGAL_VALUE, DEVICE_FAILURE, DEVICE_BUSY = 0x01, 0x02, 0x03, 0x04, 0x06
GATEWAY_TARGET_NO_RESPONSE = 0x0B
REFUSAL_CODE = {"illegal_address": ILLEGAL_ADDRESS, "illegal_value": ILLEGAL_VALUE, "busy": DEVICE_BUSY}
COIL_ON, COIL_OFF = 0xFF00, 0x0000
MEI_DEVICE_ID = 0x0E


class RegisterBank(Protocol):
    """What the servers serve: registers (or 0/1 bits) per table; write raises binding.Refusal (kind 02/03/06)."""

    def read(self, table: str, address: int, count: int) -> list[int]: ...

    def write(self, table: str, address: int, values: list[int]) -> None: ...


class ModbusError(Exception):
    """A Modbus exception code to answer with (the name keeps clear of the builtin)."""

    def __init__(self, code: int, why: str) -> None:
        super().__init__(why)
        self.code = code


@dataclass(frozen=True)
class Function:
    code: int
    name: str
    table: str | None
    serve: Callable[[Function, bytes, RegisterBank], bytes]
    max_quantity: int = 0
    broadcast: bool = False  # a write: executed (without reply) when sent to RTU unit 0


def exception_pdu(function_code: int, code: int) -> bytes:
    return bytes([(function_code | 0x80) & 0xFF, code])


def _require(ok: bool, code: int, why: str) -> None:
    if not ok:
        raise ModbusError(code, why)


def _quantity(f: Function, quantity: int, limit: int) -> None:
    _require(1 <= quantity <= limit, ILLEGAL_VALUE, f"{f.name}: quantity {quantity} outside 1..{limit}")


def _in_table(table: str, address: int, count: int) -> None:
    size = table_size(table)
    _require(address + count <= size, ILLEGAL_ADDRESS, f"{table} {address}+{count} ends past the table (0..{size - 1})")


def _length(f: Function, pdu: bytes, expected: int) -> None:
    _require(len(pdu) == expected, ILLEGAL_VALUE, f"{f.name}: request of {len(pdu)} bytes, expected {expected}")


def _pack_bits(bits: list[int]) -> bytes:
    out = bytearray((len(bits) + 7) // 8)
    for k, bit in enumerate(bits):
        if bit:
            out[k // 8] |= 1 << (k % 8)
    return bytes(out)


def _unpack_bits(data: bytes, count: int) -> list[int]:
    return [data[k // 8] >> (k % 8) & 1 for k in range(count)]


def _registers(words: list[int]) -> bytes:
    return bytes([2 * len(words)]) + struct.pack(f">{len(words)}H", *words)


def _read(f: Function, pdu: bytes, bank: RegisterBank) -> bytes:
    _length(f, pdu, 5)
    address, quantity = struct.unpack_from(">HH", pdu, 1)
    _quantity(f, quantity, f.max_quantity)
    _in_table(f.table, address, quantity)
    values = bank.read(f.table, address, quantity)
    if f.table in ("coil", "discrete_input"):
        data = _pack_bits(values)
        return bytes([f.code, len(data)]) + data
    return bytes([f.code]) + _registers(values)


def _write_coil(f: Function, pdu: bytes, bank: RegisterBank) -> bytes:
    _length(f, pdu, 5)
    address, value = struct.unpack_from(">HH", pdu, 1)
    _require(value in (COIL_ON, COIL_OFF), ILLEGAL_VALUE, f"{f.name}: value 0x{value:04X} is neither 0xFF00 nor 0x0000")
    bank.write(f.table, address, [int(value == COIL_ON)])
    return pdu


def _write_register(f: Function, pdu: bytes, bank: RegisterBank) -> bytes:
    _length(f, pdu, 5)
    address, value = struct.unpack_from(">HH", pdu, 1)
    bank.write(f.table, address, [value])
    return pdu


def _write_multiple(f: Function, pdu: bytes, bank: RegisterBank) -> bytes:
    _require(len(pdu) >= 6, ILLEGAL_VALUE, f"{f.name}: request of {len(pdu)} bytes is too short")
    address, quantity, byte_count = struct.unpack_from(">HHB", pdu, 1)
    _quantity(f, quantity, f.max_quantity)
    bits = f.table == "coil"
    expected = (quantity + 7) // 8 if bits else 2 * quantity
    _require(byte_count == expected, ILLEGAL_VALUE, f"{f.name}: byte count {byte_count} for {quantity}, expected {expected}")
    _length(f, pdu, 6 + byte_count)
    data = pdu[6:]
    values = _unpack_bits(data, quantity) if bits else list(struct.unpack(f">{quantity}H", data))
    bank.write(f.table, address, values)
    return pdu[:5]


def _read_write(f: Function, pdu: bytes, bank: RegisterBank) -> bytes:
    _require(len(pdu) >= 10, ILLEGAL_VALUE, f"{f.name}: request of {len(pdu)} bytes is too short")
    read_address, read_quantity, write_address, write_quantity, byte_count = struct.unpack_from(">HHHHB", pdu, 1)
    _quantity(f, read_quantity, f.max_quantity)
    _quantity(f, write_quantity, MAX_READ_WRITE_REGISTERS)
    _require(byte_count == 2 * write_quantity, ILLEGAL_VALUE, f"{f.name}: byte count {byte_count} for {write_quantity} registers")
    _length(f, pdu, 10 + byte_count)
    _in_table(f.table, read_address, read_quantity)  # checked before the write: a refused request writes nothing
    bank.write(f.table, write_address, list(struct.unpack(f">{write_quantity}H", pdu[10:])))
    return bytes([f.code]) + _registers(bank.read(f.table, read_address, read_quantity))


def _identify(f: Function, pdu: bytes, bank: RegisterBank) -> bytes:
    """Read Device Identification (6.21): stream access by category from an object id, or one object."""
    _require(len(pdu) >= 2 and pdu[1] == MEI_DEVICE_ID, ILLEGAL_FUNCTION, f"{f.name}: only MEI type 0x0E is served")
    _length(f, pdu, 4)
    read_code, object_id = pdu[2], pdu[3]
    _require(1 <= read_code <= 4, ILLEGAL_VALUE, f"{f.name}: read device id code {read_code} outside 1..4")
    objects = modbus_device.OBJECTS
    if read_code == 4:
        _require(object_id in objects, ILLEGAL_ADDRESS, f"{f.name}: no object 0x{object_id:02X}")
        ids = [object_id]
    else:
        last = {1: max(modbus_device.BASIC), 2: 0x7F, 3: 0xFF}[read_code]
        category = [i for i in sorted(objects) if i <= last]
        ids = [i for i in category if i >= object_id] if object_id in category else category  # unknown: from the start
    body = b"".join(bytes([i, len(objects[i][1])]) + objects[i][1].encode() for i in ids)
    return bytes([f.code, MEI_DEVICE_ID, read_code, modbus_device.CONFORMITY_LEVEL, 0x00, 0x00, len(ids)]) + body


SERVE = {0x01: _read, 0x02: _read, 0x03: _read, 0x04: _read, 0x05: _write_coil, 0x06: _write_register,
         0x0F: _write_multiple, 0x10: _write_multiple, 0x17: _read_write, 0x2B: _identify}
FUNCTIONS: dict[int, Function] = {code: Function(code, name.lower(), table, SERVE[code], limit, broadcast)
                                  for code, (name, table, limit, broadcast) in modbus_device.FUNCTIONS.items()}


def answer(pdu: bytes, bank: RegisterBank) -> bytes:
    """The response PDU to a request PDU: the function's reply, or its exception frame (fc | 0x80, code)."""
    if not pdu:
        raise ValueError("an empty PDU has no function code")
    function = FUNCTIONS.get(pdu[0])
    if function is None:
        return exception_pdu(pdu[0], ILLEGAL_FUNCTION)
    try:
        return function.serve(function, pdu, bank)
    except ModbusError as exc:
        return _refused(pdu, exc.code, exc)
    except Refusal as exc:  # the bank's: the map's or the machine's own checks
        return _refused(pdu, REFUSAL_CODE[exc.kind], exc)
    except Exception:  # a bug of the PLC program, not the request: the peer gets 04, the log the traceback
        log.exception("modbus fc%02X failed", pdu[0])
        return exception_pdu(pdu[0], DEVICE_FAILURE)


def _refused(pdu: bytes, code: int, why: Exception) -> bytes:
    log.info("modbus fc%02X refused (%02X): %s", pdu[0], code, why)
    return exception_pdu(pdu[0], code)


def rtu_request_length(frame: bytes) -> int | None:
    """Bytes of the RTU request frame (address ... CRC) that starts `frame`; None while too few bytes have come to
    tell; 0 for a function whose length we cannot know (the frame then ends with line silence)."""
    if len(frame) < 2:
        return None
    code = frame[1]
    if code in (0x01, 0x02, 0x03, 0x04, 0x05, 0x06):
        return 8
    if code in (0x0F, 0x10):
        return None if len(frame) < 7 else 9 + frame[6]
    if code == 0x17:
        return None if len(frame) < 11 else 13 + frame[10]
    if code == 0x2B:
        return None if len(frame) < 3 else 7 if frame[2] == MEI_DEVICE_ID else 0
    return 0
