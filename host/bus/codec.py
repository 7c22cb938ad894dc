"""The contract's values on the host side: the transport's Protocol and the decoding of raw point values into
engineering units (the status record, the per-cell results)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from typing import Protocol

from core.contract.points import POINTS, point
from core.contract.status import PlcStatus
from core.contract.vocabulary import CommandResult, State

RawValue = int | frozenset | tuple


class PointIO(Protocol):
    """A transport: raw values of named points; `write` keeps the order given (one request where it can).
    An array's raw value is a tuple of entries: a write gives entries 0 .. n-1, `read_area` reads part of one."""

    description: str

    def read(self, names: Iterable[str]) -> dict[str, RawValue]: ...

    def read_area(self, name: str, first: int, count: int) -> list[int]: ...

    def write(self, values: Mapping[str, RawValue]) -> None: ...

    def heartbeat_age_s(self) -> float | None:
        """Seconds since the PLC's own link heartbeat (CANopen); None where the link has none (Modbus)."""
        ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class CellResults:
    done: frozenset[int]
    cull_failed: frozenset[int]
    replant_failed: frozenset[int]

    @property
    def ok(self) -> frozenset[int]:
        return self.done - self.cull_failed - self.replant_failed


def decode_enum(enum_type, value: int):
    try:
        return enum_type(value)
    except ValueError:
        return value


_STATUS_FIELDS = {f.name for f in fields(PlcStatus)}
# the input registers a status read takes: each named (in engineering units) as a PlcStatus field, and the job's time
STATUS_POINTS: tuple[str, ...] = tuple(
    p.name for p in POINTS
    if p.table == "input_register" and p.constant is None and (p.engineering_name in _STATUS_FIELDS or p.name == "job_time_ms"))
_ENUMS = {"state": State, "command_result": CommandResult}


def status_from_raw(raw: Mapping[str, RawValue]) -> PlcStatus:
    """A status read in engineering units: each point's value under its engineering name (x_pos -> x_mm)."""
    values = {point(name).engineering_name: point(name).from_raw(int(raw[name])) for name in STATUS_POINTS}
    values["job_time_s"] = values.pop("job_time_ms") / 1000
    for name, enum_type in _ENUMS.items():
        values[name] = decode_enum(enum_type, values[name])
    return PlcStatus(**values)
