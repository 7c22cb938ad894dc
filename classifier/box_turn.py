"""A tray turned inside the upright box a person drew around it.

People give a tray's region as a box x0,y0,x1,y1 (the labels.json format, a quick `--roi`), but a tray on a bench or a
belt is seldom square to the camera. Cut on the box's own grid, a 200-cell tray turned 2 degrees is out by a third of a
pitch at its ends: the walls no longer fit (wall contrast 5.3 -> 0.5) and the cells are wrong; from 4 degrees the
region is refused. The box still says where the tray is: it is the tray's bounding box. So where the walls fit the box
poorly, the rectangles inscribed in it at small angles are tried, and the one whose walls fit clearly best is the
tray's region, if its walls fit clearly (wall contrast 3 or more: separate pots with no shared walls fit some turned
rectangle a little better by chance). The box's own fit stands where it is good, or where no turn fits clearly better.
The search starts at the turn of the tray the tray finder sees in the box, which is within about a degree of the
walls' best turn; the whole range is searched only where that start does not fit clearly.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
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
               min_contrast: float, turn_hint: Callable[[], float | None] | None = None) -> BoxFit:
    """The box's own fit, or a turned rectangle in it whose walls fit clearly better (coarse to fine over +-max_deg).
    `turn_hint` gives the turn of the tray's outline found in the box (None where none is found): the rectangles at
    that turn are tried first, and where one fits clearly better than the box the search stops there (about 9 fits in
    place of 25: a turned tray's box took 0.3-0.5 s more than its corners). Where none does, every turn is tried."""
    scale = work_px_per_mm(spec)
    fits: dict[float, BoxFit | None] = {}

    def fit(turned_deg: float) -> BoxFit | None:
        if turned_deg not in fits:
            corners = box_corners if turned_deg == 0 else inscribed(box_corners, turned_deg)
            if corners is None:
                fits[turned_deg] = None
            else:
                work = rectify(photo, corners, spec, scale, coverage=True)
                grid = fit_grid(work.image, spec, scale, coverage=work.coverage, max_shift_pitch=refine_pitch)
                fits[turned_deg] = BoxFit(np.asarray(corners, dtype=np.float64), turned_deg, work, grid)
        return fits[turned_deg]

    upright = fit(0.0)
    if max_deg <= 0 or upright.grid.contrast >= GOOD_LOCK:
        return upright
    steps = int(max_deg / _COARSE_STEP_DEG)
    hint_deg = turn_hint() if turn_hint is not None else None
    if hint_deg is not None and math.isfinite(hint_deg) and abs(hint_deg) <= max_deg:
        hinted = _best_turn(fit, _climbed(fit, round(hint_deg / _COARSE_STEP_DEG), steps))
        if hinted is not None and hinted.grid.contrast >= GOOD_LOCK and fits_better(hinted.grid.contrast,
                                                                                     upright.grid.contrast, min_contrast):
            return hinted
    best = _best_turn(fit, [k * sign for k in range(1, steps + 1) for sign in (1, -1)])
    if best is None:
        return upright
    # only a clear fit: separate pots with no shared walls fit one turned rectangle or another a little better by chance
    if fits_better(best.grid.contrast, upright.grid.contrast, min_contrast):
        return best
    return dataclasses.replace(upright, nearest_turn=best)


def _climbed(fit: Callable[[float], BoxFit | None], start: int, steps: int) -> list[int]:
    """The coarse turns (in coarse steps, never 0: the box itself) from the hinted one and its neighbours on, uphill
    while the walls fit better and the turn stays within the search (the outline's turn is within about a degree of
    the walls' best one: a tilted tray's sides, a rim found for the tray)."""
    tried = [k for k in (start - 1, start, start + 1) if k and abs(k) <= steps]
    if not tried:
        return []

    def contrast(k: int) -> float:
        found = fit(k * _COARSE_STEP_DEG)
        return found.grid.contrast if found is not None else -1.0

    best = max(tried, key=contrast)
    while best in (min(tried), max(tried)):
        beyond = best + (1 if best == max(tried) else -1)
        if not beyond or abs(beyond) > steps:
            break
        tried.append(beyond)
        if contrast(beyond) <= contrast(best):
            break
        best = beyond
    return tried


def _best_turn(fit: Callable[[float], BoxFit | None], coarse: list[int]) -> BoxFit | None:
    """The best of the coarse turns (in coarse steps), refined on the fine steps around it."""
    tried = [f for f in (fit(k * _COARSE_STEP_DEG) for k in coarse) if f is not None]
    if not tried:
        return None
    best = max(tried, key=lambda f: f.grid.contrast)
    for step in _FINE_STEPS_DEG:
        around = [f for f in (fit(best.turned_deg - step), fit(best.turned_deg + step)) if f is not None]
        best = max([best, *around], key=lambda f: f.grid.contrast)
    return best


def outline_turn_deg(corners: np.ndarray) -> float:
    """The turn of a tray's outline (TL, TR, BR, BL) on the picture, in the sense `inscribed` turns a rectangle: the
    mean of its four sides' directions (a tilted tray's sides converge; their mean is its turn)."""
    tl, tr, br, bl = np.asarray(corners, dtype=np.float64)
    down_left, down_right = bl - tl, br - tr
    sides = np.array([tr - tl, br - bl, [down_left[1], -down_left[0]], [down_right[1], -down_right[0]]])  # all along x
    x, y = (sides / np.hypot(sides[:, 0], sides[:, 1])[:, None]).sum(axis=0)
    return float(np.degrees(np.arctan2(y, x)))


def fits_better(contrast: float, than: float, min_contrast: float, fair: float = _FAIR_CONTRAST) -> bool:
    """Whether walls fitted at `contrast` say the tray lies there rather than where they fitted at `than`: clearly, or
    at least `fair` and far better. The best of many turns fits better than the box by chance, hence its fair floor;
    one tray found by the tray finder that fills the box is no such maximum, and needs only what `auto` needs."""
    return (contrast >= max(min_contrast, GOOD_LOCK, _BETTER_BY * than)
            or contrast >= max(min_contrast, fair, _FAR_BETTER_BY * than))
