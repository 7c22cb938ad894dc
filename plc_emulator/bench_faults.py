"""Every fault the bench can inject, under one set of names: the world's and the PLC's.

The world's faults (a sensor beam stuck or dead, a jam, a blocked belt motor, the e-stop button,
the supply tray) live in conveyor.scenario.FAULTS; the PLC side adds what breaks in the machine
and on the wire: an axis stalls, loses steps or has a dead or stuck home switch, the jaw sticks,
an input wire at the PLC's terminal is stuck or dead, bus replies come late or never, and picks
fail on purpose (the next N, or with a probability). The PLC faults are a table of data — one
entry per axis, input and pick kind generated from the lists, no code per axis — each with the
values it takes, how to read it back and how to set it.

`BenchFaults(world, runtime)` is the board the lab HTTP server is given (GET/POST /lab/faults,
scenario files): conveyor never imports this package, so it is handed in. The command line
(`cullreplant emulator --fault NAME=VALUE`, `--faults`) uses the same table without a runtime.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from conveyor.scenario import FAULT_ALLOWED, FAULTS, check_fault, fault_catalogue
from core.errors import UserError
from plc_emulator.faults import SENSORS, FaultError, Faults
from plc_emulator.gantry import AXIS_NAMES


@dataclass(frozen=True)
class ValueKind:
    """What a fault takes: `allowed` for people, `convert` returns the value or raises ValueError."""

    allowed: str
    convert: Callable[[Any], Any]


def _flag(value: Any) -> bool:
    if not isinstance(value, bool):
        raise ValueError
    return value


def _count(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError
    return value


def _number(low: float, high: float) -> Callable[[Any], float]:
    def convert(value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
            raise ValueError
        return float(value)

    return convert


def _choice(*choices: str) -> Callable[[Any], str]:
    def convert(value: Any) -> str:
        if value not in choices:
            raise ValueError
        return value

    return convert


FLAG = ValueKind("true or false", _flag)
COUNT = ValueKind("a whole number >= 0", _count)
PROBABILITY = ValueKind("a number 0 .. 1", _number(0.0, 1.0))
DELAY = ValueKind("seconds 0 .. 60", _number(0.0, 60.0))
SWITCH = ValueKind("'ok', 'dead', 'stuck'", _choice("ok", "dead", "stuck"))


@dataclass(frozen=True)
class Target:
    """What the PLC faults act on: the runtime's faults and the plant's pick physics (None: no pick faults)."""

    faults: Faults
    physics: Any = None


@dataclass(frozen=True)
class PlcFault:
    name: str
    kind: ValueKind
    doc: str
    read: Callable[[Target], Any]
    write: Callable[[Target, Any], None]
    needs_physics: bool = False

    def check(self, value: Any) -> Any:
        try:
            return self.kind.convert(value)
        except (ValueError, TypeError):
            raise FaultError(f"fault {self.name} = {value!r}: allowed {self.kind.allowed}") from None


def _axis_faults(axis: str) -> list[PlcFault]:
    a = axis.upper()
    return [
        PlcFault(f"{axis}_stall", FLAG, f"the {a} carriage is blocked: a move never comes into position ({a}_MOVE_TIMEOUT)",
                 lambda t: t.faults.is_stalled(axis), lambda t, v: t.faults.stall_axis(axis, v)),
        PlcFault(f"{axis}_missed_steps", COUNT,
                 f"the next {a} move loses this many steps; the closed-loop driver alarms ({a}_MISSED_STEPS); 0 cancels",
                 lambda t: t.faults.pending_missed_steps(axis), lambda t, v: t.faults.missed_steps(axis, v)),
        PlcFault(f"{axis}_home_switch", SWITCH, f"the {a} home switch: dead never trips, stuck is always on "
                 f"({a}_HOMING_FAILED at the next homing)",
                 lambda t: t.faults.home_switch_state(axis), lambda t, v: t.faults.home_switch(axis, v)),
    ]


def _input_fault(name: str) -> PlcFault:
    short = name.removesuffix("_input")
    return PlcFault(f"input_{short}", ValueKind("'ok', 'stuck', 'dead'", _choice("ok", "stuck", "dead")),
                    f"the wire of the PLC's {short} input: stuck reads on, dead reads off, whatever the plant does",
                    lambda t: t.faults.input_state(name), lambda t, v: t.faults.sensor(name, v))


PICK_KINDS = {"cull": ("cull", "a failed cull leaves the plug in its cell (cull_failed)"),
              "replant": ("replant", "a failed replant drops the seedling on the way (replant_failed)"),
              "pick": ("any", "culls and replants alike")}


def _pick_faults(prefix: str, kind: str, what: str) -> list[PlcFault]:
    return [
        PlcFault(f"{prefix}_fail_next", COUNT, f"the next N {prefix}s fail whatever the odds: {what}",
                 lambda t: t.physics.forced()["next"][kind], lambda t, v: t.physics.force_failures(v, kind), True),
        PlcFault(f"{prefix}_fail_probability", PROBABILITY, f"each {prefix} also fails with this probability: {what}",
                 lambda t: t.physics.forced()["probability"][kind],
                 lambda t, v: t.physics.force_failure_probability(v, kind), True),
    ]


def _bus(attribute: str) -> Callable[[Target], Any]:
    return lambda t: getattr(t.faults, attribute)


PLC_FAULTS: dict[str, PlcFault] = {f.name: f for f in [
    *(f for axis in AXIS_NAMES for f in _axis_faults(axis)),
    PlcFault("jaw_stuck", FLAG, "the jaw never reaches open or closed (JAW_FAULT)",
             lambda t: t.faults.is_jaw_stuck(), lambda t, v: t.faults.jaw_stuck(v)),
    *(_input_fault(name) for name in SENSORS),
    PlcFault("bus_delay_s", DELAY, "every bus reply (Modbus TCP and RTU, CANopen SDO) is sent this much later",
             _bus("bus_delay_s"), lambda t, v: t.faults.slow_bus(v)),
    PlcFault("bus_drop_next", COUNT, "the replies to the next N bus requests are never sent (the requests are carried out)",
             _bus("bus_drop_next"), lambda t, v: t.faults.drop_bus_replies(v, t.faults.bus_drop_probability)),
    PlcFault("bus_drop_probability", PROBABILITY, "each bus reply is lost with this probability (the request is carried out)",
             _bus("bus_drop_probability"), lambda t, v: t.faults.drop_bus_replies(t.faults.bus_drop_next, v)),
    *(f for prefix, (kind, what) in PICK_KINDS.items() for f in _pick_faults(prefix, kind, what)),
    PlcFault("plc_power_cycle", DELAY, "the PLC loses power now and boots for this many seconds: its runtime memory is lost "
             "(state BOOT, job and ledgers, alarm, parameters back to stored, axes unhomed; supply count and capture counter "
             "retained), the bench and its trays stay as they are; reads back the boot time left",
             lambda t: t.faults.boot_left_s(), lambda t, v: t.faults.power_cycle(v)),
]}
assert not set(PLC_FAULTS) & set(FAULTS), "a PLC fault must not take a world fault's name"


def fault_names() -> list[str]:
    return [*FAULTS, *PLC_FAULTS]


def check(name: str, value: Any) -> Any:
    """The value fault `name` takes, or FaultError naming what is allowed (world and PLC faults alike)."""
    if name in PLC_FAULTS:
        return PLC_FAULTS[name].check(value)
    if name in FAULTS:
        return check_fault(name, value)
    raise FaultError(f"unknown fault {name!r}; faults: {', '.join(fault_names())} (cullreplant emulator --faults)")


def catalogue() -> list[tuple[str, str, str, str]]:
    """(name, part, allowed, doc) of every fault, for `cullreplant emulator --faults`."""
    return [*((n, "world", FAULT_ALLOWED[n], doc) for n, doc in FAULTS.items()),
            *((f.name, "plc", f.kind.allowed, f.doc) for f in PLC_FAULTS.values())]


def parse_assignment(text: str) -> tuple[str, Any]:
    """NAME=VALUE as on the command line: true/false, numbers and bare words (sensor1= is the working sensor),
    checked against what the fault allows."""
    name, sep, raw = text.partition("=")
    name, raw = name.strip(), raw.strip()
    if not sep or not name:
        raise FaultError(f"--fault {text!r}: expected NAME=VALUE, e.g. x_stall=true (cullreplant emulator --faults)")
    value = _literal(raw)
    try:
        return name, check(name, value)
    except UserError as exc:
        raise FaultError(f"--fault {text!r}: {exc}") from None


def _literal(raw: str) -> Any:
    if raw.lower() in ("true", "false"):
        return raw.lower() == "true"
    if len(raw) >= 2 and raw[0] == raw[-1] and raw[0] in "'\"":
        return raw[1:-1]
    for number in (int, float):
        try:
            value = number(raw)
        except ValueError:
            continue
        if math.isfinite(value):
            return value
    return raw


class BenchFaults:
    """The emulator's fault board: the world's faults and the PLC's, read, checked and set by name.

    Given to conveyor.lab_server.LabServer (which then serves every fault, not just the world's) and used for
    `--fault` at start-up. Several changes at once are all checked before any is made."""

    def __init__(self, world: Any, runtime: Any) -> None:
        self.world, self.runtime = world, runtime
        self.target = Target(runtime.faults, getattr(world, "physics", None))
        self._world_faults = hasattr(world, "set_fault")
        self.plc = {n: f for n, f in PLC_FAULTS.items() if self.target.physics is not None or not f.needs_physics}

    def names(self) -> list[str]:
        return [*(FAULTS if self._world_faults else ()), *self.plc]

    def check(self, name: str, value: Any) -> Any:
        if name in self.plc:
            return self.plc[name].check(value)
        if self._world_faults and name in FAULTS:
            return check_fault(name, value)
        raise FaultError(f"unknown fault {name!r}; faults: {', '.join(self.names())}")

    def set(self, name: str, value: Any) -> None:
        self.set_many({name: value})

    def set_many(self, changes: Mapping[str, Any]) -> None:
        checked = {name: self.check(name, value) for name, value in changes.items()}
        for name, value in checked.items():
            self._set(name, value)

    def _set(self, name: str, value: Any) -> None:
        if name in self.plc:
            self.plc[name].write(self.target, value)
            if hasattr(self.world, "event"):
                self.world.event(f"fault {name} = {value!r}")
        else:
            self.world.set_fault(name, value)

    def values(self) -> dict[str, Any]:
        return {name: f.read(self.target) for name, f in self.plc.items()}

    def extra_checkers(self) -> dict[str, Callable[[Any], Any]]:
        """The PLC's faults for scenario files (the world checks its own)."""
        return {name: f.check for name, f in self.plc.items()}

    def schedule(self, entries: Sequence[tuple[float, str, Any]]) -> None:
        """(at_s from now, name, value) of PLC faults, replacing those scheduled before (as a scenario does)."""
        now = self.runtime.clock.now_s
        checked = [(now + at_s, name, self.plc[name].check(value)) for at_s, name, value in entries]
        self.target.faults.set_schedule([(t, (name, value), lambda n=name, v=value: self._set(n, v))
                                         for t, name, value in checked])

    def describe(self) -> dict:
        """GET /lab/faults: each fault's value by name, `scheduled`, and `catalogue` {name: {value, allowed, doc, part}}."""
        body = self.world.faults() if self._world_faults else {"scheduled": []}
        world = fault_catalogue(body) if self._world_faults else {}
        plc = self.values()
        body.update(plc)
        body["scheduled"] = [*body["scheduled"], *({"at_s": round(t, 3), "name": n, "value": v, "clock": "plc"}
                                                   for t, (n, v) in self.target.faults.scheduled())]
        body["catalogue"] = {**world, **{n: {"value": plc[n], "allowed": f.kind.allowed, "doc": f.doc, "part": "plc"}
                                         for n, f in self.plc.items()}}
        return body
