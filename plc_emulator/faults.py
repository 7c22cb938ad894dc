"""Fault injection for the bench: what breaks on a real line, made to break on purpose.

- an axis stalls (the carriage is blocked: the move never comes into position, MOVE_TIMEOUT),
  loses steps (the closed-loop driver alarms, MISSED_STEPS), or its home switch dies or sticks
  (HOMING_FAILED);
- the jaw sticks (JAW_FAULT);
- a sensor input is stuck on or dead (the conveyor logic then raises SENSOR*_STUCK or a jam);
- bus replies are slowed or dropped: the Modbus and CANopen adapters ask `bus_reply()` for every
  request they are about to answer, so the host's timeouts and retries can be tested;
- the PLC loses power and boots again (`power_cycle`): the runtime's memory is lost (the runtime's
  own reset, PlcRuntime.power_up), the bench world stays as it physically is; while it boots the PLC
  neither scans its program nor carries out or answers a request, and the bus connections open at
  the power cut are closed at their next request, as a rebooted PLC's TCP stack resets them;
- any of these at a time (`set_schedule`, for scenario files): the runtime calls `tick(now_s)` every scan.
Forced pick failures belong to the plant (core.pick_model.PickPhysics.force_failures), since
only the plant knows what the jaw really holds. plc_emulator.bench_faults names all of them for
the lab interface and the command line.
"""

from __future__ import annotations

import dataclasses
import random
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from core.errors import UserError
from core.plant_io import PlantInputs
from plc_emulator.gantry import Gantry

# injectable inputs: fault name -> PlantInputs field
SENSORS = {
    "sensor1": "sensor1",
    "sensor2": "sensor2",
    "jaw_gripping": "jaw_gripping",
    "supply_present": "supply_present",
    "belt_moving": "belt_moving",
    "estop_input": "estop_pressed",
}


class FaultError(UserError):
    """A fault that does not exist; the message lists what can be injected."""


@dataclass(frozen=True)
class BusReply:
    drop: bool  # do not answer this request at all
    delay_s: float  # answer after this long
    execute: bool = True  # False: the request is not carried out either (the PLC is booting)


BOOTING = BusReply(True, 0.0, False)


class ReplyFaults(Protocol):
    """What a bus adapter asks before answering a request (Faults below)."""

    def bus_reply(self) -> BusReply: ...


class Faults:
    def __init__(self, gantry: Gantry, seed: int = 0) -> None:
        self._gantry = gantry
        self._lock = threading.Lock()
        self._inputs: dict[str, bool] = {}
        self._rng = random.Random(seed)
        self.bus_delay_s = 0.0
        self.bus_drop_next = 0
        self.bus_drop_probability = 0.0
        self.replies_dropped = 0  # since start: lets a test see that the faults were really met
        self.replies_delayed = 0
        self._due: list[tuple[float, Any, Callable[[], None]]] = []  # (PLC time, what, action)
        self.power_cycles = 0  # since start; a bus connection opened before the last one is closed (tcp.Connection)
        self._booted_at = 0.0  # wall-clock (monotonic) time at which the PLC is booted again
        self.on_power_cycle: Callable[[], None] | None = None  # the runtime's reset (PlcRuntime.power_up)

    # ---- axes and jaw --------------------------------------------------------------------
    def _axis(self, name: str):
        try:
            return self._gantry.axes[name]
        except KeyError:
            raise FaultError(f"no axis {name!r}; axes are x, y, z") from None

    def stall_axis(self, axis: str, stalled: bool = True) -> None:
        self._axis(axis).drive.stalled = stalled

    def missed_steps(self, axis: str, steps: int) -> None:
        if steps < 0:
            raise FaultError("missed steps must be a count >= 0 (0 cancels the pending ones)")
        self._axis(axis).drive.inject_missed_steps(steps)

    def home_switch(self, axis: str, state: str) -> None:
        """state: 'ok', 'dead' (never trips) or 'stuck' (always on)."""
        values = {"ok": None, "dead": False, "stuck": True}
        if state not in values:
            raise FaultError(f"home switch state {state!r}: use ok, dead or stuck")
        self._axis(axis).drive.home_switch_fault = values[state]

    def is_stalled(self, axis: str) -> bool:
        return self._axis(axis).drive.stalled

    def home_switch_state(self, axis: str) -> str:
        """'ok', 'dead' or 'stuck'."""
        return {None: "ok", False: "dead", True: "stuck"}[self._axis(axis).drive.home_switch_fault]

    def pending_missed_steps(self, axis: str) -> int:
        return self._axis(axis).drive.pending_missed_steps

    def jaw_stuck(self, stuck: bool = True) -> None:
        self._gantry.jaw.stuck = stuck

    def is_jaw_stuck(self) -> bool:
        return self._gantry.jaw.stuck

    # ---- sensor inputs -----------------------------------------------------------------------
    def sensor(self, name: str, state: str) -> None:
        """state: 'ok', 'stuck' (reads on) or 'dead' (reads off)."""
        if name not in SENSORS:
            raise FaultError(f"no input {name!r}; inputs are {', '.join(SENSORS)}")
        if state not in ("ok", "stuck", "dead"):
            raise FaultError(f"input state {state!r}: use ok, stuck or dead")
        with self._lock:
            if state == "ok":
                self._inputs.pop(SENSORS[name], None)
            else:
                self._inputs[SENSORS[name]] = state == "stuck"

    def input_state(self, name: str) -> str:
        """'ok', 'stuck' or 'dead' for an injectable input."""
        with self._lock:
            value = self._inputs.get(SENSORS[name])
        return "ok" if value is None else ("stuck" if value else "dead")

    def apply(self, inputs: PlantInputs) -> PlantInputs:
        if not self._inputs:
            return inputs
        with self._lock:
            return dataclasses.replace(inputs, **self._inputs)

    # ---- bus ------------------------------------------------------------------------------------
    def slow_bus(self, delay_s: float) -> None:
        if not 0 <= delay_s <= 60:
            raise FaultError("bus reply delay must lie in 0 .. 60 s")
        self.bus_delay_s = delay_s

    def drop_bus_replies(self, count: int = 0, probability: float = 0.0) -> None:
        if count < 0 or not 0 <= probability <= 1:
            raise FaultError("drop count must be >= 0 and probability in 0 .. 1")
        with self._lock:
            self.bus_drop_next = count
            self.bus_drop_probability = probability

    def bus_reply(self) -> BusReply:
        """For the bus adapters: what to do with the reply to the request in hand."""
        if self.booting():
            return BOOTING
        with self._lock:
            drop = False
            if self.bus_drop_next > 0:
                self.bus_drop_next -= 1
                drop = True
            elif self.bus_drop_probability and self._rng.random() < self.bus_drop_probability:
                drop = True
            self.replies_dropped += drop
            self.replies_delayed += bool(self.bus_delay_s) and not drop
            return BusReply(drop, self.bus_delay_s)

    # ---- power --------------------------------------------------------------------------------
    def power_cycle(self, boot_s: float = 0.0) -> None:
        """Cut the PLC's power and boot it again for `boot_s` seconds of wall-clock time (the host lives in the real
        world: a boot takes its seconds whatever the speed factor). The runtime's memory is lost at once."""
        if not 0 <= boot_s <= 60:
            raise FaultError("boot time must lie in 0 .. 60 s")
        with self._lock:
            self.power_cycles += 1
            self._booted_at = time.monotonic() + boot_s
        if self.on_power_cycle is not None:
            self.on_power_cycle()

    def booting(self) -> bool:
        return time.monotonic() < self._booted_at

    def boot_left_s(self) -> float:
        """Seconds until the PLC has booted (0: it runs)."""
        return round(max(0.0, self._booted_at - time.monotonic()), 3)

    # ---- at a time ------------------------------------------------------------------------------
    def set_schedule(self, entries: Sequence[tuple[float, Any, Callable[[], None]]]) -> None:
        """From now on: (PLC time, what, action) — `action` runs in the first scan at or after that time, equal
        times in the order given. Replaces what was scheduled before."""
        with self._lock:
            self._due = sorted(entries, key=lambda e: e[0])  # stable: equal times keep their order

    def scheduled(self) -> list[tuple[float, Any]]:
        with self._lock:
            return [(at_s, what) for at_s, what, _ in self._due]

    def tick(self, now_s: float) -> None:
        """From the scan: the scheduled faults that are due (outside the lock: they call the setters above)."""
        if not self._due:
            return
        with self._lock:
            due = [e for e in self._due if e[0] <= now_s + 1e-9]
            self._due = self._due[len(due):]
        for _, _, action in due:
            action()

    def clear(self) -> None:
        """Every fault off."""
        for axis in self._gantry.axes.values():
            axis.drive.stalled = False
            axis.drive.home_switch_fault = None
            axis.drive.inject_missed_steps(0)
        self._gantry.jaw.stuck = False
        with self._lock:
            self._inputs.clear()
            self.bus_delay_s = 0.0
            self.bus_drop_next = 0
            self.bus_drop_probability = 0.0
            self._due.clear()
            self._booted_at = 0.0

    def active(self) -> dict:
        return {
            "stalled_axes": [n for n, a in self._gantry.axes.items() if a.drive.stalled],
            "home_switches": {n: a.drive.home_switch_fault for n, a in self._gantry.axes.items()
                              if a.drive.home_switch_fault is not None},
            "jaw_stuck": self._gantry.jaw.stuck,
            "inputs": dict(self._inputs),
            "bus_delay_s": self.bus_delay_s,
            "bus_drop_next": self.bus_drop_next,
            "bus_drop_probability": self.bus_drop_probability,
            "boot_left_s": self.boot_left_s(),
        }
