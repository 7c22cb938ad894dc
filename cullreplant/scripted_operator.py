"""A scenario's [[operator]] entries performed through the host's command API, on the PLC's clock.

conveyor.scenario only describes them (the bench world has no host to act through); this runner, in the
package that wires the host and the emulator together, is the operator by the machine: it waits for each
entry's time on the PLC's clock (and its `when` state and `cells_done`), gives the command as the dashboard
would (`HostService.command`, or `set_parameters` for `set`), and then waits for the machine to show the
command took effect before the next entry, as a person watching the machine would. Each action is logged with
the PLC time it was given at, the answer and, when the machine did not follow, why.

The same runner sets a scenario's conditional faults ([[fault]] entries with `when`): neither the world nor the
emulator can time those (their schedules know clocks, not states), so they go through the lab interface, as a
person at the bench would set them, in a runner of their own beside the operator's.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from conveyor.scenario import FaultEntry, OperatorEntry
from core.contract.vocabulary import State
from core.errors import UserError

SETTLE_TIMEOUT_S = 120.0  # wall seconds the machine gets to show an action took effect (homing at real time included)
WAIT_TIMEOUT_S = 600.0  # wall seconds an entry waits for its `when` state before it is given up


def _settled(action: str) -> Callable[[State], bool] | None:
    """The machine state that shows an action took effect (None: nothing to wait for)."""
    return {
        "estop": lambda s: s == State.ESTOP,
        "reset_alarm": lambda s: s not in (State.ESTOP, State.ALARM),
        "home": lambda s: s == State.IDLE,
        "auto_on": lambda s: s.is_auto,
        "pause": lambda s: s == State.PAUSED,
        "resume": lambda s: s != State.PAUSED,
        "stop": lambda s: s != State.AUTO_WORKING,
    }.get(action)


class ScriptedOperator:
    """Runs the entries in a thread; `log` holds one dict per entry given, `done` is set after the last."""

    def __init__(self, service, entries: tuple[OperatorEntry | FaultEntry, ...], *, say: Callable[[str], None] = lambda _: None,
                 inject: Callable[[str, object], None] | None = None):
        self.service = service
        self.entries = entries
        self.say = say
        self.inject = inject  # sets a bench fault now (the lab interface): for FaultEntry
        self.log: list[dict] = []
        self.done = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._clock_offset_s = 0.0
        self._last_ms: int | None = None

    def start(self) -> ScriptedOperator:
        if not self.entries:
            self.done.set()
            return self
        self._thread = threading.Thread(target=self._run, name="scripted-operator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)

    # --- the PLC's clock ----------------------------------------------------------------------
    def plc_s(self, view) -> float:
        """Seconds on the PLC's clock since the emulator started; a clock that restarts (a power cycle) goes on
        from where it was, so later entries keep their meaning."""
        ms = view.status.plc_time_ms
        if self._last_ms is not None and ms < self._last_ms:
            self._clock_offset_s += self._last_ms / 1000
        self._last_ms = ms
        return self._clock_offset_s + ms / 1000

    # --- running ------------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            for entry in self.entries:
                if self._stop.is_set():
                    return
                self.log.append(self._perform(entry))
        finally:
            self.done.set()

    def _wait(self, predicate, timeout_s: float):
        """The first reading for which predicate(view) holds while the link is up, or None (timeout or stop)."""
        deadline = time.monotonic() + timeout_s
        plc = self.service.plc
        while not self._stop.is_set() and time.monotonic() < deadline:
            view = plc.wait_for(lambda v: plc.health.ok and predicate(v), min(1.0, max(0.0, deadline - time.monotonic())))
            if view is not None:
                return view
        return None

    def _ready(self, entry: OperatorEntry | FaultEntry, view) -> bool:
        if self.plc_s(view) < entry.at_s:
            return False
        if entry.when and view.status.state != State[entry.when]:
            return False
        if entry.cells_done and view.status.cells_done < entry.cells_done:
            return False
        if entry.action == "let_pass":  # the host must have seen the job cut before a tray can be let pass
            hand = self.service.line.tray_in_hand()
            return hand is not None and hand["phase"] == "interrupted"
        return True

    def _perform(self, entry: OperatorEntry | FaultEntry) -> dict:
        row = {"entry": entry.label, "at_s": entry.at_s, "action": entry.action}
        view = self._wait(lambda v: self._ready(entry, v), WAIT_TIMEOUT_S)
        if view is None:
            row.update(ok=False, result="NOT_GIVEN", message=f"never reached: {entry.describe()}")
            self.say(f"{_who(entry)}: {row['message']}")
            return row
        row["plc_s"] = round(self.plc_s(view), 3)
        row["state_before"] = view.status.state.name
        if isinstance(entry, FaultEntry):
            try:
                self.inject(entry.name, entry.value)
                row.update(ok=True, result="SET", message=f"{entry.name} = {entry.value!r}, job cells done {view.status.cells_done}")
            except UserError as exc:
                row.update(ok=False, result="REFUSED", message=str(exc))
        elif entry.action == "set":
            try:
                changed = self.service.set_parameters(dict(entry.values), user="scenario operator")
                row.update(ok=True, result="SAVED", message=", ".join(f"{k}: {c['old']} -> {c['new']}" for k, c in changed.items())
                           or "no change")
            except UserError as exc:
                row.update(ok=False, result="REFUSED", message=str(exc))
        else:
            answer = self.service.command(entry.action, user="scenario operator")
            row.update(ok=answer.ok, result=answer.result, message=answer.message)
            settled = _settled(entry.action)
            if answer.ok and settled is not None:
                after = self._wait(lambda v: settled(v.status.state), SETTLE_TIMEOUT_S)
                row["state_after"] = after.status.state.name if after is not None else None
                if after is None:
                    row.update(ok=False, message=f"{answer.message}; the machine did not follow in {SETTLE_TIMEOUT_S:g} s")
        self.say(f"{_who(entry)} at PLC {row['plc_s']:.1f} s: {entry.action} -> {row['result']} ({row['message']})")
        return row


def _who(entry) -> str:
    return "bench" if isinstance(entry, FaultEntry) else "operator"
