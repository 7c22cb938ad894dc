"""The host's side of the PLC link: connect with backoff, heartbeat, status at the configured rate.

One thread owns the reading: it beats the host heartbeat, reads the PLC's status (and its
per-cell results, parameters and inputs less often) at `bus.status_rate_hz` (>= 10 Hz), and
publishes each reading as an immutable `PlcView` for the line and the dashboard to wait on.
When the bus fails it marks the link down, raises the host alarm, and reconnects with
exponential backoff; the PLC's state after the reconnect is the truth the line resumes from.
A PLC whose heartbeat stops changing (stopped scanning, frozen adapter) counts as down too.

Commands go through the bus client's sequence-number handshake (a write is never repeated).
Where the transport allows a second connection (Modbus TCP), the heartbeat and the e-stop use
it, from their own thread: a command waiting for its acknowledgement, or a busy host CPU
stalling the reading loop, then never starves the PLC's watchdog, and an e-stop goes out at once.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from core.contract.status import PlcStatus
from core.contract.vocabulary import Command, CommandResult, State
from core.errors import UserError
from host.alarms import host_alarm
from host.links import Backoff, LinkHealth
from host.records import Records

if TYPE_CHECKING:
    from host.bus.codec import CellResults

log = logging.getLogger(__name__)

PLC_STALL_S = 2.0  # no plc_heartbeat change for this long: the PLC is not scanning
SIDE_BEAT_S = 0.1  # heartbeat period on the side connection (the PLC's watchdog counts wall-clock time too)


class PlcUnavailable(UserError):
    """The PLC link is down; the message says since when and why."""


@dataclass(frozen=True)
class PlcView:
    """One reading of the PLC, as the host last saw it."""

    status: PlcStatus
    cells: CellResults | None  # None until read
    parameters: dict = field(default_factory=dict)  # PLC parameter names (x_speed_mm_s, ...) -> value in force
    inputs: dict = field(default_factory=dict)
    estop_coil: bool | None = None
    connection: int = 0  # increments on every (re)connection: a new connection means re-check everything
    t_s: float = 0.0  # wall clock of the reading
    epoch: int = 0  # commands sent before this reading was taken (a reading older than a command is stale for it)

    @property
    def state(self) -> State:
        return self.status.state


class PlcLink:
    def __init__(self, url: str, records: Records, *, status_rate_hz: float = 20.0, reconnect_max_s: float = 10.0,
                 heartbeat_every_s: float = 0.2, connect: Callable | None = None):
        if connect is None:
            from host.bus import connect
        self.url = url
        self.health = LinkHealth("plc", url)
        self._connect = connect
        self._records = records
        self._period_s = 1.0 / max(status_rate_hz, 10.0)
        self._heartbeat_every_s = heartbeat_every_s
        self._backoff = Backoff(first_s=0.1, max_s=reconnect_max_s)
        self._client = None
        self._side = None
        self._client_lock = threading.RLock()
        self._view: PlcView | None = None
        self._changed = threading.Condition()
        self._readings = 0
        self._connections = 0
        self._epoch = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._beater: threading.Thread | None = None
        self._side_lock = threading.Lock()
        self._last_beat = 0.0
        self._slow_due = 0.0
        self._estop_pending = False
        self.reads_per_s = 0.0

    # --- lifetime ---------------------------------------------------------------------------
    def start(self) -> None:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="plc-link", daemon=True)
            self._thread.start()
            self._beater = threading.Thread(target=self._beat_loop, name="plc-heartbeat", daemon=True)
            self._beater.start()

    def stop(self) -> None:
        self._stop.set()
        for thread in (self._thread, self._beater):
            if thread is not None:
                thread.join(5)
        self._thread = self._beater = None
        with self._client_lock:
            self._drop_client()

    # --- what the others use -----------------------------------------------------------------
    @property
    def view(self) -> PlcView | None:
        return self._view

    @property
    def readings(self) -> int:
        return self._readings

    def wait_reading(self, after: int, timeout_s: float) -> int:
        """Block until a reading newer than `after` (or the timeout); returns the reading count."""
        with self._changed:
            self._changed.wait_for(lambda: self._readings > after or self._stop.is_set(), timeout_s)
            return self._readings

    def wait_for(self, predicate: Callable[[PlcView], bool], timeout_s: float) -> PlcView | None:
        """The current or first later reading for which predicate holds, or None after timeout_s."""
        deadline = time.monotonic() + timeout_s
        seen = -1
        with self._changed:
            while not self._stop.is_set():
                if self._readings != seen:
                    seen = self._readings
                    if self._view is not None and predicate(self._view):
                        return self._view
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._changed.wait(min(left, 0.5))
        return None

    def call(self, what: str, function: Callable):
        """Run `function(client)` on the connected client; PlcUnavailable if the link is down."""
        from host.bus import BusError

        with self._client_lock:
            client = self._client
            if client is None:
                raise PlcUnavailable(f"PLC at {self.url} is not connected: {self.health.to_dict()['last_error']}")
            try:
                return function(client)
            except BusError as exc:
                if _is_link_failure(exc):
                    self._lost(f"{what}: {exc}")
                raise
            finally:
                self._epoch += 1

    @property
    def epoch(self) -> int:
        """Commands sent so far: readings with an epoch at least this were taken after all of them."""
        return self._epoch

    def command(self, command: Command, *, args: dict | None = None) -> CommandResult:
        args = args or {}
        if command == Command.JOG:
            return self.call("JOG", lambda c: c.jog(args["axis"], float(args["distance_mm"])))
        return self.call(command.name, lambda c: c.send_command(command))

    def estop(self) -> None:
        """Set the e-stop coil now: over the spare connection if there is one, else through the main client."""
        from host.bus import BusError

        self._estop_pending = True
        with self._side_lock:
            client = self._side
            if client is not None:
                try:
                    client.set_estop(True)
                    self._estop_pending = False
                    return
                except BusError:
                    pass
        self.call("ESTOP", lambda c: c.set_estop(True))
        self._estop_pending = False

    def release_estop_coil(self) -> None:
        self.call("ESTOP release", lambda c: c.set_estop(False))

    def set_parameters(self, values: dict[str, float]) -> None:
        """PLC parameter names (x_speed_mm_s, ...) -> engineering values, in one write."""
        self.call("parameters", lambda c: c.set_parameters(**values))

    # --- the reading thread ----------------------------------------------------------------
    def _run(self) -> None:
        next_t = time.monotonic()
        window_t, window_n = time.monotonic(), 0
        while not self._stop.is_set():
            if self._client is None and not self._try_connect():
                continue
            try:
                self._read_once()
                window_n += 1
            except UserError as exc:
                self._lost(str(exc))
                continue
            now = time.monotonic()
            if now - window_t >= 1.0:
                self.reads_per_s, window_t, window_n = window_n / (now - window_t), now, 0
            next_t = max(next_t + self._period_s, now)
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def _try_connect(self) -> bool:
        try:
            client = self._connect(self.url)
        except UserError as exc:
            self._mark_down(str(exc))
            self._stop.wait(self._backoff.next_delay_s())
            return False
        side = None
        if self.url.startswith("modbus-tcp://"):
            try:
                side = self._connect(self.url, check=False)
            except (UserError, TypeError):
                side = None
        with self._client_lock, self._side_lock:
            self._client, self._side = client, side
            self._connections += 1
            self._last_beat = 0.0
            self._slow_due = 0.0
        self._backoff.reset()
        if self.health.up():
            self._records.clear_alarms("host", host_alarm("PLC_LINK_LOST").code)
        if self._estop_pending:
            try:
                self.estop()
            except UserError:
                pass
        return True

    def _read_once(self) -> None:
        now = time.monotonic()
        with self._client_lock:
            client = self._client
            if client is None:
                return
            if self._side is None and now - self._last_beat >= self._heartbeat_every_s:
                client.heartbeat()
                self._last_beat = now
            status = client.read_status()
            cells = client.read_cell_results()
            previous = self._view
            slow = now >= self._slow_due or previous is None or previous.connection != self._connections
            if slow:
                parameters = client.read_parameters()
                inputs = client.read_inputs()
                estop_coil = client.read_estop()
                self._slow_due = now + 0.25
            else:
                parameters, inputs, estop_coil = previous.parameters, previous.inputs, previous.estop_coil
            stalled = client.plc_heartbeat_age_s() > PLC_STALL_S
            epoch = self._epoch
        if stalled:
            raise PlcUnavailable(f"PLC at {self.url} stopped scanning: plc_heartbeat unchanged for {PLC_STALL_S:g} s")
        view = PlcView(status, cells, parameters, inputs, estop_coil, self._connections, time.time(), epoch)
        with self._changed:
            self._view = view
            self._readings += 1
            self._changed.notify_all()

    def _beat_loop(self) -> None:
        """The heartbeat over the side connection; without one the reading loop beats instead."""
        from host.bus import BusError

        while not self._stop.wait(SIDE_BEAT_S):
            with self._side_lock:
                side = self._side
                if side is None:
                    continue
                try:
                    side.heartbeat()
                except BusError:
                    self._side = None  # the reading loop beats until the next reconnection
                    try:
                        side.close()
                    except Exception:  # noqa: BLE001 - a dead link may fail to close
                        pass

    def _lost(self, error: str) -> None:
        with self._client_lock:
            self._drop_client()
        self._mark_down(error)

    def _mark_down(self, error: str) -> None:
        """The bus error (raw, for the integrator) stays with the link's health and the log; the alarm the
        operator reads says it in words, with the time the controller stopped answering."""
        first = self.health.ok or not self.health.to_dict()["failures"]
        self.health.down(error)
        if first:
            log.warning("PLC link to %s lost: %s (retrying with backoff)", self.url, error)
        info = host_alarm("PLC_LINK_LOST")
        since = time.strftime("%H:%M:%S", time.localtime(self.health.to_dict()["since_t_s"]))
        self._records.raise_alarm("host", info.code, info.name, info.text.format(since=since))
        with self._changed:
            self._readings += 1
            self._changed.notify_all()

    def _drop_client(self) -> None:
        with self._side_lock:
            for client in (self._client, self._side):
                if client is not None:
                    try:
                        client.close()
                    except Exception:  # noqa: BLE001 - a dead link may fail to close; it is dropped either way
                        pass
            self._client = self._side = None


def _is_link_failure(exc: Exception) -> bool:
    from host.bus import BusRefused

    return not isinstance(exc, BusRefused)
