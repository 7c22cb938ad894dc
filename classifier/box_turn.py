"""A tray turned inside the upright box a person drew around it.

People give a tray's region as a box x0,y0,x1,y1 (the labels.json format, a quick `--roi`), but a tray on a bench or a
belt is seldom square to the camera. Cut on the box's own grid, a 200-cell tray turned 2 degrees is out by a third of a
pitch at its ends: the walls no longer fit (wall contrast 5.3 -> 0.5) and the cells are wrong; from 4 degrees the
region is refused. The box still says where the tray is: it is the tray's bounding box. So where the walls fit the box
poorly, the rectangles inscribed in it at small angles are tried, and the one whose walls fit clearly best is the
tray's region, if its walls fit clearly (wall contrast 3 or more: separate pots with no shared walls fit some turned
rectangle a little better by chance). The box's own fit stands where it is good, or where no turn fits clearly better.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from classifier.grid import CellGrid, fit_grid, work_px_per_mm
from classifier.roi import Rectified, SourceImage, rectify
from classifier.tray_finder import GOOD_LOCK
from core.tray import TraySpec

_BETTER_BY = 1.5  # a turn is taken only if its walls fit this many times better than the box's
# ... or, on a tray whose walls never fit clearly (soil-stained foam, grey plastic on a dark belt: wall contrast 2-3 on
# the tray's true outline, a quarter of the recipe's rendered trays), fairly and far better than the box's (a 200-cell
# stained tray turned 5.4 deg: 2.68 turned against 0.11 upright, refused before; the real 18-pot flat of separate pots:
# 0.98 turned against 0.59, which stays on the box)
_FAIR_CONTRAST = 2.0
_FAR_BETTER_BY = 3.0
_COARSE_STEP_DEG = 1.0
_FINE_STEPS_DEG = (0.5, 0.25)


@dataclass(frozen=True)
class BoxFit:
    corners: np.ndarray  # (4, 2) TL, TR, BR, BL in image px
    turned_deg: float  # 0: the box itself
    work: Rectified  # the small top view the grid was fitted in (the pipeline reuses it)
    grid: CellGrid
    nearest_turn: BoxFit | None = None  # the best turned rectangle when it did not fit clearly (a start for the grid lock)


def inscribed(box_corners: np.ndarray, turned_deg: float) -> np.ndarray | None:
    """The rectangle turned by `turned_deg` whose bounding box is the box (None when no such rectangle exists)."""
    x0, y0 = box_corners.min(axis=0)
    x1, y1 = box_corners.max(axis=0)
    width, height = x1 - x0, y1 - y0
    angle = math.radians(turned_deg)
    c, s = math.cos(angle), abs(math.sin(angle))
    w = (width * c - height * s) / math.cos(2 * angle)
    h = (height * c - width * s) / math.cos(2 * angle)
    if w <= 0 or h <= 0:
        return None
    half = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2
    turn = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    return half @ turn.T + np.array([(x0 + x1) / 2, (y0 + y1) / 2])


def fit_in_box(photo: SourceImage, spec: TraySpec, box_corners: np.ndarray, *, max_deg: float, refine_pitch: float,
               min_contrast: float) -> BoxFit:
    """The box's own fit, or a turned rectangle in it whose walls fit clearly better (coarse to fine over +-max_deg)."""
    scale = work_px_per_mm(spec)

    def fit(turned_deg: float) -> BoxFit | None:
        corners = box_corners if turned_deg == 0 else inscribed(box_corners, turned_deg)
        if corners is None:
            return None
        work = rectify(photo, corners, spec, scale, coverage=True)
        grid = fit_grid(work.image, spec, scale, coverage=work.coverage, max_shift_pitch=refine_pitch)
        return BoxFit(np.asarray(corners, dtype=np.float64), turned_deg, work, grid)

    upright = fit(0.0)
    if max_deg <= 0 or upright.grid.contrast >= GOOD_LOCK:
        return upright
    steps = int(max_deg / _COARSE_STEP_DEG)
    tried = [f for k in range(1, steps + 1) for f in (fit(k * _COARSE_STEP_DEG), fit(-k * _COARSE_STEP_DEG)) if f is not None]
    if not tried:
        return upright
    best = max(tried, key=lambda f: f.grid.contrast)
    for step in _FINE_STEPS_DEG:
        around = [f for f in (fit(best.turned_deg - step), fit(best.turned_deg + step)) if f is not None]
        best = max([best, *around], key=lambda f: f.grid.contrast)
    # only a clear fit: separate pots with no shared walls fit one turned rectangle or another a little better by chance
    if fits_better(best.grid.contrast, upright.grid.contrast, min_contrast):
        return best
    return dataclasses.replace(upright, nearest_turn=best)


def fits_better(contrast: float, than: float, min_contrast: float, fair: float = _FAIR_CONTRAST) -> bool:
    """Whether walls fitted at `contrast` say the tray lies there rather than where they fitted at `than`: clearly, or
    at least `fair` and far better. The best of many turns fits better than the box by chance, hence its fair floor;
    one tray found by the tray finder that fills the box is no such maximum, and needs only what `auto` needs."""
    return (contrast >= max(min_contrast, GOOD_LOCK, _BETTER_BY * than)
            or contrast >= max(min_contrast, fair, _FAR_BETTER_BY * than))
