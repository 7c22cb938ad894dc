"""Wrong passwords are rate-limited: per client address, and over all clients together.

After `max_failures` wrong passwords within `lockout_s` from one address, that address may
not try again (right or wrong) until enough of them are `lockout_s` old; the same holds for
all addresses together at ten times the count, so guessing from many addresses gains
little. A right password clears the address's count.
"""

from __future__ import annotations

import threading
import time
from collections import deque

GLOBAL_FACTOR = 10


class LoginLimiter:
    def __init__(self, max_failures: int, lockout_s: float, *, clock=time.monotonic):
        self.max_failures = max_failures
        self.lockout_s = lockout_s
        self._clock = clock
        self._lock = threading.Lock()
        self._failures: dict[str, deque[float]] = {}
        self._all: deque[float] = deque()

    def retry_after_s(self, address: str) -> float:
        """0 when `address` may try a password now, else the seconds until it may."""
        with self._lock:
            now = self._clock()
            windows = ((self._failures.get(address), self.max_failures), (self._all, self.max_failures * GLOBAL_FACTOR))
            wait = 0.0
            for window, limit in windows:
                if not window:
                    continue
                while window and window[0] + self.lockout_s <= now:
                    window.popleft()
                if len(window) >= limit:
                    # locked until enough failures have aged out to bring the count under the limit
                    wait = max(wait, window[len(window) - limit] + self.lockout_s - now)
            return wait

    def failed(self, address: str) -> None:
        with self._lock:
            now = self._clock()
            self._failures.setdefault(address, deque()).append(now)
            self._all.append(now)

    def succeeded(self, address: str) -> None:
        with self._lock:
            self._failures.pop(address, None)
