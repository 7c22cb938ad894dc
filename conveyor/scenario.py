"""Scenarios: a TOML file that scripts a bench run (trays, trays left on the belt, faults, timings).

    description = "five trays, sensor 1 dies at 60 s"
    seed = 7                       # world seed (else the emulator's)
    speed_factor = 0               # 0 as fast as possible, 1 real time (applied where the runner can)

    [[tray]]                       # fed in order
    spec = "21"                    # default: the line's tray
    cells = "HHHHHHH/HEHHWHH/HHHHHHF"   # H healthy, W weak, E empty, F fallen; omit to draw them
    unqualified_pct = 20           # when cells is omitted
    moisture_pct = 60
    feed_at_s = 0

    [source]                       # seeded trays after the scripted ones
    trays = 3

    [[on_belt]]                    # already on the belt at power-up (never imaged)
    lead_mm = 1300

    [[fault]]
    at_s = 60
    sensor1 = "dead"               # one of: sensor1/sensor2 ("", "stuck_on", "dead"), jam_at_mm (-1 clears),
                                   # motor_blocked, estop, supply_present (true/false); where a PLC runs
                                   # (`cullreplant emulator`), also its faults (`cullreplant emulator --faults`)
                                   # with when = "AUTO_WORKING" (and cells_done = N) as in [[operator]]: set at
                                   # that moment by the scenario's runner (`cullreplant demo`) over the lab interface
    [supply]
    replace_s = 10

    [[operator]]                   # what the operator does, through the host (`cullreplant demo --scenario`)
    at_s = 120                     # on the PLC's clock (seconds since the emulator started)
    action = "estop"               # estop, reset_alarm, home, auto_on, pause, resume, stop, set, let_pass
    when = "AUTO_WORKING"          # optional: then wait until the PLC is in this state ...
    cells_done = 2                 # ... and its job has worked this many cells ("mid-job")
    # action = "set" takes values = { "pick.picking_depth_mm" = 38 } (configuration keys)

Every key is checked when the file is loaded; a refusal names the file, the entry and the key. This package
only describes the operator's entries: the bench world never acts on them (it has no host); the runner that
performs them through the host's command API lives in the `cullreplant` package (demo).
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from conveyor.line import SENSOR_FAULTS
from conveyor.source import SourceError, TrayPlan, truth_from_letters
from core.config import BenchWorldConfig, MachineConfig
from core.contract.vocabulary import State
from core.errors import UserError
from core.tray import TraySpec, parse_tray_spec
from core.typedconfig import ConfigError, build, opt
from scene import random_truth


class ScenarioError(UserError):
    """A scenario that cannot be run; the message names the file and the key."""


FAULTS: dict[str, str] = {
    "sensor1": "camera-station sensor: '' (working), 'stuck_on' or 'dead'",
    "sensor2": "work-station sensor: '' (working), 'stuck_on' or 'dead'",
    "jam_at_mm": "an obstruction no tray's leading edge can pass, at this belt position (-1 clears it)",
    "motor_blocked": "the belt drive cannot turn (true/false)",
    "estop": "the e-stop mushroom button is pressed (true/false)",
    "supply_present": "a supply tray sits on the supply table (true/false)",
}
FAULT_ALLOWED: dict[str, str] = {  # the values each takes, as a bad value's message and the lab's listing say
    "sensor1": "'', 'stuck_on', 'dead'",
    "sensor2": "'', 'stuck_on', 'dead'",
    "jam_at_mm": "a belt position in mm, or -1 to clear",
    "motor_blocked": "true or false",
    "estop": "true or false",
    "supply_present": "true or false",
}
OPERATOR_ACTIONS: dict[str, str] = {  # the dashboard's command names, as the host's command API takes them
    "estop": "press E-STOP",
    "reset_alarm": "Reset alarm (releases the e-stop coil too)",
    "home": "Home the axes",
    "auto_on": "Start: auto on, the belt runs and trays flow",
    "pause": "Pause the job",
    "resume": "Resume the paused job",
    "stop": "Stop: finish the cell in hand, abandon the job",
    "set": "change parameters: values = { \"pick.picking_depth_mm\" = 38 }",
    "let_pass": "let the tray whose job was cut go with its cells undone",
}
OPERATOR_KEYS = ("at_s", "action", "when", "cells_done", "values")
ExtraFaults = Mapping[str, Callable[[Any], Any]]  # fault name -> checker (the value it takes, or UserError)


def fault_catalogue(values: Mapping[str, Any]) -> dict[str, dict]:
    """The world's faults for the lab's listing: {name: {value, allowed, doc, part}} (values: world.faults())."""
    return {name: {"value": values[name], "allowed": FAULT_ALLOWED[name], "doc": doc, "part": "world"}
            for name, doc in FAULTS.items()}


def check_fault(name: str, value: Any) -> Any:
    """The value a fault takes, or ScenarioError naming what is allowed."""
    if name not in FAULTS:
        raise ScenarioError(f"unknown fault {name!r}; faults: {', '.join(FAULTS)}")
    if name in ("sensor1", "sensor2"):
        if value not in SENSOR_FAULTS:
            raise ScenarioError(f"fault {name} = {value!r}: allowed {', '.join(repr(v) for v in SENSOR_FAULTS)}")
        return value
    if name == "jam_at_mm":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"fault jam_at_mm = {value!r}: a belt position in mm, or -1 to clear")
        return None if value < 0 else float(value)
    if not isinstance(value, bool):
        raise ScenarioError(f"fault {name} = {value!r}: true or false")
    return value


def _spec_text(value: str) -> str | None:
    if not value:
        return None
    try:
        parse_tray_spec(value)
    except UserError as exc:
        return str(exc)
    return None


@dataclass(frozen=True)
class TrayEntry:
    """One scripted tray."""

    spec: str = opt("", check=_spec_text, doc="tray spec (\"\" = the line's)")
    cells: str = opt("", doc="row-major letters H W E F (\"\" = drawn)")
    unqualified_pct: float = opt(15.0, min=0, max=100, unit="%")
    crossing_rate: float = opt(0.0, min=0, max=1)
    stage_days: float = opt(18.0, min=1, max=120, unit="d")
    moisture_pct: float = opt(61.0, min=0, max=100, unit="%")
    material: str = opt("black_plastic", choices=("black_plastic", "white_foam"))
    feed_at_s: float = opt(0.0, min=0, max=1e6, unit="s")
    lead_mm: float = opt(0.0, min=0, max=20000, unit="mm", doc="on_belt only: leading edge at power-up")


@dataclass(frozen=True)
class SourceEntry:
    trays: int = opt(0, min=0, max=100000, doc="seeded trays after the scripted ones")


@dataclass(frozen=True)
class SupplyEntry:
    spec: str = opt("", check=_spec_text, doc="supply tray spec (\"\" = the fed trays')")
    replace_s: float = opt(20.0, min=0, max=3600, unit="s")


@dataclass(frozen=True)
class OperatorEntry:
    """One operator action: at `at_s` on the PLC's clock, once the PLC is in state `when` (if given) with at least
    `cells_done` cells of its job worked; `values` are the configuration keys a `set` changes."""

    at_s: float
    action: str
    when: str = ""
    cells_done: int = 0
    values: tuple[tuple[str, Any], ...] = ()
    label: str = ""  # operator[i], for messages

    def describe(self) -> str:
        text = f"{self.label} at {self.at_s:g} s: {self.action}"
        if self.values:
            text += " " + ", ".join(f"{k} = {v!r}" for k, v in self.values)
        if self.when:
            text += f" (when {self.when}" + (f", {self.cells_done} cells done)" if self.cells_done else ")")
        return text


@dataclass(frozen=True)
class FaultEntry:
    """A fault set once the PLC is in state `when` (with `cells_done` cells of its job worked) at or after `at_s`:
    neither the world nor the emulator schedules it (their clocks know no states); the scenario's runner
    (`cullreplant demo --scenario`) sets it through the lab interface at that moment."""

    at_s: float
    name: str
    value: Any
    when: str = ""
    cells_done: int = 0
    label: str = ""

    @property
    def action(self) -> str:
        return f"fault {self.name} = {self.value!r}"

    def describe(self) -> str:
        text = f"{self.label} at {self.at_s:g} s: {self.action}"
        if self.when:
            text += f" (when {self.when}" + (f", {self.cells_done} cells done)" if self.cells_done else ")")
        return text


@dataclass(frozen=True)
class Scenario:
    name: str = "scenario"
    description: str = ""
    seed: int | None = None
    speed_factor: float | None = None
    trays: tuple[TrayEntry, ...] = ()
    on_belt: tuple[TrayEntry, ...] = ()
    source: SourceEntry = field(default_factory=SourceEntry)
    faults: tuple[tuple[float, str, Any], ...] = ()  # (at_s, name, value), in time order
    extra_faults: tuple[tuple[float, str, Any], ...] = ()  # the same for faults the world does not own (the PLC's)
    supply: SupplyEntry | None = None
    operators: tuple[OperatorEntry, ...] = ()  # in time order (file order among equal times)
    conditional_faults: tuple[FaultEntry, ...] = ()  # [[fault]] entries with `when`: set by the runner, in time order

    @property
    def tray_count(self) -> int:
        """Every tray the scenario puts on the line: scripted, already on the belt, and seeded."""
        return len(self.trays) + len(self.on_belt) + self.source.trays

    def plans(self, config: MachineConfig, rng: np.random.Generator) -> tuple[list[TrayPlan], list[tuple[float, TrayPlan]]]:
        """Scripted trays to feed and trays to place on the belt, with their truth drawn from rng where not given."""
        try:
            feed = [self._plan(config, entry, rng, f"tray[{i}]") for i, entry in enumerate(self.trays)]
            placed = [(entry.lead_mm, self._plan(config, entry, rng, f"on_belt[{i}]")) for i, entry in enumerate(self.on_belt)]
        except UserError as exc:
            raise ScenarioError(f"scenario {self.name}: {exc}") from None
        return feed, placed

    @staticmethod
    def _plan(config: MachineConfig, entry: TrayEntry, rng: np.random.Generator, what: str) -> TrayPlan:
        spec = line_spec(config, entry.spec)
        if entry.cells:
            truth = truth_from_letters(spec, entry.cells, rng, what=what)
        else:
            truth = tuple(random_truth(spec, rng, unqualified_fraction=entry.unqualified_pct / 100,
                                       stage_days=entry.stage_days, crossing_rate=entry.crossing_rate))
        return TrayPlan(spec, truth, entry.moisture_pct, entry.material, entry.feed_at_s, label=what)


def line_spec(config: MachineConfig, text: str = "") -> TraySpec:
    """A tray spec on this line's outer size (the scenario's, the bench's, or the line's own)."""
    return config.tray.tray_spec(text or config.conveyor.bench.tray_spec or None)


SCENARIO_KEYS = ("description", "seed", "speed_factor", "tray", "on_belt", "source", "fault", "supply", "operator")


def load_scenario(source: str | Path, *, text: str | None = None, bench: BenchWorldConfig | None = None,
                  extra_faults: ExtraFaults | None = None) -> Scenario:
    """A scenario from a TOML file (or its text, with `source` naming it in messages). `extra_faults`: faults
    of whoever runs the scenario besides the world (the emulator's PLC), checked here too."""
    name = str(source)
    if text is None:
        path = Path(source)
        if not path.is_file():
            raise ScenarioError(f"scenario {name}: file not found")
        try:
            text = path.read_text()
        except OSError as exc:
            raise ScenarioError(f"scenario {name}: cannot read: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario {name}: not valid TOML: {exc}") from None
    try:
        return _parse(name, data, bench or BenchWorldConfig(), extra_faults or {})
    except (ConfigError, SourceError) as exc:
        raise ScenarioError(f"scenario {name}: {exc}") from None


def _parse(name: str, data: dict, bench: BenchWorldConfig, extra: ExtraFaults) -> Scenario:
    unknown = [k for k in data if k not in SCENARIO_KEYS]
    if unknown:
        raise ScenarioError(f"scenario {name}: unknown key {unknown[0]!r}; keys: {', '.join(SCENARIO_KEYS)}")
    base = TrayEntry(unqualified_pct=bench.unqualified_pct, crossing_rate=bench.crossing_rate,
                     moisture_pct=bench.moisture_pct, material=bench.material)
    trays = tuple(build(TrayEntry, _table(name, "tray", i, t), prefix=f"tray[{i}].", base=base)
                  for i, t in enumerate(_list(name, data, "tray")))
    on_belt = tuple(build(TrayEntry, _table(name, "on_belt", i, t), prefix=f"on_belt[{i}].", base=base)
                    for i, t in enumerate(_list(name, data, "on_belt")))
    faults, extra_faults, conditional = [], [], []
    for i, entry in enumerate(_list(name, data, "fault")):
        entry = dict(_table(name, "fault", i, entry))
        at_s = entry.pop("at_s", None)
        if isinstance(at_s, bool) or not isinstance(at_s, (int, float)) or at_s < 0:
            raise ScenarioError(f"scenario {name}: fault[{i}].at_s must be a time >= 0 s, got {at_s!r}")
        when, cells_done = entry.pop("when", ""), entry.pop("cells_done", 0)
        if when or cells_done:
            _check_condition(f"scenario {name}: fault[{i}]", when, cells_done)
        if len(entry) != 1:
            raise ScenarioError(f"scenario {name}: fault[{i}] must set exactly one of {', '.join([*FAULTS, *extra])} "
                                "(besides at_s)")
        (fault, value), = entry.items()
        try:
            if fault in extra:
                checked, target = extra[fault](value), extra_faults
            elif extra and fault not in FAULTS:
                raise ScenarioError(f"unknown fault {fault!r}; faults: {', '.join([*FAULTS, *extra])}")
            else:
                checked, target = check_fault(fault, value), faults
        except UserError as exc:
            raise ScenarioError(f"scenario {name}: fault[{i}]: {exc}") from None
        if when or cells_done:  # set by the scenario's runner through the lab interface, not scheduled by time alone
            conditional.append(FaultEntry(float(at_s), fault, checked, when, cells_done, f"fault[{i}]"))
        else:
            target.append((float(at_s), fault, checked))
    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ScenarioError(f"scenario {name}: seed must be a whole number >= 0, got {seed!r}")
    speed = data.get("speed_factor")
    if speed is not None and (isinstance(speed, bool) or not isinstance(speed, (int, float)) or not 0 <= speed <= 1000):
        raise ScenarioError(f"scenario {name}: speed_factor must be 0 .. 1000, got {speed!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError(f"scenario {name}: description must be a string")
    return Scenario(
        name=Path(name).name,
        description=description,
        seed=seed,
        speed_factor=None if speed is None else float(speed),
        trays=trays,
        on_belt=on_belt,
        source=build(SourceEntry, _table(name, "source", None, data.get("source", {})), prefix="source."),
        faults=tuple(sorted(faults, key=lambda f: f[0])),
        extra_faults=tuple(sorted(extra_faults, key=lambda f: f[0])),
        supply=build(SupplyEntry, _table(name, "supply", None, data["supply"]), prefix="supply.") if "supply" in data else None,
        conditional_faults=tuple(sorted(conditional, key=lambda f: f.at_s)),
        operators=tuple(sorted((_operator(name, i, _table(name, "operator", i, entry))
                                for i, entry in enumerate(_list(name, data, "operator"))), key=lambda o: o.at_s)),
    )


def _operator(name: str, index: int, entry: dict) -> OperatorEntry:
    where = f"scenario {name}: operator[{index}]"
    unknown = [k for k in entry if k not in OPERATOR_KEYS]
    if unknown:
        raise ScenarioError(f"{where}: unknown key {unknown[0]!r}; keys: {', '.join(OPERATOR_KEYS)}")
    at_s = entry.get("at_s")
    if isinstance(at_s, bool) or not isinstance(at_s, (int, float)) or at_s < 0:
        raise ScenarioError(f"{where}.at_s must be a time >= 0 s on the PLC's clock, got {at_s!r}")
    action = entry.get("action")
    if action not in OPERATOR_ACTIONS:
        raise ScenarioError(f"{where}.action = {action!r}: one of {', '.join(OPERATOR_ACTIONS)}")
    when, cells_done = entry.get("when", ""), entry.get("cells_done", 0)
    _check_condition(where, when, cells_done)
    values = entry.get("values")
    if action == "set":
        if not isinstance(values, dict) or not values:
            raise ScenarioError(f"{where}: action \"set\" needs values = {{ \"section.option\" = value, ... }}")
        _check_settings(where, values)
    elif values is not None:
        raise ScenarioError(f"{where}.values: only action \"set\" takes values")
    return OperatorEntry(float(at_s), action, when, cells_done, tuple((values or {}).items()), f"operator[{index}]")


def _check_condition(where: str, when: Any, cells_done: Any) -> None:
    if when and when not in State.__members__:
        raise ScenarioError(f"{where}.when = {when!r}: a PLC state, one of {', '.join(State.__members__)}")
    if isinstance(cells_done, bool) or not isinstance(cells_done, int) or cells_done < 0:
        raise ScenarioError(f"{where}.cells_done must be a whole number >= 0, got {cells_done!r}")
    if cells_done and when != "AUTO_WORKING":
        raise ScenarioError(f"{where}.cells_done needs when = \"AUTO_WORKING\" (cells are done while a job runs)")


def _check_settings(where: str, values: dict) -> None:
    """Each key a configuration option and each value one it takes (the host checks again that it may change it)."""
    nested: dict[str, Any] = {}
    for key, value in values.items():
        *sections, option = key.split(".")
        if not sections:
            raise ScenarioError(f"{where}.values: {key!r} is not a configuration key (section.option, e.g. pick.picking_depth_mm)")
        node = nested
        for section in sections:
            node = node.setdefault(section, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"{where}.values: {key!r} is not a configuration key")
        node[option] = value
    try:
        build(MachineConfig, nested)
    except ConfigError as exc:
        raise ScenarioError(f"{where}.values: {exc}") from None


def _list(name: str, data: dict, key: str) -> list:
    value = data.get(key, [])
    if not isinstance(value, list):
        raise ScenarioError(f"scenario {name}: {key} must be an array of tables [[{key}]]")
    return value


def _table(name: str, key: str, index: int | None, value: Any) -> dict:
    if not isinstance(value, dict):
        where = f"{key}[{index}]" if index is not None else key
        raise ScenarioError(f"scenario {name}: {where} must be a table")
    return value


def with_bench_options(config: MachineConfig, *, trays: int | None = None, scenario: str | None = None) -> MachineConfig:
    """The configuration with `cullreplant emulator --trays N --scenario F` applied (checked like the file)."""
    bench: dict[str, Any] = {}
    if trays is not None:
        bench["trays"] = trays
    if scenario is not None:
        if not Path(scenario).is_file():
            raise ScenarioError(f"scenario {scenario}: file not found")
        bench["scenario"] = str(Path(scenario).resolve())
    if not bench:
        return config
    return build(type(config), {"conveyor": {"bench": bench}}, base=config)
