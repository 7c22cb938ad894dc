"""Replies to reads shared between requests that see the same PLC scan.

Twenty masters polling the same status block each made the binding encode every point again
(about 50-120 us a read, issue 17's one-request-at-a-time throughput). While the scan loop
runs, the runtime's status is one published object per scan (plc_emulator.bus_image), so a
read's registers are a function of (that object, table, address, count): computed once, then
served from here until the scan publishes the next one. A write through this bank forgets
them at once, so a master reads back what it wrote. Held values written over another bus
without a runtime call (e.g. `command` alone by CANopen SDO) reach these replies with the next
scan's status.
"""

from __future__ import annotations

from collections.abc import Callable

from plc_emulator.modbus.functions import RegisterBank

MAX_ENTRIES = 256


class CachedReads:
    def __init__(self, bank: RegisterBank, stamp: Callable[[], object]) -> None:
        self.bank, self._stamp = bank, stamp
        self._seen: object | None = None
        self._replies: dict[tuple[str, int, int], list[int]] = {}

    def read(self, table: str, address: int, count: int) -> list[int]:
        stamp = self._stamp()
        if stamp is not self._seen or len(self._replies) >= MAX_ENTRIES:
            self._seen, self._replies = stamp, {}
        key = (table, address, count)
        reply = self._replies.get(key)
        if reply is None:
            reply = self._replies[key] = self.bank.read(table, address, count)
        return reply

    def write(self, table: str, address: int, values: list[int]) -> None:
        self._seen, self._replies = None, {}
        self.bank.write(table, address, values)
