"""Tray cells in machine coordinates by three-point teach-in.

A tray never sits exactly square on the conveyor or the supply table, and a soft tray is
slightly sheared. Liu, Xu & Jiang (AgriEngineering 2024, eqs. 5-6) teach the machine
positions of three corner cells, (1,1), (1,N) and (M,1), and interpolate every other cell
along the two taught edge vectors. That map is affine, so it holds for any rotation and
shear; it needs no knowledge of the pitch, which the taught points already contain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from core.errors import UserError
from core.tray import TraySpec, TraySpecError

Point = tuple[float, float]


class TeachError(UserError):
    """Taught points that cannot define a tray frame; the message says which."""


@dataclass(frozen=True)
class TrayFrame:
    """Machine X/Y of every cell of one tray: the (1,1) cell plus one column step and one row step."""

    spec: TraySpec
    p11: Point
    col_step: Point
    row_step: Point

    def __post_init__(self) -> None:
        cross = self.col_step[0] * self.row_step[1] - self.col_step[1] * self.row_step[0]
        if abs(cross) < 1e-9:
            raise TeachError("taught points (1,1), (1,N) and (M,1) are collinear: they do not span a tray")

    @classmethod
    def taught(cls, spec: TraySpec, p11: Point, p1n: Point, pm1: Point) -> TrayFrame:
        """The frame from the machine X/Y of cells (1,1), (1,N) and (M,1) (eq. 5).

        A one-row or one-column tray has only one edge to teach: its point for the missing
        corner is ignored and that direction is taken perpendicular to the taught edge, at
        the spec's pitch."""
        p11, p1n, pm1 = (_point(name, p) for name, p in (("(1,1)", p11), ("(1,N)", p1n), ("(M,1)", pm1)))
        if spec.rows == 1 and spec.cols == 1:
            raise TeachError("a 1x1 tray has no edges to teach; use its nominal position")
        col_step = _divide(_sub(p1n, p11), spec.cols - 1) if spec.cols > 1 else None
        row_step = _divide(_sub(pm1, p11), spec.rows - 1) if spec.rows > 1 else None
        if col_step is None:
            col_step = _scale(_perpendicular_cw(_unit(row_step, "(M,1)")), spec.pitch_x_mm)
        if row_step is None:
            row_step = _scale(_perpendicular_ccw(_unit(col_step, "(1,N)")), spec.pitch_y_mm)
        return cls(spec, p11, col_step, row_step)

    @classmethod
    def nominal(cls, spec: TraySpec, origin_mm: Point, rotation_deg: float = 0.0) -> TrayFrame:
        """The frame of a tray placed perfectly: outer top-left corner at origin_mm, rows along
        machine +X turned by rotation_deg, higher rows towards machine +Y."""
        angle = math.radians(rotation_deg)
        ux, uy = math.cos(angle), math.sin(angle)
        x11, y11 = spec.centre_mm(1, 1)
        p11 = (origin_mm[0] + x11 * ux - y11 * uy, origin_mm[1] + x11 * uy + y11 * ux)
        return cls(spec, p11, (spec.pitch_x_mm * ux, spec.pitch_x_mm * uy), (-spec.pitch_y_mm * uy, spec.pitch_y_mm * ux))

    def for_spec(self, spec: TraySpec) -> TrayFrame:
        """The same tray pose (placement, rotation, shear) for another grid of the same outer size.

        The taught frame fixes an affine map from tray millimetres to machine millimetres;
        the other spec's cells go through the same map."""
        if spec == self.spec:
            return self
        a = (self.col_step[0] / self.spec.pitch_x_mm, self.col_step[1] / self.spec.pitch_x_mm)
        b = (self.row_step[0] / self.spec.pitch_y_mm, self.row_step[1] / self.spec.pitch_y_mm)
        x11, y11 = self.spec.centre_mm(1, 1)
        origin = (self.p11[0] - a[0] * x11 - b[0] * y11, self.p11[1] - a[1] * x11 - b[1] * y11)
        nx, ny = spec.centre_mm(1, 1)
        p11 = (origin[0] + a[0] * nx + b[0] * ny, origin[1] + a[1] * nx + b[1] * ny)
        return TrayFrame(spec, p11, _scale(a, spec.pitch_x_mm), _scale(b, spec.pitch_y_mm))

    def machine_xy(self, row: int, col: int) -> Point:
        """Eq. 6: x = x11 + (j-1)(x1N-x11)/(N-1) + (i-1)(xM1-x11)/(M-1), and the same for y."""
        if not (1 <= row <= self.spec.rows and 1 <= col <= self.spec.cols):
            raise TraySpecError(
                f"cell ({row},{col}) is outside tray {self.spec.name} (rows 1..{self.spec.rows}, cols 1..{self.spec.cols})"
            )
        return (
            self.p11[0] + (col - 1) * self.col_step[0] + (row - 1) * self.row_step[0],
            self.p11[1] + (col - 1) * self.col_step[1] + (row - 1) * self.row_step[1],
        )

    @property
    def teach_points(self) -> tuple[Point, Point, Point]:
        """The three corner cells (1,1), (1,N), (M,1) that teach this frame."""
        return (self.p11, self.machine_xy(1, self.spec.cols), self.machine_xy(self.spec.rows, 1))

    @property
    def rotation_deg(self) -> float:
        """Angle of the rows against machine +X."""
        return math.degrees(math.atan2(self.col_step[1], self.col_step[0]))

    @property
    def shear_deg(self) -> float:
        """How far the columns lean from perpendicular to the rows (0 for a square tray)."""
        between = math.degrees(math.atan2(self.row_step[1], self.row_step[0]) - math.atan2(self.col_step[1], self.col_step[0]))
        return (between - 90.0 + 180.0) % 360.0 - 180.0

    def bounds_mm(self) -> tuple[float, float, float, float]:
        """Min X, min Y, max X, max Y over the cell centres (for stroke checks)."""
        corners = [self.machine_xy(r, c) for r in (1, self.spec.rows) for c in (1, self.spec.cols)]
        xs, ys = [p[0] for p in corners], [p[1] for p in corners]
        return (min(xs), min(ys), max(xs), max(ys))


def _point(name: str, value) -> Point:
    try:
        x, y = value
        x, y = float(x), float(y)
    except (TypeError, ValueError):
        raise TeachError(f"taught point {name} must be two numbers X,Y in mm, got {value!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise TeachError(f"taught point {name} must be finite, got {value!r}")
    return (x, y)


def _sub(a: Point, b: Point) -> Point:
    return (a[0] - b[0], a[1] - b[1])


def _divide(v: Point, n: int) -> Point:
    return (v[0] / n, v[1] / n)


def _scale(v: Point, k: float) -> Point:
    return (v[0] * k, v[1] * k)


def _unit(v: Point, name: str) -> Point:
    length = math.hypot(*v)
    if length < 1e-9:
        raise TeachError(f"taught point {name} coincides with (1,1)")
    return (v[0] / length, v[1] / length)


def _perpendicular_ccw(v: Point) -> Point:
    """Row direction from the column direction: +X rows give +Y row steps."""
    return (-v[1], v[0])


def _perpendicular_cw(v: Point) -> Point:
    """Column direction from the row direction (inverse of _perpendicular_ccw)."""
    return (v[1], -v[0])
