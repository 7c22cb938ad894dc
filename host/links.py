"""Health of one link (PLC, camera) and the backoff between reconnection attempts.

An operator needs to see which link is down, since when, and why, each one separately; and a
host that hammers a rebooting PLC or camera with reconnects only delays it, so attempts back
off exponentially (with a little jitter, so several hosts do not retry in step) up to
`host.reconnect_max_s`.
"""

from __future__ import annotations

import random
import threading
import time
from dataclasses import dataclass


@dataclass
class Backoff:
    first_s: float = 0.1
    max_s: float = 10.0
    factor: float = 2.0
    jitter: float = 0.1
    _next_s: float = 0.0

    def __post_init__(self) -> None:
        self._next_s = self.first_s

    def next_delay_s(self) -> float:
        delay = min(self._next_s, self.max_s)
        self._next_s = min(self._next_s * self.factor, self.max_s)
        return delay * (1.0 + random.uniform(-self.jitter, self.jitter))

    def reset(self) -> None:
        self._next_s = self.first_s


class LinkHealth:
    """ok/down with the time of the last change and the last error; thread-safe."""

    def __init__(self, name: str, target: str):
        self.name = name
        self.target = target
        self._lock = threading.Lock()
        self._ok = False
        self._since_t_s = time.time()
        self._error = "not connected yet"
        self._failures = 0

    def up(self) -> bool:
        """Mark the link working; True if it was down."""
        with self._lock:
            changed = not self._ok
            if changed:
                self._ok, self._since_t_s, self._failures = True, time.time(), 0
            return changed

    def down(self, error: str) -> bool:
        """Mark the link failed with a reason; True if it was up (or never came up)."""
        with self._lock:
            changed = self._ok or self._failures == 0
            if self._ok:
                self._since_t_s = time.time()
            self._ok, self._error = False, error
            self._failures += 1
            return changed

    @property
    def ok(self) -> bool:
        return self._ok

    def to_dict(self) -> dict:
        with self._lock:
            return {
                "name": self.name,
                "target": self.target,
                "ok": self._ok,
                "since_t_s": self._since_t_s,
                "last_error": self._error,
                "failures": self._failures,
            }
