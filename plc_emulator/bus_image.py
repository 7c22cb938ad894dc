"""The status image the bus reads while the scan loop runs, and the bus's turn at the scan lock.

A free-running scan loop (speed factor 0, or a high factor) holds the runtime's lock nearly all
the time and takes it back the moment it lets go, so a bus thread that waits for the lock to
read the status waits for many scans (read latency of 18-444 ms was measured, issue 17). So:

- Reads never take the lock while the loop runs: the loop publishes the status at the end of a
  scan (every scan at factor 1 to 10; at most every PUBLISH_EVERY_S of wall time when faster,
  so a factor-0 run pays for a status build only that often), and every bus entry point
  publishes the status it leaves, so a master reads back what it has just written. The image is
  that of one whole scan, as a real PLC's communication buffer is.
- Writes (bus entry points) still run under the lock, all-or-nothing as before; while one waits
  for it the loop sleeps BUS_TURN_S between scans until the writer is in.
- The bus threads also need the GIL, which a loop that never sleeps hands over only when forced
  (the switch interval): while the bus reads the status (within BUS_ACTIVE_S of a read) the loop
  also sleeps BUS_TURN_S between scans, so a burst of requests is served between two scans. At
  factor 1 the loop sleeps most of its slot anyway; at factor 0 it runs that much slower while
  masters poll.
Without the loop (tests stepping the runtime) nothing is published: status is built on demand.
"""

from __future__ import annotations

import contextlib
import functools
import threading
import time
from collections.abc import Callable
from typing import Any

PUBLISH_EVERY_S = 0.001
BUS_TURN_S = 0.0001
BUS_ACTIVE_S = 0.002


class BusImage:
    def __init__(self, build: Callable[[], Any]) -> None:
        self._build = build
        self.published: Any | None = None  # the status the bus reads; None: build it on demand
        self._published_at = 0.0
        self._read_at = 0.0
        self._waiting = 0
        self._count = threading.Lock()
        self.depth = 0  # nesting of bus entry points in the lock holder (changed under the runtime's lock only)

    def publish(self) -> None:
        self.published = self._build()
        self._published_at = time.perf_counter()

    def publish_if_due(self) -> None:
        if time.perf_counter() - self._published_at >= PUBLISH_EVERY_S:
            self.publish()

    def read(self) -> Any | None:
        """The published status for a reader outside the scan (None: none published), noting that the bus is busy."""
        self._read_at = time.perf_counter()
        return self.published

    def withdraw(self) -> None:
        self.published = None

    @contextlib.contextmanager
    def queued(self):
        """Around a wait for the runtime's lock: the scan loop gives way while anyone is in here."""
        with self._count:
            self._waiting += 1
        try:
            yield
        finally:
            with self._count:
                self._waiting -= 1

    def give_way(self) -> None:
        """Between two scans of the free-running loop: let a waiting bus writer take the lock, and a busy bus the GIL."""
        if self._waiting or time.perf_counter() - self._read_at < BUS_ACTIVE_S:
            time.sleep(BUS_TURN_S)


def bus_entry(method):
    """A bus-facing runtime method (needs `self._lock` and `self._bus`): its turn at the lock between scans, and the
    status it leaves published for the bus's next read."""

    @functools.wraps(method)
    def entry(self, *args, **kwargs):
        bus: BusImage = self._bus
        with bus.queued():
            self._lock.acquire()
        try:
            bus.depth += 1
            try:
                return method(self, *args, **kwargs)
            finally:
                bus.depth -= 1
                if not bus.depth and bus.published is not None:
                    bus.publish()
        finally:
            self._lock.release()

    return entry
