"""The contract's values on the host side: the transport's Protocol and the decoding of raw point values into
engineering units (the status record, the per-cell results)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Protocol

from core.contract.points import point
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


def status_from_raw(raw: Mapping[str, RawValue]) -> PlcStatus:
    return PlcStatus(
        state=decode_enum(State, int(raw["state"])),
        alarm_code=int(raw["alarm_code"]),
        command_ack_seq=int(raw["command_ack_seq"]),
        command_result=decode_enum(CommandResult, int(raw["command_result"])),
        plc_heartbeat=int(raw["plc_heartbeat"]),
        job_id_active=int(raw["job_id_active"]),
        cells_done=int(raw["cells_done"]),
        culled_ok=int(raw["culled_ok"]),
        cull_failed=int(raw["cull_failed"]),
        replanted_ok=int(raw["replanted_ok"]),
        replant_failed=int(raw["replant_failed"]),
        supply_remaining=int(raw["supply_remaining"]),
        x_mm=point("x_pos").from_raw(int(raw["x_pos"])),
        y_mm=point("y_pos").from_raw(int(raw["y_pos"])),
        z_mm=point("z_pos").from_raw(int(raw["z_pos"])),
        capture_seq=int(raw["capture_seq"]),
        station_capture_seq=int(raw["station_capture_seq"]),
        plc_time_ms=int(raw["plc_time_ms"]),
        last_job_id=int(raw["last_job_id"]),
        job_time_s=int(raw["job_time_ms"]) / 1000,
    )
