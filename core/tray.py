"""Plug (cavity) tray specifications and cell addressing.

Every part of the suite (vision, PLC, conveyor, host, dashboard) must agree on which cell is
which, so addressing lives here once: cells are (row, col), 1-based, row 1 is the first row
the gantry works and col 1 is on the left, as in Du, Gao & Si (IEEE Access 2023); the
row-major index is (row - 1) * cols + (col - 1).

Tray coordinates are millimetres from the tray's outer top-left corner: x along a row
(towards higher columns), y across rows (towards higher rows).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from core.errors import UserError

DEFAULT_OUTER_X_MM = 540.0
DEFAULT_OUTER_Y_MM = 280.0
DEFAULT_RIM_MM = 10.0
DEFAULT_WALL_FRACTION = 0.12

MAX_ROWS = 40
MAX_COLS = 64
# The cull mask travels as one bit per cell; 1024 bits are 64 registers, well inside one
# Modbus write (123 registers) and one CANopen segmented transfer.
MAX_CELLS = 1024


class TraySpecError(UserError):
    """A tray specification that cannot describe a real tray; the message names the field."""


# Standard plug trays: holes -> (rows, cols, cell depth mm). The depths are typical of the
# commercial 540 x 280 mm trays of each size.
PRESETS: dict[int, tuple[int, int, float]] = {
    21: (3, 7, 70.0),
    32: (4, 8, 65.0),
    50: (5, 10, 57.0),
    72: (6, 12, 55.0),
    105: (7, 15, 45.0),
    128: (8, 16, 40.0),
    200: (10, 20, 35.0),
    288: (12, 24, 28.0),
}


@dataclass(frozen=True)
class Cell:
    row: int
    col: int
    index: int


@dataclass(frozen=True)
class TraySpec:
    rows: int
    cols: int
    outer_x_mm: float = DEFAULT_OUTER_X_MM
    outer_y_mm: float = DEFAULT_OUTER_Y_MM
    pitch_x_mm: float = 0.0
    pitch_y_mm: float = 0.0
    cell_top_x_mm: float = 0.0
    cell_top_y_mm: float = 0.0
    depth_mm: float = 45.0
    name: str = ""

    def __post_init__(self) -> None:
        _check_int("rows", self.rows, 1, MAX_ROWS)
        _check_int("cols", self.cols, 1, MAX_COLS)
        if self.rows * self.cols > MAX_CELLS:
            raise TraySpecError(
                f"tray {self.rows}x{self.cols} has {self.rows * self.cols} cells; at most {MAX_CELLS} are supported"
            )
        for field_name in ("outer_x_mm", "outer_y_mm", "pitch_x_mm", "pitch_y_mm", "depth_mm"):
            _check_positive(field_name, getattr(self, field_name))
        if self.cols * self.pitch_x_mm > self.outer_x_mm + 1e-9:
            raise TraySpecError(
                f"pitch_x_mm {self.pitch_x_mm:g} x {self.cols} cols = {self.cols * self.pitch_x_mm:g} mm "
                f"does not fit outer_x_mm {self.outer_x_mm:g}"
            )
        if self.rows * self.pitch_y_mm > self.outer_y_mm + 1e-9:
            raise TraySpecError(
                f"pitch_y_mm {self.pitch_y_mm:g} x {self.rows} rows = {self.rows * self.pitch_y_mm:g} mm "
                f"does not fit outer_y_mm {self.outer_y_mm:g}"
            )
        for axis in ("x", "y"):
            top = getattr(self, f"cell_top_{axis}_mm")
            pitch = getattr(self, f"pitch_{axis}_mm")
            if not 0 < top <= pitch:
                raise TraySpecError(f"cell_top_{axis}_mm {top:g} must be > 0 and <= pitch_{axis}_mm {pitch:g}")

    # --- construction -------------------------------------------------------------------
    @classmethod
    def grid(
        cls,
        rows: int,
        cols: int,
        *,
        outer_x_mm: float = DEFAULT_OUTER_X_MM,
        outer_y_mm: float = DEFAULT_OUTER_Y_MM,
        rim_mm: float = DEFAULT_RIM_MM,
        depth_mm: float | None = None,
        name: str = "",
    ) -> TraySpec:
        """A tray whose cells fill the outer size inside a rim, with walls of typical thickness."""
        _check_int("rows", rows, 1, MAX_ROWS)
        _check_int("cols", cols, 1, MAX_COLS)
        _check_positive("outer_x_mm", outer_x_mm)
        _check_positive("outer_y_mm", outer_y_mm)
        if not 0 <= rim_mm < min(outer_x_mm, outer_y_mm) / 2:
            raise TraySpecError(f"rim_mm {rim_mm:g} must be >= 0 and leave room for cells")
        pitch_x = (outer_x_mm - 2 * rim_mm) / cols
        pitch_y = (outer_y_mm - 2 * rim_mm) / rows
        holes = rows * cols
        if depth_mm is None:
            depth_mm = PRESETS[holes][2] if holes in PRESETS and PRESETS[holes][:2] == (rows, cols) else _depth_for(pitch_x, pitch_y)
        return cls(
            rows=rows,
            cols=cols,
            outer_x_mm=outer_x_mm,
            outer_y_mm=outer_y_mm,
            pitch_x_mm=pitch_x,
            pitch_y_mm=pitch_y,
            cell_top_x_mm=pitch_x * (1 - DEFAULT_WALL_FRACTION),
            cell_top_y_mm=pitch_y * (1 - DEFAULT_WALL_FRACTION),
            depth_mm=depth_mm,
            name=name or f"{rows}x{cols}",
        )

    def replace(self, **changes) -> TraySpec:
        return dataclasses.replace(self, **changes)

    # --- addressing ---------------------------------------------------------------------
    @property
    def cell_count(self) -> int:
        return self.rows * self.cols

    def index(self, row: int, col: int) -> int:
        self._check_cell(row, col)
        return (row - 1) * self.cols + (col - 1)

    def cell_at(self, index: int) -> Cell:
        if not 0 <= index < self.cell_count:
            raise TraySpecError(f"cell index {index} is outside tray {self.name} (0..{self.cell_count - 1})")
        row, col = divmod(index, self.cols)
        return Cell(row + 1, col + 1, index)

    def cells(self) -> Iterator[Cell]:
        """All cells in the paper's working order: row 1 first, left to right in each row."""
        for index in range(self.cell_count):
            yield self.cell_at(index)

    def _check_cell(self, row: int, col: int) -> None:
        if not (1 <= row <= self.rows and 1 <= col <= self.cols):
            raise TraySpecError(f"cell ({row},{col}) is outside tray {self.name} (rows 1..{self.rows}, cols 1..{self.cols})")

    # --- geometry -----------------------------------------------------------------------
    @property
    def grid_x_mm(self) -> float:
        return self.cols * self.pitch_x_mm

    @property
    def grid_y_mm(self) -> float:
        return self.rows * self.pitch_y_mm

    @property
    def grid_origin_mm(self) -> tuple[float, float]:
        """Top-left corner of the cell grid in tray coordinates (the grid is centred in the outer size)."""
        return ((self.outer_x_mm - self.grid_x_mm) / 2, (self.outer_y_mm - self.grid_y_mm) / 2)

    def centre_mm(self, row: int, col: int) -> tuple[float, float]:
        """Centre of a cell's top opening in tray coordinates."""
        self._check_cell(row, col)
        x, y = cell_centres_mm(self.grid_origin_mm, (self.pitch_x_mm, self.pitch_y_mm), row - 1, col - 1)
        return (float(x), float(y))

    def centres_mm(self) -> np.ndarray:
        """(cells, 2) x, y of every cell's centre in tray coordinates, row-major."""
        rows0, cols0 = np.divmod(np.arange(self.cell_count), self.cols)
        return cell_centres_mm(self.grid_origin_mm, (self.pitch_x_mm, self.pitch_y_mm), rows0, cols0)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "rows": self.rows,
            "cols": self.cols,
            "cells": self.cell_count,
            "outer_x_mm": self.outer_x_mm,
            "outer_y_mm": self.outer_y_mm,
            "pitch_x_mm": self.pitch_x_mm,
            "pitch_y_mm": self.pitch_y_mm,
            "cell_top_x_mm": self.cell_top_x_mm,
            "cell_top_y_mm": self.cell_top_y_mm,
            "depth_mm": self.depth_mm,
        }


def cell_centres_mm(origin_mm: tuple[float, float], pitch_mm: tuple[float, float], rows0, cols0) -> np.ndarray:
    """Centres of cells of a grid whose first cell's corner is at `origin_mm`: 0-based `rows0` and
    `cols0` (numbers or arrays, broadcast together) -> (..., 2) x, y mm. The suite's one formula
    for where a cell is: the tray spec, the vision grid and the renderer all take it from here."""
    x = origin_mm[0] + (np.asarray(cols0, dtype=np.float64) + 0.5) * pitch_mm[0]
    y = origin_mm[1] + (np.asarray(rows0, dtype=np.float64) + 0.5) * pitch_mm[1]
    return np.stack(np.broadcast_arrays(x, y), axis=-1)


_SPEC_RE = re.compile(r"^\s*(\d+)\s*[xX×*]\s*(\d+)\s*$")


def parse_tray_spec(text: str | int, **overrides) -> TraySpec:
    """Parse a preset hole count ('50') or a custom grid ('5x10'); keyword overrides change fields."""
    raw = str(text).strip()
    if raw.isdigit():
        holes = int(raw)
        if holes not in PRESETS:
            known = ", ".join(str(h) for h in PRESETS)
            raise TraySpecError(f"tray '{raw}': no preset with {holes} holes (presets: {known}; or give ROWSxCOLS)")
        rows, cols, _depth = PRESETS[holes]
        spec = TraySpec.grid(rows, cols, name=str(holes))
    else:
        match = _SPEC_RE.match(raw)
        if not match:
            raise TraySpecError(f"tray '{raw}': expected a preset hole count (e.g. 50) or ROWSxCOLS (e.g. 5x10)")
        rows, cols = int(match.group(1)), int(match.group(2))
        _check_int("rows", rows, 1, MAX_ROWS)
        _check_int("cols", cols, 1, MAX_COLS)
        holes = rows * cols
        name = str(holes) if PRESETS.get(holes, (0, 0))[:2] == (rows, cols) else f"{rows}x{cols}"
        spec = TraySpec.grid(rows, cols, name=name)
    return spec.replace(**overrides) if overrides else spec


def _depth_for(pitch_x_mm: float, pitch_y_mm: float) -> float:
    """Commercial trays are roughly as deep as they are wide, capped at 70 mm."""
    return round(min(70.0, max(20.0, 1.05 * min(pitch_x_mm, pitch_y_mm))), 1)


def _check_int(name: str, value, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TraySpecError(f"{name} must be an integer, got {value!r}")
    if not low <= value <= high:
        raise TraySpecError(f"{name} {value} is out of range ({low}..{high})")


def _check_positive(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise TraySpecError(f"{name} must be a positive number of millimetres, got {value!r}")
