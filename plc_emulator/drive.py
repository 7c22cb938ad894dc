"""The emulated mechanics of one synchronous-belt module and its closed-loop stepper driver.

This is the part of an axis the PLC cannot see directly: where the carriage really is. The
PLC sends step pulses (a commanded position in steps) and reads back three signals, as from
a real closed-loop driver and the module's switches: in position, driver alarm (position
error, i.e. missed steps the loop could not recover), and the home and limit switches.
Faults for the bench act here: a stalled carriage does not move (the move never comes into
position: move timeout), injected missed steps shift the carriage and trip the driver alarm,
and a dead or stuck home switch makes homing fail.
"""

from __future__ import annotations

import math

from core.config import AxisConfig

HOME_OVERTRAVEL_MM = 8.0  # the carriage can pass the home switch this far before the mechanical end stop
LIMIT_OVERTRAVEL_MM = 3.0  # the far limit switch sits this far beyond the stroke
END_STOP_MM = 8.0  # and the far mechanical end stop this far
IN_POSITION_MM = 0.05  # the driver's in-position window


class BeltModule:
    """One axis' carriage. Positions in mm from the home switch's trip point (Z: downwards)."""

    __slots__ = ("name", "cfg", "steps_per_mm", "true_mm", "target_mm", "_last_steps", "stalled", "home_switch_fault",
                 "limit_switch_fault", "driver_alarm", "_pending_missed_steps", "_low_mm", "_high_mm")

    def __init__(self, name: str, cfg: AxisConfig, true_mm: float) -> None:
        self.name = name
        self.cfg = cfg
        self.steps_per_mm = cfg.steps_per_mm
        self.true_mm = float(true_mm)
        self.target_mm = self.true_mm  # where the received pulses put the carriage
        self._last_steps: int | None = None
        self.stalled = False
        self.home_switch_fault: bool | None = None  # None healthy, False dead (never trips), True stuck on
        self.limit_switch_fault: bool | None = None
        self.driver_alarm = False
        self._pending_missed_steps = 0
        self._low_mm = -HOME_OVERTRAVEL_MM
        self._high_mm = cfg.stroke_mm + END_STOP_MM

    def drive_to(self, steps: int) -> None:
        """The pulses of one scan: the carriage follows unless blocked by a stall or an end stop."""
        last = self._last_steps
        self._last_steps = steps
        if last is None or steps == last:
            return
        move = (steps - last) / self.steps_per_mm
        self.target_mm += move
        lost = 0.0
        if self._pending_missed_steps:  # the carriage falls behind the pulses; the closed loop cannot recover it
            lost = math.copysign(min(abs(move), self._pending_missed_steps / self.steps_per_mm), move)
            self._pending_missed_steps = 0
            self.driver_alarm = True
        if not self.stalled:
            self.true_mm = min(max(self.true_mm + move - lost, self._low_mm), self._high_mm)

    def sync_counter(self, steps: int) -> None:
        """The controller set its step counter (homing): no pulses are sent for the change."""
        self._last_steps = steps
        self.target_mm = self.true_mm

    @property
    def in_position(self) -> bool:
        return abs(self.true_mm - self.target_mm) <= IN_POSITION_MM and not self.driver_alarm

    @property
    def following_error_mm(self) -> float:
        return self.target_mm - self.true_mm

    @property
    def home_switch(self) -> bool:
        if self.home_switch_fault is not None:
            return self.home_switch_fault
        return self.true_mm <= 0.0

    @property
    def limit_switch(self) -> bool:
        if self.limit_switch_fault is not None:
            return self.limit_switch_fault
        return self.true_mm >= self.cfg.stroke_mm + LIMIT_OVERTRAVEL_MM

    # ---- faults ---------------------------------------------------------------------------
    def inject_missed_steps(self, steps: int) -> None:
        """The next pulses lose this many steps; the closed-loop driver notices and raises its alarm."""
        self._pending_missed_steps = abs(int(steps))

    @property
    def pending_missed_steps(self) -> int:
        """Steps the next pulses will lose (an injected fault not yet met)."""
        return self._pending_missed_steps

    def clear_driver_alarm(self) -> None:
        """After a reset the driver takes the carriage's real place as its own (the counter is no longer trusted)."""
        self.driver_alarm = False
        self.target_mm = self.true_mm
