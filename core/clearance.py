"""What the jaw and what it carries must clear while the head moves, as data, and the two blend rules.

Z counts down from the home switch, so a smaller z is higher. While X or Y moves, the jaw tip
stays at or above `floor_z_mm`: the highest tray top less the clearance its load needs (the
empty tip `safe_height_mm` over the tops and the neighbouring canopy; a carried plug, which
hangs `hang_mm` below the tip, `plug_clearance_mm` under its bottom). Only over a zone — the
cell the jaw leaves or the one it goes to — may it be lower, as long as the load's bottom
stays above that cell's top: the plug is out of its cell before the head moves, and it is
over its cell before it goes in. With X and Y at rest the jaw may be anywhere in Z.

Two rules let a cycle blend its moves (like a CNC's path blending) without ever leaving that
envelope; both are exact because every move is a monotone closed-form profile (core.motion):
- XY may start while Z still rises if the tip reaches the floor before X or Y leaves the
  zone it starts in (`xy_start_problem`);
- Z may start down while XY still moves if X and Y are inside the target zone for good and
  the load reaches the cell top only after they have stopped (`z_start_problem`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from core.motion import MotionProfile

EPS_MM = 1e-6


@dataclass(frozen=True)
class Zone:
    """An XY rectangle (a cell's opening) the jaw may be low over while it moves."""

    x_mm: float
    y_mm: float
    half_x_mm: float
    half_y_mm: float
    top_z_mm: float  # the tray top there

    def contains(self, x_mm: float, y_mm: float) -> bool:
        return abs(x_mm - self.x_mm) <= self.half_x_mm + EPS_MM and abs(y_mm - self.y_mm) <= self.half_y_mm + EPS_MM


@dataclass(frozen=True)
class Clearances:
    """The clearances of one job, from its layout and parameters."""

    top_z_mm: float  # the highest tray top (work station or supply)
    safe_height_mm: float  # empty jaw tip over the tops (and the neighbouring canopy)
    plug_clearance_mm: float  # under a carried plug's bottom
    hang_mm: float  # a carried plug's bottom below the tip: cell depth - picking depth

    def envelope(self, carrying: bool, zones: tuple[Zone, ...] = ()) -> Envelope:
        hang = self.hang_mm if carrying else 0.0
        lift = max(self.safe_height_mm, hang + self.plug_clearance_mm) if carrying else self.safe_height_mm
        return Envelope(self.top_z_mm - lift, hang, zones)


@dataclass(frozen=True)
class Envelope:
    floor_z_mm: float  # lowest tip z outside the zones while X or Y moves
    hang_mm: float  # the load's bottom below the tip (0: empty jaw)
    zones: tuple[Zone, ...] = ()

    def allows(self, x_mm: float, y_mm: float, z_mm: float, xy_moving: bool) -> bool:
        if not xy_moving or z_mm <= self.floor_z_mm + EPS_MM:
            return True
        return any(zone.contains(x_mm, y_mm) and z_mm + self.hang_mm <= zone.top_z_mm + EPS_MM for zone in self.zones)


@dataclass(frozen=True)
class Underway:
    """An axis seen from now: the rest of its profile (None: at rest at `at_mm`)."""

    at_mm: float
    profile: MotionProfile | None = None
    elapsed_s: float = 0.0

    @property
    def remaining_s(self) -> float:
        return max(0.0, self.profile.duration_s - self.elapsed_s) if self.profile is not None else 0.0

    @property
    def end_mm(self) -> float:
        return self.profile.end_mm if self.profile is not None and self.remaining_s > 0 else self.at_mm

    def position(self, t_s: float) -> float:
        return self.profile.position(self.elapsed_s + t_s) if self.profile is not None else self.at_mm

    def time_to(self, level_mm: float) -> float:
        """From now until the axis is at level_mm (0: there or past it; inf: it never gets there)."""
        if self.profile is None or self.remaining_s <= 0:
            return 0.0 if abs(self.at_mm - level_mm) <= EPS_MM else math.inf
        return max(0.0, self.profile.time_at(level_mm) - self.elapsed_s)


def _exit_s(axis: MotionProfile, centre_mm: float, half_mm: float) -> float:
    """When an axis starting inside [centre +- half] leaves it (inf: it ends inside)."""
    if abs(axis.end_mm - centre_mm) <= half_mm + EPS_MM:
        return math.inf
    edge = centre_mm + (half_mm if axis.end_mm > centre_mm else -half_mm)
    return axis.time_at(edge)


def xy_start_problem(envelope: Envelope, z: Underway, x: MotionProfile, y: MotionProfile, source: Zone | None) -> str | None:
    """Why an XY move (x, y from now) may not start while Z does what `z` says (None: it may)."""
    z_now = z.position(0.0)
    if z_now <= envelope.floor_z_mm + EPS_MM and (z.profile is None or z.end_mm <= envelope.floor_z_mm + EPS_MM):
        return None  # at or above the floor and staying there
    if source is None or not source.contains(x.start_mm, y.start_mm):
        return f"Z at {z_now:.2f} mm is below the clearance floor {envelope.floor_z_mm:.2f} mm outside the cell"
    if z_now + envelope.hang_mm > source.top_z_mm + EPS_MM:
        return f"the load is still in the cell (Z {z_now:.2f} mm)"
    if z.profile is None or z.end_mm > z_now + EPS_MM:
        return "Z is not rising"
    t_floor = z.time_to(envelope.floor_z_mm)
    t_exit = min(_exit_s(x, source.x_mm, source.half_x_mm), _exit_s(y, source.y_mm, source.half_y_mm))
    if t_floor > t_exit + 1e-9:
        return f"the head would leave the cell {t_floor - t_exit:.3f} s before Z clears the floor"
    return None


def z_start_problem(envelope: Envelope, z: MotionProfile, x: Underway, y: Underway, target: Zone | None) -> str | None:
    """Why a Z move down (z from now) may not start while X and Y do what x, y say (None: it may)."""
    t_end = max(x.remaining_s, y.remaining_s)
    if t_end <= 0:
        return None
    if z.end_mm <= envelope.floor_z_mm + EPS_MM:
        return None  # staying above the floor
    if target is None:
        return "X or Y is moving and there is no target cell"
    for axis, centre, half in ((x, target.x_mm, target.half_x_mm), (y, target.y_mm, target.half_y_mm)):
        if abs(axis.position(0.0) - centre) > half + EPS_MM or abs(axis.end_mm - centre) > half + EPS_MM:
            return "the head is not yet over the target cell for good"
    if z.start_mm + envelope.hang_mm > target.top_z_mm + EPS_MM:
        return "the load is below the cell top"
    t_top = z.time_at(target.top_z_mm - envelope.hang_mm)
    if t_top < t_end - 1e-9:
        return f"the load would reach the cell top {t_end - t_top:.3f} s before X and Y stop"
    return None


# ---- the same rules solved for time (the cycle-time model) -------------------------------------


def enter_s(axis: MotionProfile, centre_mm: float, half_mm: float) -> float:
    """When an axis ending inside [centre +- half] is inside it for good."""
    if abs(axis.start_mm - centre_mm) <= half_mm + EPS_MM:
        return 0.0
    edge = centre_mm + (half_mm if axis.start_mm > centre_mm else -half_mm)
    return axis.time_at(edge)


def xy_start_after_s(envelope: Envelope, z: MotionProfile, x: MotionProfile, y: MotionProfile, source: Zone) -> float:
    """Seconds after a rising Z move starts that an XY move may start by `xy_start_problem` (at most Z's end)."""
    t_top = z.time_at(source.top_z_mm - envelope.hang_mm)
    t_floor = z.time_at(envelope.floor_z_mm)
    t_exit = min(_exit_s(x, source.x_mm, source.half_x_mm), _exit_s(y, source.y_mm, source.half_y_mm))
    return min(z.duration_s, max(t_top, t_floor - t_exit, 0.0))


def z_start_after_s(envelope: Envelope, z: MotionProfile, x: MotionProfile, y: MotionProfile, target: Zone) -> float:
    """Seconds after an XY move starts that a Z move down may start by `z_start_problem` (at most XY's end)."""
    t_end = max(x.duration_s, y.duration_s)
    if z.end_mm <= envelope.floor_z_mm + EPS_MM:
        return 0.0
    if abs(x.end_mm - target.x_mm) > target.half_x_mm + EPS_MM or abs(y.end_mm - target.y_mm) > target.half_y_mm + EPS_MM:
        return t_end
    t_enter = max(enter_s(x, target.x_mm, target.half_x_mm), enter_s(y, target.y_mm, target.half_y_mm))
    t_top = z.time_at(target.top_z_mm - envelope.hang_mm)
    return min(t_end, max(t_enter, t_end - t_top, 0.0))
