"""Modbus TCP framing (MBAP, Messaging on TCP/IP v1.0b) on asyncio: every request answered, in order.

A master may send any number of requests before reading a reply, in one TCP segment or split
across segments at any byte: each complete frame is queued and answered in arrival order.
The queue is bounded: a connection with more than MAX_PENDING_REQUESTS requests waiting is
closed (logged), never silently short of replies. A peer that does not read its replies makes
the server stop reading from it (TCP flow control) instead of queueing more. A header that is
not Modbus (protocol id not 0, length outside 2..254) cannot be resynchronised: the connection
is closed.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import struct

from core.contract.modbus_device import MAX_PENDING_REQUESTS
from plc_emulator.modbus.device import Slave

log = logging.getLogger(__name__)

MBAP = struct.Struct(">HHHB")  # transaction id, protocol id (0), length (unit id + PDU), unit id
MAX_MBAP_LENGTH = 254  # unit id + a PDU of at most 253 bytes
YIELD_EVERY = 16  # requests served before other connections get their turn


class Connection(asyncio.Protocol):
    def __init__(self, slave: Slave) -> None:
        self.slave = slave
        self.transport: asyncio.Transport | None = None
        self._buffer = bytearray()
        self._pending: collections.deque[tuple[int, int, bytes]] = collections.deque()
        self._worker: asyncio.Task | None = None
        self._power_cycles = slave.power_cycles()

    def connection_made(self, transport) -> None:
        self.transport = transport

    def connection_lost(self, exc) -> None:
        self.transport = None
        self._pending.clear()

    def pause_writing(self) -> None:
        if self.transport is not None:
            self.transport.pause_reading()

    def resume_writing(self) -> None:
        if self.transport is not None:
            self.transport.resume_reading()

    def data_received(self, data: bytes) -> None:
        if self.slave.power_cycles() != self._power_cycles:  # the PLC rebooted since: its TCP stack forgot us
            self._close("the PLC was power-cycled since this connection opened")
            return
        self._buffer += data
        while len(self._buffer) >= MBAP.size:
            transaction, protocol, length, unit = MBAP.unpack_from(self._buffer)
            if protocol != 0 or not 2 <= length <= MAX_MBAP_LENGTH:
                self._close(f"not a Modbus frame (protocol id {protocol}, length {length})")
                return
            end = 6 + length
            if len(self._buffer) < end:
                break
            self._pending.append((transaction, unit, bytes(self._buffer[MBAP.size:end])))
            del self._buffer[:end]
        if len(self._pending) > MAX_PENDING_REQUESTS:
            self._close(f"more than {MAX_PENDING_REQUESTS} requests waiting for their replies")
            return
        if self._worker is None:
            self._serve_ready()

    def _serve_ready(self) -> None:
        """Answer what waits, in order, at once (the replies of a burst in one send), until a reply must be held
        back (bench fault) or YIELD_EVERY are done: the rest then continues in a task, after other connections."""
        replies = []
        for _ in range(YIELD_EVERY):
            if not self._pending or self.transport is None:
                break
            transaction, unit, pdu = self._pending.popleft()
            plan = self.slave.plan(unit, pdu, rtu=False)
            if plan.delay_s:
                self._worker = asyncio.get_running_loop().create_task(self._held(plan, transaction, unit, pdu))
                break
            replies.append(self._framed(transaction, unit, self.slave.carry_out(plan, pdu)))
        else:
            if self._pending:
                self._worker = asyncio.get_running_loop().create_task(self._later())
        if self.transport is not None:
            self.transport.write(b"".join(replies))

    def _close(self, why: str) -> None:
        log.info("modbus tcp: connection closed: %s", why)
        self._pending.clear()
        self._buffer.clear()
        if self.transport is not None:
            self.transport.close()
            self.transport = None

    def _framed(self, transaction: int, unit: int, reply: bytes | None) -> bytes:
        return b"" if reply is None else MBAP.pack(transaction, 0, len(reply) + 1, unit) + reply

    async def _held(self, plan, transaction: int, unit: int, pdu: bytes) -> None:
        await asyncio.sleep(plan.delay_s)
        reply = self.slave.carry_out(plan, pdu)
        self._worker = None
        if self.transport is not None:
            self.transport.write(self._framed(transaction, unit, reply))
            self._serve_ready()

    async def _later(self) -> None:
        await asyncio.sleep(0)
        self._worker = None
        self._serve_ready()
