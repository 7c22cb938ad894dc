"""Modbus TCP and RTU transports for PlcClient (pymodbus' synchronous clients).

Reads are grouped into as few requests as the map allows and retried after a timeout or a
lost connection (reconnecting with backoff); writes go out once, in the order given, with
contiguous points in one FC16 so `command` and `command_seq` travel together. A u16 array
(the cull order, the cycle times) is longer than one request: it is read and written in
consecutive requests of at most the protocol's limit.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping

from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.exceptions import ConnectionException, ModbusException, ModbusIOException
from pymodbus.framer import FramerType

from core.contract.points import (
    MAX_READ_REGISTERS,
    MAX_WRITE_REGISTERS,
    Point,
    cells_to_registers,
    point,
    raw_to_registers,
    registers_to_cells,
    registers_to_raw,
)
from host.bus.errors import BusRefused, BusTimeout, LinkLost
from host.links import Backoff

EXCEPTION_KIND = {1: "illegal_function", 2: "illegal_address", 3: "illegal_value", 4: "device_failure", 6: "busy",
                  0x0B: "gateway_no_response"}


def _spans(points: list[Point], limit: int) -> list[list[Point]]:
    """Points of one table in address order, grouped into requests of at most `limit` registers."""
    spans: list[list[Point]] = []
    for p in sorted(points, key=lambda p: p.address):
        if spans and p.end - spans[-1][0].address <= limit:
            spans[-1].append(p)
        else:
            spans.append([p])
    return spans


class ModbusIO:
    """PointIO over a pymodbus sync client."""

    def __init__(self, client, description: str, *, unit: int = 1, word_order: str = "big", retries: int = 2,
                 reconnect_max_s: float = 10.0):
        self.client = client
        self.description = description
        self.unit = unit
        self.word_order = word_order
        self.retries = retries
        self._backoff = Backoff(first_s=0.05, max_s=reconnect_max_s)
        self._next_connect_t = 0.0

    # ---- transport ------------------------------------------------------------------------
    def _ensure_connected(self) -> None:
        if self.client.connected:
            return
        now = time.monotonic()
        if now < self._next_connect_t:
            raise LinkLost(f"{self.description}: not connected (next attempt in {self._next_connect_t - now:.1f} s)")
        if not self.client.connect():
            self._next_connect_t = time.monotonic() + self._backoff.next_delay_s()
            raise LinkLost(f"{self.description}: cannot connect")
        self._backoff.reset()

    def _call(self, what: str, request, *, retry: bool):
        attempts = self.retries + 1 if retry else 1
        error: Exception | None = None
        for _ in range(attempts):
            try:
                self._ensure_connected()
                response = request()
            except LinkLost as exc:
                error = exc
                continue
            except (ConnectionException, ModbusIOException, ModbusException, OSError) as exc:
                self.client.close()
                error = BusTimeout(f"{self.description}: {what}: no answer ({exc})")
                continue
            if response.isError():
                code = getattr(response, "exception_code", 0)
                kind = EXCEPTION_KIND.get(code, f"exception_{code:02x}")
                raise BusRefused(f"{self.description}: {what} refused: exception {code:02X} ({kind})", code, kind)
            return response
        raise error

    # ---- PointIO --------------------------------------------------------------------------
    def read(self, names: Iterable[str]) -> dict[str, int | frozenset]:
        by_table: dict[str, list[Point]] = {}
        for name in names:
            p = point(name)
            by_table.setdefault(p.table, []).append(p)
        values: dict[str, int | frozenset] = {}
        for table, pts in by_table.items():
            limit = 2000 if pts[0].is_bit else MAX_READ_REGISTERS
            for span in _spans(pts, limit):
                first, count = span[0].address, span[-1].end - span[0].address
                words = self._read_table(table, first, count)
                for p in span:
                    values[p.name] = self._decode(p, words[p.address - first: p.end - first])
        return values

    def heartbeat_age_s(self) -> None:
        """Modbus has no heartbeat of its own: the client watches plc_heartbeat change instead."""
        return None

    def read_area(self, name: str, first: int, count: int) -> list[int]:
        """Entries first .. first + count - 1 of a u16 array, in as few requests as the limit allows."""
        p = point(name)
        if not p.is_array or first < 0 or count < 0 or first + count > p.count:
            raise ValueError(f"{name}: entries {first}+{count} are not part of a {p.count}-entry array")
        return self._read_table(p.table, p.address + first, count) if count else []

    def _read_table(self, table: str, address: int, count: int) -> list[int]:
        limit = 2000 if table in ("coil", "discrete_input") else MAX_READ_REGISTERS
        words: list[int] = []
        for start in range(address, address + count, limit):
            words += self._read_request(table, start, min(limit, address + count - start))
        return words

    def _read_request(self, table: str, address: int, count: int) -> list[int]:
        c, unit = self.client, self.unit
        method = {"coil": c.read_coils, "discrete_input": c.read_discrete_inputs,
                  "input_register": c.read_input_registers, "holding_register": c.read_holding_registers}[table]
        response = self._call(f"read {table} {address}+{count}", lambda: method(address, count=count, device_id=unit), retry=True)
        return [int(b) for b in response.bits[:count]] if table in ("coil", "discrete_input") else list(response.registers)

    def _decode(self, p: Point, words: list[int]) -> int | frozenset:
        if p.type == "bitmap":
            return registers_to_cells(words)
        if p.is_array:
            return tuple(words)
        if p.is_bit:
            return int(words[0])
        return registers_to_raw(p, words, self.word_order)

    def _encode(self, p: Point, raw) -> list[int]:
        if p.type == "bitmap":
            return cells_to_registers(raw, p.count)
        if p.is_array:
            return [int(v) for v in raw]  # entries 0 .. n-1; the PLC keeps the others
        return raw_to_registers(p, int(raw), self.word_order)

    def write(self, values: Mapping[str, int | frozenset | tuple]) -> None:
        """In the order given; neighbours in the same table that follow each other go in one request, an array
        longer than one request in consecutive ones."""
        groups: list[tuple[str, int, list]] = []
        for name, raw in values.items():
            p = point(name)
            words = [int(bool(raw))] if p.is_bit else self._encode(p, raw)
            if groups and groups[-1][0] == p.table and groups[-1][1] + len(groups[-1][2]) == p.address \
                    and len(groups[-1][2]) + len(words) <= MAX_WRITE_REGISTERS:
                groups[-1][2].extend(words)
            else:
                groups.append((p.table, p.address, list(words)))
        c, unit = self.client, self.unit
        groups = [(table, address + k, words[k:k + MAX_WRITE_REGISTERS]) for table, address, words in groups
                  for k in range(0, len(words), MAX_WRITE_REGISTERS)]
        for table, address, words in groups:
            if table == "coil":
                self._call(f"write coil {address}", lambda a=address, w=words: c.write_coils(a, [bool(x) for x in w],
                                                                                           device_id=unit), retry=False)
            else:
                self._call(f"write {table} {address}+{len(words)}",
                           lambda a=address, w=words: c.write_registers(a, w, device_id=unit), retry=False)

    def close(self) -> None:
        self.client.close()


def tcp_io(target: str, *, unit: int = 1, word_order: str = "big", timeout_s: float = 0.5, retries: int = 2) -> ModbusIO:
    host, _, port = target.rpartition(":")
    client = ModbusTcpClient(host, port=int(port), timeout=timeout_s, retries=0, reconnect_delay=0)
    return ModbusIO(client, f"modbus-tcp://{target}", unit=unit, word_order=word_order, retries=retries)


def rtu_io(device: str, *, baud: int = 19200, parity: str = "E", unit: int = 1, word_order: str = "big",
           timeout_s: float = 0.5, retries: int = 2) -> ModbusIO:
    client = ModbusSerialClient(device, framer=FramerType.RTU, baudrate=baud, parity=parity.upper(), timeout=timeout_s,
                                retries=0, reconnect_delay=0)
    return ModbusIO(client, f"modbus-rtu://{device}", unit=unit, word_order=word_order, retries=retries)
