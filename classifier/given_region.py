"""A tray's region given by hand, corrected where its walls say it is off.

People draw regions roughly: a box round a turned tray (classifier.box_turn), a few per cent too large or off, round a
tray seen at a slant. The grid fit mends a region out by up to `grid_refine_pitch`; beyond that the cells land on
their neighbours' walls. On a 200-cell tray a box 8 % too large or moved 4 % is most of a pitch out at the tray's ends,
the walls still fit somewhat (contrast 2.4-2.6), and a quarter of the cells were classified wrong with no review
asked (rendered). So where the region's walls fit poorly (contrast < 3), in turn:

1. the tray finder's grid lock is run from it (the grid free to move by most of a pitch and stretch 15 %, in a view
   10 % wider; again from its result while that fits better), and from the box's best turn where a turn fitted only
   partly; a clear lock (contrast >= 3 and 1.25 x the region's own) within 0.6 pitch of it is the region;
2. for a box, the tray finder on the photograph cut round it: the tray found is the region if it fills the box (the
   box is its bounding box) and its walls fit clearly, or as well as `auto` asks and three times better than the
   box's (a tray at a slant is a trapezoid no turn or lock fits; black plastic on a grey belt fits at 1-2 wherever);
3. a clear lock further off is no proof (a grid a pitch over fits a tray's inner walls too): the region stands and
   the tray is held for review, or, where the region's own cells are no grid at all, the lock's cells are used and
   the tray is held all the same.

A box whose walls fit clearly can still be fitted a pitch along (a 128-cell tray's box half a pitch tight, its turn
fitted with the cells 1.2 pitch out, rendered): where the fit moved cells over the review's half a pitch, the tray
found in the box replaces it if its cells lie nearer the box's own grid (`_nearer_home`).

A clear fit that moved cells less than that can still be a pitch along: a box moved 4 % of its width is 0.8 pitch off
a 200-cell tray, and the grid one pitch along lies only 0.2 pitch from the box. Its walls fit as well as the tray's
own (contrast 3-6), and nothing was said (rendered, the training recipe's seeds 5400 and 5500, 40 trays each, boxed
moved 4 %, the picture turned 2.4 deg or not: of the 160 boxes, 11 a pitch along and not held, 33-47 % of their cells
right). The inner walls cannot tell those grids apart; the tray's outline against the belt can. So every box is held
against the tray the tray finder finds in it: where the two lie half a pitch or more apart, the tray found is the
region if its walls fit at least as well, and otherwise the box's cells stand and the tray is held for review.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from classifier.box_turn import BoxFit, fit_in_box, fits_better, outline_turn_deg
from classifier.errors import RoiError
from classifier.review import FOUND_OUTSIDE_SHARE_MAX, GRID_MOVED_PITCH_MAX
from classifier.roi import RoiRequest, SourceImage, choose_px_per_mm
from classifier.tray_finder import GOOD_LOCK, TrayLocation, grid_corners, locate_tray
from core.config import ClassifierConfig
from core.tray import TraySpec

_LOCK_ROUNDS = 3
_LOCK_BETTER_BY = 1.25
# A lock further than this from the region given may be one pitch over (a 200-cell tray's region 8 % too large or
# moved 4 %: the locked grid 1.0 pitch out, wall contrast 3.4-4.3 against 5.2 on the true one, rendered)
_LOCK_MOVE_MAX_PITCH = 0.6
# The box is the tray's bounding box: a tray found in it must fill it (intersection over union of the boxes)
_FOUND_BOX_IOU_MIN = 0.85
# ... where the box's own walls fit clearly but a pitch along, a box half a pitch off at each edge (a 6x12 tray's: 0.84)
_FOUND_ROUGH_BOX_IOU_MIN = 0.7
_FOUND_WORDS = "the tray found inside the box given"
_FOUND_MARGIN = 0.1  # of the box's size, around it, for the tray finder's view of the background


@dataclass(frozen=True)
class GivenRegion:
    """What the pipeline cuts the tray on: a fit of the region (or of a turn or the tray found in it), or a lock."""

    fit: BoxFit | None  # its grid is reused by the pipeline
    lock: TrayLocation | None  # a grid lock's corners and cells (the pipeline reuses them as an auto-found tray's)
    words: str = ""  # how the region was corrected ("" as given)
    doubt: str = ""  # why its cells may be a pitch out ("" none): the tray is held for review
    turned_deg: float = 0.0  # the tray found turned by this much inside the upright box given
    found: bool = False  # the tray the tray finder found inside the box given

    @property
    def corners(self) -> np.ndarray:
        return self.lock.corners_px if self.lock is not None else self.fit.corners


def correct_given_region(photo: SourceImage, spec: TraySpec, request: RoiRequest, config: ClassifierConfig,
                         source: str) -> GivenRegion:
    """The region given by hand, or what its walls say it is (the module docstring)."""
    in_box = _TrayInBox(photo, spec, request, config, source)
    given = _corrected(photo, spec, request, config, source, in_box)
    if not request.box or not config.region_lock or given.found or given.doubt:
        return given
    return _checked_by_the_tray_found(spec, request, given, in_box)


def _corrected(photo: SourceImage, spec: TraySpec, request: RoiRequest, config: ClassifierConfig,
               source: str, in_box: _TrayInBox) -> GivenRegion:
    box_fit = fit_in_box(photo, spec, np.asarray(request.corners, dtype=np.float64),
                         # one row (or column) of cells fits a turned rectangle by chance (a 1x5 strip's box drawn 3 %
                         # tight: "turned 8.75 deg" at contrast 4.6 against 2.5, real): only a grid is searched
                         max_deg=config.box_turn_max_deg if request.box and spec.rows > 1 and spec.cols > 1 else 0.0,
                         refine_pitch=config.grid_refine_pitch, min_contrast=config.min_grid_contrast,
                         turn_hint=lambda: in_box.turn_deg)
    as_fitted = GivenRegion(box_fit, None, f"the tray turned {box_fit.turned_deg:g} deg inside the box given"
                            if box_fit.turned_deg else "", turned_deg=box_fit.turned_deg)
    if box_fit.grid.contrast >= GOOD_LOCK or not config.region_lock:
        if request.box and config.region_lock and _moved(box_fit, spec) > GRID_MOVED_PITCH_MAX:
            # clear walls a pitch along (a 128-cell tray's box half a pitch tight, turned 2.5 deg to fit: cells
            # moved 1.2 pitch, rendered): the tray found in the box, where it fits as clearly and its cells stay home
            found = in_box.accepted(iou_min=_FOUND_ROUGH_BOX_IOU_MIN)
            if found is not None and _nearer_home(found, box_fit, spec):
                return GivenRegion(found, None, f"{_FOUND_WORDS} (its walls fitted there moved "
                                                f"cells {_moved(box_fit, spec):.1f} pitch; wall contrast {found.grid.contrast:.2f})",
                                   found=True)
        return as_fitted
    start, turned_deg, turned = box_fit.corners, box_fit.turned_deg, as_fitted.words
    lock = _lock_from(photo, spec, start, source)
    if (lock is None or lock.contrast < GOOD_LOCK) and box_fit.nearest_turn is not None:
        # turned and drawn off at once (a box round a turned tray's rim, the cells' grid asked for): lock from the turn
        turned_lock = _lock_from(photo, spec, box_fit.nearest_turn.corners, source)
        if turned_lock is not None and (lock is None or turned_lock.contrast > lock.contrast):
            lock, start = turned_lock, box_fit.nearest_turn.corners
            turned_deg = box_fit.nearest_turn.turned_deg
            turned = f"the tray turned about {turned_deg:g} deg inside the box given"
    clear = lock is not None and lock.contrast >= GOOD_LOCK
    moved = _moved_pitch(lock.corners_px, start, spec) if clear else 0.0
    if request.box and (not clear or moved > _LOCK_MOVE_MAX_PITCH):
        found = in_box.accepted(than=box_fit.grid.contrast)
        if found is not None:
            return GivenRegion(found, None, f"{_FOUND_WORDS}, seen at a slant or turned (wall contrast "
                                            f"{box_fit.grid.contrast:.2f} -> {found.grid.contrast:.2f})", found=True)
    if not clear:
        return as_fitted
    if moved <= _LOCK_MOVE_MAX_PITCH:
        if lock.contrast < _LOCK_BETTER_BY * box_fit.grid.contrast:
            return as_fitted
        words = (f"the region given fitted to the tray's walls (corners moved up to {moved:.1f} pitch; wall contrast "
                 f"{box_fit.grid.contrast:.2f} -> {lock.contrast:.2f})")
        return GivenRegion(None, lock, f"{turned}; {words}" if turned else words, turned_deg=turned_deg)
    doubt = (f"the tray's walls fit better {moved:.1f} pitch off the region given (wall contrast {box_fit.grid.contrast:.2f} "
             f"on it, {lock.contrast:.2f} off it): the cells may be a pitch out; check the region")
    if box_fit.grid.contrast >= config.min_grid_contrast:
        return GivenRegion(box_fit, None, as_fitted.words, doubt, box_fit.turned_deg)
    words = f"the cells taken from the walls found {moved:.1f} pitch off the region given"
    return GivenRegion(None, lock, f"{turned}; {words}" if turned else words, doubt, turned_deg)


def _checked_by_the_tray_found(spec: TraySpec, request: RoiRequest, given: GivenRegion, in_box: _TrayInBox) -> GivenRegion:
    """The cells fitted to a box, held against the tray the tray finder finds in it (the module docstring, last
    paragraph): the walls inside a tray fit as well a pitch along, and only the tray's outline against what lies round
    it says which grid is the tray's. A tray found that is more than this tray (much of the object found outside it)
    says nothing."""
    found = in_box.accepted(iou_min=_FOUND_ROUGH_BOX_IOU_MIN, outside_share_max=FOUND_OUTSIDE_SHARE_MAX)
    if found is None:
        return given
    pitch_px = np.array([spec.pitch_x_mm, spec.pitch_y_mm]) * choose_px_per_mm(request.corners, spec, 0.0)
    apart = _apart(_source_centres(given), found.work.to_source(found.grid.centres_px), pitch_px)
    if apart < GRID_MOVED_PITCH_MAX:
        return given
    contrast = given.lock.contrast if given.lock is not None else given.fit.grid.contrast
    if found.grid.contrast >= contrast:
        return GivenRegion(found, None, f"{_FOUND_WORDS} (the walls fitted to the box put its cells {apart:.1f} pitch from it; "
                                        f"wall contrast {contrast:.2f} -> {found.grid.contrast:.2f})", found=True)
    doubt = (f"{_FOUND_WORDS} lies {apart:.1f} pitch from the cells fitted to it (wall contrast "
             f"{found.grid.contrast:.2f} against {contrast:.2f}): the cells may be a pitch out; check the region")
    return dataclasses.replace(given, doubt=doubt)


def _source_centres(given: GivenRegion) -> np.ndarray:
    """The cell centres the pipeline will cut, in the photograph's px."""
    return given.lock.centres_px if given.lock is not None else given.fit.work.to_source(given.fit.grid.centres_px)


def _apart(centres: np.ndarray, others: np.ndarray, pitch_px: np.ndarray) -> float:
    """How far two sets of cell centres lie apart, in pitches (`pitch_px`: x, y; the most of any cell on either axis)."""
    return float((np.abs(centres - others) / pitch_px).max(initial=0.0))


def _moved(fit: BoxFit, spec: TraySpec) -> float:
    """How far the fit moved its cells from the box's even grid, in pitches (the most of any cell)."""
    return float(fit.grid.moved_pitch(spec, fit.work.px_per_mm).max(initial=0.0))


def _nearer_home(found: BoxFit, box: BoxFit, spec: TraySpec) -> bool:
    """Whether the tray found in a box is likelier the tray than the box's own fit, which moved its cells over half a
    pitch: its cells within half a pitch of the box's grid, or nearer it than the box fit's and on clearer walls (a
    200-cell tray turned 1.5 deg, boxed half a pitch off: found 0.8 pitch from the box's grid at contrast 6.4, the box
    fit 1.0 pitch along at 3.3, rendered)."""
    moved = _moved_on(found, box, spec)
    return moved <= GRID_MOVED_PITCH_MAX or (moved < _moved(box, spec) and found.grid.contrast > box.grid.contrast)


def _moved_on(fit: BoxFit, box: BoxFit, spec: TraySpec) -> float:
    """How far `fit`'s cells lie from the even grid of the box's fit, in pitches (the most of any cell): the tray found
    in a box may itself be a pitch along (a white foam tray's rim taken for a column of cells, rendered), and it
    stays clear of that only where its cells are near where the box puts them."""
    centres = box.work.from_source(fit.work.to_source(fit.grid.centres_px))
    return _apart(centres, box.grid.nominal_centres_px, np.array([spec.pitch_x_mm, spec.pitch_y_mm]) * box.work.px_per_mm)


def _lock_from(photo: SourceImage, spec: TraySpec, corners: np.ndarray, source: str) -> TrayLocation | None:
    """The grid lock from a region, again from its result while that fits better (each lock moves the grid by most of
    a pitch at most: a region further off takes a few); None where no grid is found."""
    lock = None
    for _ in range(_LOCK_ROUNDS):
        try:
            again = grid_corners(photo, spec, corners, source=source)
        except RoiError:
            break
        if lock is not None and again.contrast <= lock.contrast:
            break
        lock, corners = again, again.corners_px
    return lock


def _moved_pitch(corners: np.ndarray, start: np.ndarray, spec: TraySpec) -> float:
    """How far the corners moved from `start`, in pitches (the smaller pitch, at the photograph's scale)."""
    return float(np.abs(corners - start).max() / min(spec.pitch_x_mm, spec.pitch_y_mm) / choose_px_per_mm(start, spec, 0.0))


class _TrayInBox:
    """The tray finder on the photograph cut round the box, fitted again at full reach: looked for once, however many
    of the corrections above ask for it (each takes it on its own terms, `accepted`)."""

    def __init__(self, photo: SourceImage, spec: TraySpec, request: RoiRequest, config: ClassifierConfig, source: str):
        self.photo, self.spec, self.request, self.config, self.source = photo, spec, request, config, source

    @cached_property
    def located(self) -> tuple[np.ndarray, float, float] | None:
        """(the tray's corners in the photograph, their bounding box's intersection over union with the box, the share
        of the object found outside the tray), or None where no tray is found."""
        (x0, y0), (x1, y1) = self.request.corners.min(axis=0), self.request.corners.max(axis=0)
        height, width = self.photo.image.shape[:2]
        mx, my = _FOUND_MARGIN * (x1 - x0), _FOUND_MARGIN * (y1 - y0)
        left, top = int(max(0, x0 - mx)), int(max(0, y0 - my))
        right, bottom = int(min(width, x1 + mx)), int(min(height, y1 + my))
        if right - left < 16 or bottom - top < 16:
            return None
        try:
            inside = locate_tray(self.photo.image[top:bottom, left:right], self.spec, source=self.source)
        except RoiError:
            return None
        corners = inside.corners_px + np.array([left, top], dtype=np.float64)
        (fx0, fy0), (fx1, fy1) = corners.min(axis=0), corners.max(axis=0)
        overlap = max(0.0, min(x1, fx1) - max(x0, fx0)) * max(0.0, min(y1, fy1) - max(y0, fy0))
        union = (x1 - x0) * (y1 - y0) + (fx1 - fx0) * (fy1 - fy0) - overlap
        return corners, (overlap / union if union > 0 else 0.0), inside.blob_outside_share

    @property
    def turn_deg(self) -> float | None:
        """The turn of the tray found (None where none is found): where the box's search for a turned tray starts."""
        return outline_turn_deg(self.located[0]) if self.located is not None else None

    @cached_property
    def fit(self) -> BoxFit:
        return fit_in_box(self.photo, self.spec, self.located[0], max_deg=0.0, refine_pitch=self.config.grid_refine_pitch,
                          min_contrast=self.config.min_grid_contrast)

    def accepted(self, iou_min: float = _FOUND_BOX_IOU_MIN, than: float | None = None,
                 outside_share_max: float = 1.0) -> BoxFit | None:
        """The tray found, taken only where it fills the box and its walls fit clearly (a box round a strip of a larger
        flat finds the flat, or nothing), or, with `than` (the box's own wall contrast), as well as `auto` asks and far
        better than the box's (classifier.box_turn.fits_better); and, with `outside_share_max`, only where no more of
        the object found lies outside it."""
        if self.located is None:
            return None
        _, iou, outside_share = self.located
        if iou < iou_min or outside_share > outside_share_max:
            return None
        contrast, floor = self.fit.grid.contrast, self.config.min_grid_contrast
        if contrast >= GOOD_LOCK or (than is not None and fits_better(contrast, than, floor, fair=floor)):
            return self.fit
        return None
