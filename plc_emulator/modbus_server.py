"""The PLC's Modbus TCP and RTU servers over a register bank (the point binding), as a PLC integrator expects them.

The device layer is ours (plc_emulator.modbus): function codes and exception rules exactly as
the Modbus specifications' tables (functions), unit-id rules and bench faults (device), MBAP
framing with pipelining on asyncio (tcp) and RTU framing on pyserial (rtu). pymodbus' server
got several of these wrong for a PLC (pipelined requests past 264 bytes dropped, FC05 values
taken as booleans, bad quantities answered `80 01`, serial diagnostics and unknown codes
answered, RTU silent on bad quantities); pymodbus stays the host's client and gives us its CRC.

Reads and writes go straight to the bank, which is the source of truth: a refused write
changes nothing and FC05/FC06 replies echo the request.
"""

from __future__ import annotations

import asyncio
import logging
import threading
from collections.abc import Callable

from core.contract.points import TABLES
from core.errors import UserError
from plc_emulator.faults import ReplyFaults
from plc_emulator.modbus.device import Slave
from plc_emulator.modbus.functions import RegisterBank
from plc_emulator.modbus.read_cache import CachedReads
from plc_emulator.modbus.rtu import RtuLine, RtuServer, parse_rtu_line
from plc_emulator.modbus.tcp import Connection

log = logging.getLogger(__name__)

ADDRESS_IN_USE = 98


class ModbusService:
    """A Modbus TCP server on an asyncio loop in its own thread and/or an RTU server in its own thread.

    `scan_stamp`: a callable whose result is the same object for as long as the PLC's image is that of one scan
    (the running runtime's `status`); given, reads are shared between the requests of one scan (read_cache)."""

    def __init__(self, bank: RegisterBank, *, tcp: tuple[str, int] | None = None, rtu: RtuLine | None = None, unit_id: int = 1,
                 faults: ReplyFaults | None = None, scan_stamp: Callable[[], object] | None = None):
        if tcp is None and rtu is None:
            raise ValueError("give a TCP address, an RTU line or both")
        self.bank, self.tcp, self.rtu, self.unit_id = bank, tcp, rtu, unit_id
        served = CachedReads(bank, scan_stamp) if scan_stamp is not None else bank
        self.slave = Slave(served, unit_id, faults)
        self.tcp_address: tuple[str, int] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._rtu: RtuServer | None = None

    def start(self) -> ModbusService:
        if self.rtu is not None:
            self._rtu = RtuServer(self.slave, self.rtu).start()
        if self.tcp is not None:
            try:
                self._start_tcp()
            except BaseException:
                self.stop()
                raise
        return self

    def _start_tcp(self) -> None:
        started = threading.Event()
        failure: list[BaseException] = []

        def main() -> None:
            loop = self._loop = asyncio.new_event_loop()
            try:
                server = loop.run_until_complete(loop.create_server(lambda: Connection(self.slave), *self.tcp,
                                                                    reuse_address=True))
            except OSError as exc:
                why = "port already in use" if exc.errno == ADDRESS_IN_USE else exc.strerror or str(exc)
                failure.append(UserError(f"Modbus TCP {self.tcp[0]}:{self.tcp[1]}: cannot listen: {why}"))
                started.set()
                loop.close()
                return
            self.tcp_address = server.sockets[0].getsockname()[:2]
            started.set()
            loop.run_forever()
            server.close()
            loop.run_until_complete(server.wait_closed())
            loop.close()

        self._thread = threading.Thread(target=main, name="modbus-tcp", daemon=True)
        self._thread.start()
        started.wait(10)
        if failure:
            self._thread.join(1)
            self._thread = None
            raise failure[0]

    def stop(self) -> None:
        if self._loop is not None and self._thread is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(5)
        self._thread = None
        if self._rtu is not None:
            self._rtu.stop()
            self._rtu = None

    def __enter__(self) -> ModbusService:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


__all__ = ["ModbusService", "RegisterBank", "RtuLine", "TABLES", "parse_rtu_line"]
