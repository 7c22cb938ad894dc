"""The working parameters the host may set, with their limits from the machine's configuration.

Each parameter's name is the engineering name of its point in the bus contract (core/contract/points.py,
`Point.quantity`): the binding and the host read the same word. Values are kept here and checked on
every write; a parameter locked during a job refuses a change while one is in hand.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from core.config import MachineConfig
from plc_emulator.gantry import AXIS_NAMES
from plc_emulator.refused import Refused


@dataclass(frozen=True)
class Parameter:
    """A working parameter the host may set: its range comes from the machine's configuration."""

    name: str
    unit: str
    low: Callable[[MachineConfig], float]
    high: Callable[[MachineConfig], float]
    default: Callable[[MachineConfig], float]
    locked_during_job: bool = True
    integer: bool = False


def _speed(axis: str) -> Parameter:
    return Parameter(f"{axis}_speed_mm_s", "mm/s", lambda c: 1.0, lambda c: getattr(c.axes, axis).max_speed_mm_s,
                     lambda c: getattr(c.axes, axis).working_speed_mm_s)


def _longest_stroke_mm(config: MachineConfig) -> float:
    return max(getattr(config.axes, a).stroke_mm for a in AXIS_NAMES)


PARAMETERS: dict[str, Parameter] = {
    p.name: p
    for p in (
        _speed("x"),
        _speed("y"),
        _speed("z"),
        Parameter("picking_depth_mm", "mm", lambda c: 5.0,
                  lambda c: min(100.0, c.axes.z.stroke_mm - max(c.work_station.z_top_mm, c.supply.z_top_mm)),
                  lambda c: c.pick.picking_depth_mm),
        Parameter("safe_height_mm", "mm", lambda c: 0.0, lambda c: min(300.0, c.work_station.z_top_mm, c.supply.z_top_mm),
                  lambda c: c.pick.safe_height_mm),
        Parameter("substrate_moisture_pct", "%", lambda c: 0.0, lambda c: 100.0, lambda c: c.pick.substrate_moisture_pct),
        Parameter("jog_axis", "", lambda c: 0, lambda c: 2, lambda c: 0, locked_during_job=False, integer=True),
        Parameter("jog_distance_mm", "mm", lambda c: -_longest_stroke_mm(c), _longest_stroke_mm, lambda c: 0.0,
                  locked_during_job=False),
    )
}


class ParameterTable:
    """The values in force; `set` checks range, type and the job lock (Refused, and nothing changes)."""

    def __init__(self, config: MachineConfig) -> None:
        self.config = config
        self._values = {name: float(p.default(config)) for name, p in PARAMETERS.items()}

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def snapshot(self) -> dict[str, float]:
        return dict(self._values)

    def set(self, name: str, value: float, *, job_in_hand: int = 0) -> None:
        """job_in_hand: the job id running (0 none); a parameter locked during a job then keeps its value."""
        p = PARAMETERS.get(name)
        if p is None:
            raise Refused("illegal_address", f"no parameter {name!r}; parameters: {', '.join(PARAMETERS)}")
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise Refused("illegal_value", f"{name} must be a number, got {value!r}") from None
        low, high = p.low(self.config), p.high(self.config)
        if not math.isfinite(value) or not low <= value <= high or (p.integer and value != int(value)):
            raise Refused("illegal_value", f"{name} = {value:g} {p.unit} is out of range {low:g} .. {high:g}".rstrip())
        if p.locked_during_job and job_in_hand and self._values[name] != value:
            raise Refused("busy", f"{name} cannot change while job {job_in_hand} runs")
        self._values[name] = value
