"""Modbus TCP and RTU servers (pymodbus 3.16) over a register bank, with the fixes a PLC needs.

pymodbus does the PDU encoding and the framing; what it gets wrong for a PLC is fixed here,
each with a contract test: a request for another unit id is answered (RTU must stay silent);
several requests in one TCP segment get only the first answered; an RTU frame broken by line
silence is never dropped, so the next valid request is lost. The datastore is pymodbus'
SimDevice with an action hook: the bank (the PLC binding) is the source of truth and the
server's registers are only a cache refreshed on every read, so a refused write changes
nothing and FC05/FC06 replies echo the request.

Bench faults (plc_emulator.faults): every request addressed to this slave asks `bus_reply()`
first; a slowed reply is held back that long before the request is carried out and answered,
a dropped one is carried out and never answered (no bytes on the socket or the line).
"""

from __future__ import annotations

import asyncio
import collections
import logging
import socket
import threading
import time
from dataclasses import dataclass
from typing import Protocol

from pymodbus.constants import ExcCodes
from pymodbus.framer import FramerType
from pymodbus.pdu import ExceptionResponse
from pymodbus.server import ModbusSerialServer, ModbusTcpServer
from pymodbus.server.requesthandler import ServerRequestHandler
from pymodbus.simulator import DataType, SimData, SimDevice
from pymodbus.simulator.simutils import SimUtils

from core.contract.points import TABLES, table_size
from core.errors import UserError
from plc_emulator.binding import Refusal
from plc_emulator.faults import ReplyFaults

log = logging.getLogger(__name__)

FC_TABLE = {1: "coil", 5: "coil", 15: "coil", 2: "discrete_input", 4: "input_register",
            3: "holding_register", 6: "holding_register", 16: "holding_register", 22: "holding_register", 23: "holding_register"}
READ_FCS = {1, 2, 3, 4, 23}
EXCEPTION = {"illegal_address": ExcCodes.ILLEGAL_ADDRESS, "illegal_value": ExcCodes.ILLEGAL_VALUE, "busy": ExcCodes.DEVICE_BUSY}
TCP_THIS_DEVICE = (0, 255)  # unit ids a TCP server answers as itself besides its own (Modbus/TCP guide 4.4.2)


class RegisterBank(Protocol):
    """What the servers serve: registers (or 0/1 bits) per table; write raises binding.Refusal."""

    def read(self, table: str, address: int, count: int) -> list[int]: ...

    def write(self, table: str, address: int, values: list[int]) -> None: ...


@dataclass(frozen=True)
class RtuLine:
    device: str
    baudrate: int = 19200
    parity: str = "E"
    stopbits: int = 1

    @property
    def silence_s(self) -> float:
        """Inter-frame silence that ends a frame: 3.5 characters, but never under 20 ms because USB adapters and
        pseudo-terminals deliver a frame in chunks with gaps of a few ms."""
        bits_per_char = 1 + 8 + (0 if self.parity == "N" else 1) + self.stopbits
        return max(3.5 * bits_per_char / self.baudrate, 0.02)


def parse_rtu_line(text: str) -> RtuLine:
    """DEVICE[,BAUD[,PARITY]] as on the emulator's command line."""
    parts = text.split(",")
    device = parts[0]
    if not device:
        raise UserError(f"--modbus-rtu {text!r}: expected DEVICE[,BAUD[,PARITY]], e.g. /dev/ttyUSB0,19200,E")
    try:
        baud = int(parts[1]) if len(parts) > 1 else 19200
    except ValueError:
        raise UserError(f"--modbus-rtu {text!r}: baud rate {parts[1]!r} is not a number") from None
    parity = parts[2].upper() if len(parts) > 2 else "E"
    if parity not in ("N", "E", "O") or len(parts) > 3:
        raise UserError(f"--modbus-rtu {text!r}: parity must be N, E or O")
    return RtuLine(device, baud, parity)


def _device(bank: RegisterBank) -> SimDevice:
    """One SimDevice with the four tables apart; every address up to the table's end is valid to pymodbus, the
    bank decides the rest. id=0 takes every unit id: the handler below filters them."""

    def block(table: str) -> list[SimData]:
        size = table_size(table)
        if table in ("coil", "discrete_input"):
            return [SimData(0, count=(size + 15) // 16 * 16, values=False, datatype=DataType.BITS)]
        return [SimData(0, count=size, values=0, datatype=DataType.REGISTERS)]

    async def action(function_code, start_address, address, count, registers, set_values):
        table = FC_TABLE.get(function_code)
        if table is None:
            return ExcCodes.ILLEGAL_FUNCTION
        bits = table in ("coil", "discrete_input")
        try:
            if set_values is not None:
                bank.write(table, address, [int(v) for v in set_values])
            elif function_code in READ_FCS:
                if bits:  # the whole (small) bit table, padded to whole registers as pymodbus keeps it
                    size = table_size(table)
                    fresh = [bool(b) for b in bank.read(table, 0, size)]
                    fresh += [False] * (-size % 16)
                    registers[0: len(fresh) // 16] = SimUtils.bitsToRegisters(fresh)
                else:
                    registers[address - start_address: address - start_address + count] = bank.read(table, address, count)
        except Refusal as refusal:
            log.info("modbus fc%d %s %d+%d refused: %s", function_code, table, address, count, refusal)
            return EXCEPTION[refusal.kind]
        return None

    return SimDevice(0, simdata=tuple(block(t) for t in ("coil", "discrete_input", "holding_register", "input_register")),
                     action=action)


class _Handler(ServerRequestHandler):
    """Per-connection handler: serves every frame of a segment in order, filters unit ids, drops stale RTU bytes."""

    def __init__(self, owner, *args):
        super().__init__(owner, *args)
        self._queue: collections.deque = collections.deque()
        self._worker: asyncio.Task | None = None
        self._last_rx = 0.0

    def datagram_received(self, data: bytes, addr) -> None:
        now = time.monotonic()
        silence = self.server.rtu_silence_s
        if silence and self.recv_buffer and now - self._last_rx > silence:
            log.info("rtu: dropped %d bytes of a frame broken by line silence", len(self.recv_buffer))
            self.recv_buffer = b""
        self._last_rx = now
        super().datagram_received(data, addr)

    def callback_data(self, data: bytes, addr=None) -> int:
        used = 0
        while used < len(data):
            try:
                length, pdu = self.framer.handleFrame(data[used:], 0, 0)
            except Exception as exc:  # an undecodable PDU: pymodbus' own answer is ILLEGAL FUNCTION
                fcode = getattr(exc, "fcode", None) or 0
                if not self.server.rtu_silence_s:
                    self.server_send(ExceptionResponse(fcode, ExcCodes.ILLEGAL_FUNCTION, device_id=getattr(exc, "dev_id", 0),
                                                       transaction=getattr(exc, "transaction_id", 0)), addr)
                return len(data)
            used += length
            if pdu is None:
                break
            self._queue.append((pdu, addr))
            if not length:
                break
        if self._queue and (self._worker is None or self._worker.done()):
            self._worker = asyncio.ensure_future(self._serve_queue())
        return used

    async def _serve_queue(self) -> None:
        while self._queue:
            pdu, addr = self._queue.popleft()
            await self._serve(pdu, addr)

    async def _serve(self, pdu, addr) -> None:
        server = self.server
        unit = pdu.dev_id
        if server.rtu_silence_s:
            if unit == 0:  # broadcast: writes are executed, nothing is answered
                await pdu.datastore_update(server.context, 0)
                return
            if unit != server.unit_id:
                return  # another slave on the line: stay silent
        elif unit != server.unit_id and unit not in TCP_THIS_DEVICE:
            self._reply(ExceptionResponse(pdu.function_code, ExcCodes.GATEWAY_NO_RESPONSE), pdu, addr)
            return
        fault = server.reply_faults.bus_reply() if server.reply_faults is not None else None
        if fault is not None and fault.delay_s:
            await asyncio.sleep(fault.delay_s)
        try:
            response = await pdu.datastore_update(server.context, unit)
        except Exception:  # the bank is a bug here, not the request: say device failure, keep serving
            log.exception("modbus request fc%d failed", pdu.function_code)
            response = ExceptionResponse(pdu.function_code, ExcCodes.DEVICE_FAILURE)
        if fault is not None and fault.drop:
            log.info("modbus fc%d: reply dropped (bench fault)", pdu.function_code)
            return
        if self.transport is None:  # the peer hung up while the reply was held back
            return
        self._reply(response, pdu, addr)

    def _reply(self, response, pdu, addr) -> None:
        response.transaction_id = pdu.transaction_id
        response.dev_id = pdu.dev_id
        self.server_send(response, addr)


class _Fixed:
    """Mixin: the servers hand every connection to _Handler."""

    unit_id = 1
    rtu_silence_s = 0.0
    reply_faults: ReplyFaults | None = None

    def callback_new_connection(self):
        return _Handler(self, self.trace_packet, self.trace_pdu, self.trace_connect)


class _TcpServer(_Fixed, ModbusTcpServer):
    pass


class _RtuServer(_Fixed, ModbusSerialServer):
    pass


class ModbusService:
    """Modbus TCP and/or RTU servers on one asyncio loop in their own thread."""

    def __init__(self, bank: RegisterBank, *, tcp: tuple[str, int] | None = None, rtu: RtuLine | None = None, unit_id: int = 1,
                 faults: ReplyFaults | None = None):
        if tcp is None and rtu is None:
            raise ValueError("give a TCP address, an RTU line or both")
        self.bank, self.tcp, self.rtu, self.unit_id = bank, tcp, rtu, unit_id
        self.faults = faults
        self.tcp_address: tuple[str, int] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._servers: list = []

    def start(self) -> ModbusService:
        started = threading.Event()
        failure: list[BaseException] = []

        def main() -> None:
            self._loop = asyncio.new_event_loop()
            asyncio.set_event_loop(self._loop)
            try:
                self._loop.run_until_complete(self._listen())
            except BaseException as exc:  # reported to start()'s caller
                failure.append(exc)
                started.set()
                return
            started.set()
            self._loop.run_forever()
            self._loop.run_until_complete(self._close())
            self._loop.close()

        self._thread = threading.Thread(target=main, name="modbus", daemon=True)
        self._thread.start()
        started.wait(10)
        if failure:
            self._thread.join(1)
            raise failure[0]
        return self

    async def _listen(self) -> None:
        device = _device(self.bank)
        if self.tcp is not None:
            server = _TcpServer(device, address=self.tcp, framer=FramerType.SOCKET)
            server.unit_id, server.reply_faults = self.unit_id, self.faults
            await self._serve(server, f"Modbus TCP {self.tcp[0]}:{self.tcp[1]}", self._tcp_problem)
            self.tcp_address = server.transport.sockets[0].getsockname()[:2]
        if self.rtu is not None:
            line = self.rtu
            server = _RtuServer(device, port=line.device, baudrate=line.baudrate, parity=line.parity, stopbits=line.stopbits,
                                framer=FramerType.RTU, ignore_missing_devices=True, reconnect_delay=0.5)
            server.unit_id, server.rtu_silence_s, server.reply_faults = self.unit_id, line.silence_s, self.faults
            await self._serve(server, f"Modbus RTU {line.device}", self._rtu_problem)

    async def _serve(self, server, what: str, problem) -> None:
        try:
            await server.serve_forever(background=True)
        except RuntimeError:
            raise UserError(f"{what}: cannot listen: {problem()}") from None
        self._servers.append(server)

    def _tcp_problem(self) -> str:
        probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            probe.bind(self.tcp)
        except OSError as exc:
            return "port already in use" if exc.errno == 98 else exc.strerror or str(exc)
        finally:
            probe.close()
        return "unknown reason"

    def _rtu_problem(self) -> str:
        import serial

        try:
            serial.Serial(self.rtu.device).close()
        except (serial.SerialException, OSError) as exc:
            return str(exc)
        return "unknown reason"

    async def _close(self) -> None:
        for server in self._servers:
            await server.shutdown()
        self._servers.clear()

    def stop(self) -> None:
        if self._loop is not None and self._thread is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(5)

    def __enter__(self) -> ModbusService:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


__all__ = ["ModbusService", "RegisterBank", "RtuLine", "TABLES", "parse_rtu_line"]
