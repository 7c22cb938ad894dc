"""The X/Y/Z gantry and its jaw, with the one interlock that protects the trays.

No X or Y move starts while Z is below the travel plane or still moving: the jaw would
drag through the tray. The check sits here, under every caller (sequencer, jog, parking,
watchdog), so no path around it exists. Every XY move start is reported to `on_xy_move`
(tests use it to prove the interlock held).

A blended cycle (plc.motion = "blended") hands a move its clearance envelope and the cell it
leaves or goes to (a `Blend`); the interlock then admits an XY move while Z still rises, or a
Z move down while XY still runs, exactly when core.clearance's rules prove that the jaw and
its load stay inside the envelope for the whole of both profiles.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from core.clearance import Envelope, Zone, xy_start_problem, z_start_problem
from core.config import AxesConfig, AxisConfig, JawConfig
from plc_emulator.axis import Axis, AxisRefused
from plc_emulator.drive import BeltModule
from plc_emulator.jaw import Jaw

AXIS_NAMES = ("x", "y", "z")
Z_TOLERANCE_MM = 0.01


class InterlockRefused(AxisRefused):
    """An XY move while the jaw is below the travel plane."""


@dataclass(frozen=True)
class Blend:
    """What a blended move must clear, and the cell it leaves (XY) or goes into (Z)."""

    envelope: Envelope
    zone: Zone | None


class Gantry:
    def __init__(self, axes: AxesConfig, jaw: JawConfig, start_mm: dict[str, float]) -> None:
        self.axes: dict[str, Axis] = {}
        for name in AXIS_NAMES:
            cfg: AxisConfig = getattr(axes, name)
            self.axes[name] = Axis(name, cfg, BeltModule(name, cfg, start_mm[name]))
        self.x, self.y, self.z = (self.axes[n] for n in AXIS_NAMES)
        self.jaw = Jaw(jaw)
        self.on_xy_move: Callable[[float, float, float, float], None] | None = None  # (x_to, y_to, z_now, z_travel)
        self._lift_to: tuple[float, float] | None = None  # pending controlled lift (watchdog, alarms)

    # ---- state -----------------------------------------------------------------------------
    @property
    def homed(self) -> bool:
        return self.x.homed and self.y.homed and self.z.homed

    @property
    def busy(self) -> bool:
        return self.x.busy or self.y.busy or self.z.busy or self.jaw.moving or self._lift_to is not None

    @property
    def xy_busy(self) -> bool:
        return self.x.busy or self.y.busy

    def idle_since_s(self, now_s: float) -> float:
        """When the gantry came to stand still (its last move or jaw action ended; at most now). A motion
        controller starts a buffered move at that instant, not at the next PLC scan (plc.motion = "blended")."""
        return min(now_s, max(self.x.ended_s, self.y.ended_s, self.z.ended_s, self.jaw.ended_s))

    def position_mm(self) -> tuple[float, float, float]:
        """The PLC's counted position."""
        return (self.x.mm, self.y.mm, self.z.mm)

    def true_position_mm(self) -> tuple[float, float, float]:
        """Where the carriages really are (for the plant only)."""
        return (self.x.drive.true_mm, self.y.drive.true_mm, self.z.drive.true_mm)

    # ---- moves -------------------------------------------------------------------------------
    def move_xy(self, x_mm: float, y_mm: float, speeds_mm_s: tuple[float, float], travel_z_mm: float, now_s: float,
                blend: Blend | None = None) -> None:
        z = self.z
        problem = self.xy_start_problem(x_mm, y_mm, speeds_mm_s, travel_z_mm, now_s, blend)
        if problem:
            raise InterlockRefused(f"XY move refused: {problem}")
        for axis, target in ((self.x, x_mm), (self.y, y_mm)):
            problem = axis.target_problem(target) or ("still moving" if axis.busy else None)
            if problem:
                raise AxisRefused(problem)
        if self.on_xy_move is not None:
            self.on_xy_move(x_mm, y_mm, z.mm, travel_z_mm)
        self.x.move_to(x_mm, speeds_mm_s[0], now_s)
        self.y.move_to(y_mm, speeds_mm_s[1], now_s)

    def xy_start_problem(self, x_mm: float, y_mm: float, speeds_mm_s: tuple[float, float], travel_z_mm: float,
                         now_s: float, blend: Blend | None = None) -> str | None:
        """Why the interlock would refuse this XY move now (None: it would start)."""
        z = self.z
        if blend is None or not (z.busy and z.homed):
            if z.busy or z.mm > travel_z_mm + Z_TOLERANCE_MM:
                return (f"Z at {z.mm:.2f} mm is below the travel plane {travel_z_mm:.2f} mm"
                        + (" (still moving)" if z.busy else ""))
            return None
        if self.xy_busy:
            return "X or Y is still moving"
        x = self.x.plan(x_mm, speeds_mm_s[0])
        y = self.y.plan(y_mm, speeds_mm_s[1])
        return xy_start_problem(blend.envelope, z.underway(now_s), x, y, blend.zone)

    def move_z(self, z_mm: float, speed_mm_s: float, now_s: float, blend: Blend | None = None) -> None:
        problem = self.z_start_problem(z_mm, speed_mm_s, now_s, blend)
        if problem:
            raise AxisRefused(f"Z move refused: {problem}")
        self.z.move_to(z_mm, speed_mm_s, now_s)

    def z_start_problem(self, z_mm: float, speed_mm_s: float, now_s: float, blend: Blend | None = None) -> str | None:
        """Why the interlock would refuse this Z move now (None: it would start)."""
        if not self.xy_busy:
            return None
        if blend is None or self.z.busy:
            return "X or Y is moving"
        return z_start_problem(blend.envelope, self.z.plan(z_mm, speed_mm_s), self.x.underway(now_s),
                               self.y.underway(now_s), blend.zone)

    def jog(self, axis: str, distance_mm: float, speed_mm_s: float, travel_z_mm: float, now_s: float) -> None:
        """A relative move of one axis (manual mode), under the same interlock."""
        if axis == "z":
            self.move_z(self.z.mm + distance_mm, speed_mm_s, now_s)
            return
        x, y = self.x.mm, self.y.mm
        target = (x + distance_mm, y) if axis == "x" else (x, y + distance_mm)
        self.move_xy(target[0], target[1], (speed_mm_s, speed_mm_s), travel_z_mm, now_s)

    def controlled_stop(self, now_s: float, lift_to_mm: float | None = None, lift_speed_mm_s: float = 0.0) -> None:
        """Decelerate every axis; then, if asked, raise Z to lift_to_mm (the jaw keeps what it holds).

        A Z that is rising while X or Y moves (a blend) keeps rising to its target: the blend rule counted on
        it being clear of the trays before the head leaves the cell, and X and Y still need their stopping
        distance. Rising is the safe way."""
        rising_blend = self.xy_busy and self.z.mode == Axis.MOVE and self.z.velocity(now_s) < 0
        for axis in self.axes.values():
            if axis.busy and not (axis is self.z and rising_blend):
                axis.stop(now_s)
        self._lift_to = (lift_to_mm, lift_speed_mm_s) if lift_to_mm is not None else None

    def halt(self) -> None:
        """E-stop: every axis and the jaw stop in this scan."""
        for axis in self.axes.values():
            axis.halt()
        self.jaw.halt()
        self._lift_to = None

    def start_homing_z(self, now_s: float) -> None:
        self.z.start_homing(now_s)

    def start_homing_xy(self, now_s: float) -> None:
        self.x.start_homing(now_s)
        self.y.start_homing(now_s)

    # ---- the scan ------------------------------------------------------------------------------
    def update(self, now_s: float) -> list[str]:
        alarms = []
        for axis in (self.x, self.y, self.z):
            alarm = axis.update(now_s)
            if alarm:
                alarms.append(alarm)
        alarm = self.jaw.update(now_s)
        if alarm:
            alarms.append(alarm)
        if self._lift_to is not None and not (self.x.busy or self.y.busy or self.z.busy):
            target, speed = self._lift_to
            self._lift_to = None
            if self.z.homed and self.z.alarm is None and self.z.mm > target + Z_TOLERANCE_MM:
                self.z.move_to(target, speed, now_s)
        if alarms:
            self._lift_to = None
        return alarms
