"""What can go wrong on the bus, as errors the host (and an operator) can act on."""

from __future__ import annotations

from core.errors import UserError


class BusError(UserError):
    """Base of every bus failure; the message names the link."""


class BusTimeout(BusError):
    """No answer in time (after the retries allowed for reads)."""


class LinkLost(BusError):
    """The connection is down; the client reconnects on the next call."""


class BusRefused(BusError):
    """The PLC answered with a refusal: Modbus exception code or SDO abort code in .code, its name in .kind."""

    def __init__(self, message: str, code: int, kind: str):
        super().__init__(message)
        self.code = code
        self.kind = kind


class BadUrl(BusError):
    """A bus URL that names no transport we speak, or a bad option."""
