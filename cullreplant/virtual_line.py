"""The virtual line: the emulator (PLC runtime, bench world, Modbus TCP, bench camera) in this process on free
loopback ports, and a HostService connected to it over the bus, as on a real machine.

The dashboard's tests and benchmarks run against it; nothing in it stands in for the host. It lives here
because it wires the emulator and the host together, which only the `cullreplant` package may do.
"""

from __future__ import annotations

import time
from pathlib import Path

from core.config import MachineConfig, load_config
from host.service import HostService


def line_config(**sections) -> MachineConfig:
    """The default machine at real time (speed factor 1) without verification, optionally with overrides."""
    overrides = {"plc": {"speed_factor": 1.0}, "cull": {"verify_rounds": 0}}
    for key, value in sections.items():
        overrides.setdefault(key, {}).update(value)
    return load_config(overrides=overrides)


class LiveHost:
    """Emulator + HostService; `stop()` in reverse order."""

    def __init__(self, folder: Path, config: MachineConfig | None = None):
        from plc_emulator.process import Emulator, EmulatorPlan

        self.config = config or line_config()
        speed = self.config.plc.speed_factor
        plan = EmulatorPlan(modbus_tcp=("127.0.0.1", 0), lab_http=("127.0.0.1", 0), speed_factor=speed,
                            seed=self.config.plc.seed)
        self.emulator = Emulator(self.config, plan).start()
        modbus_port = self.emulator.modbus.tcp_address[1]
        lab_port = self.emulator.lab.port
        self.service = HostService(
            self.config, plc_url=f"modbus-tcp://127.0.0.1:{modbus_port}",
            camera_source=f"snapshot+http://127.0.0.1:{lab_port}/captures/{{capture_seq}}.jpg",
            db_path=str(folder / "records.db"), image_dir=str(folder / "images"),
        ).start()
        self.wait(lambda: self.service.plc.health.ok and self.state() is not None, 20, "the host's PLC link")

    @property
    def runtime(self):
        return self.emulator.runtime

    def state(self) -> str | None:
        machine = self.service.snapshot().get("machine")
        return machine["state"] if machine else None

    def wait(self, predicate, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.05)
        raise TimeoutError(f"{what}: not reached in {timeout_s} s (PLC {self.runtime.status().state.name})")

    def stop(self) -> None:
        self.service.stop()
        self.emulator.stop()
