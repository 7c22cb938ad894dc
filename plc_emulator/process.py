"""The emulator process: PlcRuntime + the bench world + the bus servers + the bench camera/lab server.

This is the box a PLC integrator talks to. It owns no logic of its own: it composes the
controller (plc_emulator.runtime), the plant it controls (conveyor.world.BenchWorld), the
bus adapters over the point binding, and the conveyor engineer's lab HTTP server, and runs
until stopped. Everything binds 127.0.0.1 unless told otherwise. The bench faults (world and
PLC, plc_emulator.bench_faults) are one board: set at start-up (`--fault`), by a scenario file's
[[fault]] entries, or over the lab interface; the bus adapters consult the runtime's for every reply.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
from dataclasses import dataclass, field
from typing import Any

from conveyor.scenario import load_scenario
from conveyor.world import BenchWorld
from core.config import MachineConfig
from core.errors import UserError
from plc_emulator.bench_faults import PLC_FAULTS, BenchFaults
from plc_emulator.binding import RuntimeBinding
from plc_emulator.canopen_slave import CanopenSlave
from plc_emulator.modbus_server import ModbusService, RtuLine
from plc_emulator.runtime import PlcRuntime

log = logging.getLogger(__name__)

# The bus threads wait for the GIL behind a scan loop that runs flat out (speed factor 0): at the default 5 ms switch
# interval each of a request's few GIL hand-overs could cost that much (issue 17); 0.5 ms bounds them.
BUS_SWITCH_INTERVAL_S = 0.0005


@dataclass(frozen=True)
class EmulatorPlan:
    """What to start: addresses already parsed and checked."""

    modbus_tcp: tuple[str, int] | None = None
    modbus_rtu: RtuLine | None = None
    canopen: tuple[str, str, int] | None = None  # interface, channel, node
    lab_http: tuple[str, int] | None = None
    speed_factor: float = 1.0
    seed: int = 0
    bus_options: dict = field(default_factory=dict)
    faults: tuple[tuple[str, Any], ...] = ()  # (name, value) set at start-up, in order, already checked


def parse_host_port(text: str, what: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = "127.0.0.1", text
    if not port.isdigit() or not 0 <= int(port) < 65536:
        raise UserError(f"{what} {text!r}: expected HOST:PORT (e.g. 127.0.0.1:5020)")
    return host or "127.0.0.1", int(port)


def _build_runtime(config: MachineConfig, seed: int) -> tuple[PlcRuntime, BenchWorld]:
    """The controller over the bench world it controls; they share nothing but the plant I/O image. A scenario
    file may schedule the PLC's faults too, so it is read here, where they are known."""
    bench = config.conveyor.bench
    scenario = None
    if bench.scenario:
        scenario = load_scenario(bench.scenario, bench=bench, extra_faults={n: f.check for n, f in PLC_FAULTS.items()})
    world = BenchWorld(config, scenario, seed=seed)
    return PlcRuntime(config, world, seed=seed), world


class Emulator:
    """Start everything in order, stop it in reverse; `ports` tells where each server really listens."""

    def __init__(self, config: MachineConfig, plan: EmulatorPlan, *, runtime: PlcRuntime | None = None,
                 world: BenchWorld | None = None):
        self.config, self.plan = config, plan
        self.runtime, self.world = runtime, world
        self.binding: RuntimeBinding | None = None
        self.modbus: ModbusService | None = None
        self.canopen: CanopenSlave | None = None
        self.faults: BenchFaults | None = None
        self.lab = None
        self._started: list = []

    def start(self) -> Emulator:
        try:
            if self.runtime is None:
                self.runtime, self.world = _build_runtime(self.config, self.plan.seed)
            self._set_up_faults()
            sys.setswitchinterval(BUS_SWITCH_INTERVAL_S)
            self.runtime.set_speed_factor(self.plan.speed_factor)
            self.runtime.start()
            self._started.append(self.runtime.stop)
            self.binding = RuntimeBinding(self.runtime, word_order=self.config.bus.word_order)
            if self.plan.modbus_tcp or self.plan.modbus_rtu:
                self.modbus = ModbusService(self.binding, tcp=self.plan.modbus_tcp, rtu=self.plan.modbus_rtu,
                                            unit_id=self.config.bus.unit_id, faults=self.runtime.faults,
                                            scan_stamp=self.runtime.status).start()
                self._started.append(self.modbus.stop)
            if self.plan.canopen:
                interface, channel, node = self.plan.canopen
                self.canopen = CanopenSlave(self.binding, interface=interface, channel=channel, node_id=node,
                                            bus_options=self.plan.bus_options, faults=self.runtime.faults).start()
                self._started.append(self.canopen.stop)
            if self.plan.lab_http and self.world is not None:
                self._start_lab()
        except BaseException:
            self.stop()
            raise
        return self

    def _set_up_faults(self) -> None:
        """The fault board; the start-up faults, then the scenario's PLC faults scheduled from PLC time now."""
        self.faults = BenchFaults(self.world, self.runtime)
        for name, value in self.plan.faults:
            self.faults.set(name, value)
        scenario = getattr(self.world, "scenario", None)
        if scenario is not None and scenario.extra_faults:
            self.faults.schedule(scenario.extra_faults)

    def _start_lab(self) -> None:
        from conveyor.lab_server import LabServer  # Flask: only when the lab interface is asked for

        host, port = self.plan.lab_http
        self.lab = LabServer(self.world, host=host, port=port, speed=self.runtime, faults=self.faults).start()
        self._started.append(self.lab.stop)

    def describe(self) -> list[str]:
        lines = []
        if self.modbus and self.modbus.tcp_address:
            host, port = self.modbus.tcp_address
            lines.append(f"Modbus TCP  modbus-tcp://{host}:{port}  unit {self.config.bus.unit_id}")
        if self.plan.modbus_rtu:
            r = self.plan.modbus_rtu
            lines.append(f"Modbus RTU  {r.device} {r.baudrate} 8{r.parity}1  unit {self.config.bus.unit_id}")
        if self.plan.canopen:
            interface, channel, node = self.plan.canopen
            lines.append(f"CANopen     {interface}:{channel} node {node}")
        if self.lab is not None:
            lines.append(f"lab/camera  http://{self.plan.lab_http[0]}:{self.lab.port}/")
        if self.plan.faults:
            lines.append("faults      " + ", ".join(f"{name}={value!r}" for name, value in self.plan.faults))
        return lines

    def stop(self) -> None:
        while self._started:
            stop = self._started.pop()
            try:
                stop()
            except Exception:  # stop the rest regardless
                log.exception("stopping %s failed", stop)

    def run_until_signalled(self) -> None:
        done = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: done.set())
        done.wait()
