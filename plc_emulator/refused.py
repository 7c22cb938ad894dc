"""The one refusal of the PLC program: a bus write or a staged value it will not take, and why."""

from __future__ import annotations

from core.errors import UserError


class Refused(UserError):
    """A write the PLC will not take; kind: illegal_address | illegal_value | busy (Modbus 02 / 03 / 06, SDO aborts)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind
