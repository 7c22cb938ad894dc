"""Which requests this slave answers, and how: the unit-id rules of both transports and the bench faults.

Unit ids (documented in docs/protocol.md):
- TCP (Messaging on TCP/IP v1.0b, 4.4.2): our unit id, 0 and 255 address this device; any other is answered
  with exception 0B (gateway target failed to respond), as a gateway with no such slave behind it would.
- RTU (serial line v1.02, 2.2): our unit id (1..247) is answered; 0 is a broadcast: the write functions are
  executed and never answered, anything else sent to 0 is ignored; 248..255 are reserved and, like every other
  slave's address, get no reply (the line may carry other slaves).

Bench faults (plc_emulator.faults): every request this slave would answer asks `bus_reply()` first; a slowed
reply is held back that long before the request is carried out and answered, a dropped one is carried out and
never answered (no bytes on the socket or the line); while the PLC boots after a power cycle a request is neither
carried out nor answered.
"""

from __future__ import annotations

from dataclasses import dataclass

from core.contract.modbus_device import RTU_BROADCAST, TCP_THIS_DEVICE
from plc_emulator.faults import BusReply, ReplyFaults
from plc_emulator.modbus.functions import FUNCTIONS, GATEWAY_TARGET_NO_RESPONSE, RegisterBank, answer, exception_pdu

NO_FAULT = BusReply(False, 0.0)


@dataclass(frozen=True)
class Plan:
    """What to do with one request: carry it out after `delay_s`, then answer it (reply is not None) or not."""

    execute: bool
    answer: bool
    delay_s: float = 0.0
    reply: bytes | None = None  # a reply decided without the bank (0B for another unit over TCP)


IGNORE = Plan(False, False)


@dataclass
class Slave:
    bank: RegisterBank
    unit_id: int = 1
    faults: ReplyFaults | None = None

    def plan(self, unit: int, pdu: bytes, *, rtu: bool) -> Plan:
        if rtu:
            if unit == RTU_BROADCAST:
                function = FUNCTIONS.get(pdu[0])
                return Plan(True, False) if function is not None and function.broadcast else IGNORE
            if unit != self.unit_id:
                return IGNORE
        elif unit != self.unit_id and unit not in TCP_THIS_DEVICE:
            return Plan(False, True, reply=exception_pdu(pdu[0], GATEWAY_TARGET_NO_RESPONSE))
        fault = self.faults.bus_reply() if self.faults is not None else NO_FAULT
        return Plan(fault.execute, not fault.drop, fault.delay_s)

    def power_cycles(self) -> int:
        """How often the PLC behind this slave lost its power (a connection from before the last cut is dead)."""
        return getattr(self.faults, "power_cycles", 0)

    def carry_out(self, plan: Plan, pdu: bytes) -> bytes | None:
        """The reply PDU to send (None: send nothing)."""
        reply = answer(pdu, self.bank) if plan.execute else plan.reply
        return reply if plan.answer else None
