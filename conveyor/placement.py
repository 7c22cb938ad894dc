"""Where a tray riding the belt is in machine coordinates, and how it sits along the belt.

The work station's frame (config.work_station: nominal pose or three taught cells) is where a
tray stands when its leading grid edge is exactly at conveyor.work_stop_mm. A real tray stops
a little off that, a little skewed and off-centre between the guide rails; those are physical
(conveyor.line) and this module carries them into machine X/Y, so the jaw meets the cell the
tray really presents, not the one the PLC assumes. The belt runs along machine Y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.config import MachineConfig
from core.teach import TrayFrame
from core.tray import TraySpec

Point = tuple[float, float]


@dataclass(frozen=True)
class Pose:
    """An affine map tray mm -> machine mm (rotation, shear and placement of one tray)."""

    matrix: np.ndarray  # 2x2
    origin: np.ndarray  # machine mm of tray (0, 0)
    spec: TraySpec

    @classmethod
    def of_frame(cls, frame: TrayFrame) -> Pose:
        spec = frame.spec
        a = np.column_stack([np.asarray(frame.col_step) / spec.pitch_x_mm, np.asarray(frame.row_step) / spec.pitch_y_mm])
        origin = np.asarray(frame.p11) - a @ np.asarray(spec.centre_mm(1, 1))
        return cls(a, origin, spec)

    def machine(self, tray_mm) -> np.ndarray:
        return self.origin + self.matrix @ np.asarray(tray_mm, dtype=float)

    def tray(self, machine_mm) -> np.ndarray:
        return np.linalg.solve(self.matrix, np.asarray(machine_mm, dtype=float) - self.origin)

    def moved(self, shift_mm: Point, rotation_deg: float, about_mm: Point) -> Pose:
        """This pose turned by rotation_deg about a machine point, then shifted."""
        c, s = math.cos(math.radians(rotation_deg)), math.sin(math.radians(rotation_deg))
        r = np.array([[c, -s], [s, c]])
        about = np.asarray(about_mm, dtype=float)
        return Pose(r @ self.matrix, r @ (self.origin - about) + about + np.asarray(shift_mm, dtype=float), self.spec)

    def outer_corners(self) -> np.ndarray:
        w, h = self.spec.outer_x_mm, self.spec.outer_y_mm
        return np.array([self.machine(p) for p in ((0, 0), (w, 0), (w, h), (0, h))])

    def grid_corners(self) -> np.ndarray:
        x0, y0 = self.spec.grid_origin_mm
        x1, y1 = x0 + self.spec.grid_x_mm, y0 + self.spec.grid_y_mm
        return np.array([self.machine(p) for p in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))])

    @property
    def centre(self) -> np.ndarray:
        return self.machine((self.spec.outer_x_mm / 2, self.spec.outer_y_mm / 2))

    def cell_at(self, machine_xy: Point, tolerance_frac: float) -> tuple[int, float] | None:
        """The cell whose opening the jaw tip is in (within tolerance_frac of the opening from its centre)."""
        tx, ty = self.tray(machine_xy)
        x0, y0 = self.spec.grid_origin_mm
        col = math.floor((tx - x0) / self.spec.pitch_x_mm) + 1
        row = math.floor((ty - y0) / self.spec.pitch_y_mm) + 1
        if not (1 <= row <= self.spec.rows and 1 <= col <= self.spec.cols):
            return None
        cx, cy = self.spec.centre_mm(row, col)
        off_x, off_y = tx - cx, ty - cy
        if abs(off_x) > tolerance_frac * self.spec.cell_top_x_mm or abs(off_y) > tolerance_frac * self.spec.cell_top_y_mm:
            return None
        return self.spec.index(row, col), math.hypot(off_x, off_y)

    def contains(self, machine_xy: Point) -> bool:
        tx, ty = self.tray(machine_xy)
        return 0 <= tx <= self.spec.outer_x_mm and 0 <= ty <= self.spec.outer_y_mm


@dataclass(frozen=True)
class BeltPlacement:
    """How trays of one spec sit on this belt: length along it, grid lead, and the pose at the stop."""

    spec: TraySpec
    nominal: Pose  # at the work station, grid lead edge exactly at work_stop_mm
    sign: float  # +1: the belt carries trays towards machine +Y
    length_mm: float  # outer extent along the belt
    grid_lead_mm: float  # from the leading outer edge back to the leading grid edge
    stop_lead_mm: float  # belt position of the leading outer edge at the nominal stop

    @classmethod
    def of(cls, config: MachineConfig, spec: TraySpec) -> BeltPlacement:
        pose = Pose.of_frame(config.work_station.frame(spec, config.tray))
        sign = 1.0 if config.conveyor.direction == "+y" else -1.0
        outer_y = pose.outer_corners()[:, 1] * sign
        grid_y = pose.grid_corners()[:, 1] * sign
        grid_lead = float(outer_y.max() - grid_y.max())
        return cls(spec, pose, sign, float(outer_y.max() - outer_y.min()), grid_lead,
                   config.conveyor.work_stop_mm + grid_lead)

    def pose(self, lead_mm: float, lateral_mm: float = 0.0, skew_deg: float = 0.0) -> Pose:
        """Machine pose of a tray whose leading outer edge is at lead_mm on the belt."""
        shift = (lateral_mm, self.sign * (lead_mm - self.stop_lead_mm))
        return self.nominal.moved(shift, self.sign * skew_deg, tuple(self.nominal.centre))

    def belt_direction_in_tray(self) -> np.ndarray:
        """Unit vector of the belt's travel in tray mm (how the camera sees a tray move)."""
        v = np.linalg.solve(self.nominal.matrix, np.array([0.0, self.sign]))
        return v / np.linalg.norm(v)


def along_belt(config: MachineConfig, spec: TraySpec | None = None) -> tuple[float, float]:
    """Tray length along the belt and grid lead (mm) for the controller, from the station frame."""
    placement = BeltPlacement.of(config, spec or config.tray.tray_spec())
    return placement.length_mm, placement.grid_lead_mm
