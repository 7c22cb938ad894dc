"""The scan clock: emulated time advances one fixed scan per scan, wall time follows at a speed factor.

A PLC runs a fixed cycle; everything it does is measured in scans, so the logic never
looks at the wall clock. Only the pacing differs: factor 1 keeps emulated time with real
time (the dashboard demo), factor N runs N times faster (lab runs), factor 0 does not wait
at all (tests, benchmarks: a whole tray job in well under a second). The logic is the same
in all three, scan for scan.
"""

from __future__ import annotations

import time
from dataclasses import dataclass


@dataclass(frozen=True)
class ScanStats:
    """How long the scans' own work took (wall time), and how often a scan missed its slot."""

    scans: int
    last_ms: float
    mean_ms: float
    max_ms: float
    overruns: int  # scans whose work took longer than their wall slot (scan_s / factor); 0 at factor 0
    consecutive_overruns: int


class ScanClock:
    def __init__(self, scan_s: float, speed_factor: float) -> None:
        if scan_s <= 0:
            raise ValueError("scan_s must be > 0")
        if speed_factor < 0:
            raise ValueError("speed_factor must be >= 0")
        self.scan_s = scan_s
        self.speed_factor = speed_factor
        self.now_s = 0.0
        self.scans = 0
        self._work_total_s = 0.0
        self._work_last_s = 0.0
        self._work_max_s = 0.0
        self.overruns = 0
        self.consecutive_overruns = 0
        self._wall_origin: float | None = None  # wall time at which emulated time 0 of the current pacing run was
        self._work_started = 0.0

    def begin_scan(self) -> float:
        self._work_started = time.perf_counter()
        return self.now_s

    def end_scan(self) -> None:
        """Account the scan's work, advance emulated time by one scan and, at factor > 0, wait for its slot."""
        work = time.perf_counter() - self._work_started
        self._work_last_s = work
        self._work_total_s += work
        self._work_max_s = max(self._work_max_s, work)
        self.scans += 1
        self.now_s = self.scans * self.scan_s
        if self.speed_factor > 0:
            slot = self.scan_s / self.speed_factor
            if work > slot:
                self.overruns += 1
                self.consecutive_overruns += 1
            else:
                self.consecutive_overruns = 0

    def pace(self) -> None:
        """Sleep until the wall time of the current emulated time (free-running loops only).

        A loop that has fallen behind (a slow machine, a debugger) re-anchors instead of
        racing to catch up, as a PLC does after an overrun: the next scan starts at once."""
        if self.speed_factor <= 0:
            return
        now_wall = time.perf_counter()
        if self._wall_origin is None:
            self._wall_origin = now_wall - self.now_s / self.speed_factor
        due = self._wall_origin + self.now_s / self.speed_factor
        wait = due - now_wall
        if wait > 0:
            time.sleep(wait)
        elif wait < -self.scan_s / self.speed_factor:
            self._wall_origin = now_wall - self.now_s / self.speed_factor

    def restart_pacing(self) -> None:
        self._wall_origin = None

    def stats(self) -> ScanStats:
        mean = self._work_total_s / self.scans if self.scans else 0.0
        return ScanStats(self.scans, self._work_last_s * 1e3, mean * 1e3, self._work_max_s * 1e3, self.overruns,
                         self.consecutive_overruns)
