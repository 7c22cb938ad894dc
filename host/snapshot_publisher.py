"""The dashboard's live state: a whole snapshot rebuilt at PUBLISH_HZ (or at once when poked), with a version
that moves only when something in it changed, so Server-Sent Events need no polling.

Owns the snapshot, its version and the publisher thread; builds each snapshot with the function it is given.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

PUBLISH_HZ = 10.0  # the dashboard wants >= 4 Hz


class SnapshotPublisher:
    def __init__(self, build: Callable[[], dict], *, rate_hz: float = PUBLISH_HZ) -> None:
        self._build = build
        self._period_s = 1.0 / rate_hz
        self._version = 0
        self._snapshot: dict = {}
        self._changed = threading.Condition()
        self._dirty = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="host-publisher", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self.poke()
        with self._changed:
            self._changed.notify_all()
        if self._thread is not None:
            self._thread.join(5)

    def poke(self) -> None:
        """Something changed: rebuild now rather than at the next period."""
        self._dirty.set()

    def snapshot(self) -> dict:
        with self._changed:
            if not self._snapshot:
                self._snapshot = self._build()
            return dict(self._snapshot, version=self._version)

    def changes(self, since_version: int, timeout_s: float = 15.0) -> tuple[int, dict]:
        """Blocks until the snapshot's version passes since_version (or timeout_s); returns (version, snapshot).
        The snapshot is always whole: a client that missed versions loses nothing."""
        with self._changed:
            self._changed.wait_for(lambda: self._version > since_version or self._stop.is_set(), max(0.0, timeout_s))
            return self._version, dict(self._snapshot or self._build(), version=self._version)

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._dirty.wait(self._period_s)
            self._dirty.clear()
            if self._stop.is_set():
                break
            snapshot = self._build()
            with self._changed:
                if _comparable(snapshot) != _comparable(self._snapshot):
                    self._version += 1
                    self._snapshot = snapshot
                    self._changed.notify_all()


def _comparable(snapshot: dict) -> dict:
    """What counts as a change: everything except the times of the readings themselves."""
    if not snapshot:
        return {}
    out = {k: v for k, v in snapshot.items() if k != "t_s"}
    if out.get("machine"):
        out["machine"] = {k: v for k, v in out["machine"].items() if k != "read_t_s"}
    return out
