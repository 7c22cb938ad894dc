"""Tray image -> rectified tray -> cells -> leaf features -> classes: the one entry point.

The host's camera loop, the dashboard's algorithm and picture tests, `cullreplant classify`
and the CNN data-set builder all call `analyse_tray`, so they see the same region, the same
cells and the same features (IEEE Access 2023: region of interest, split into cells, each
cell then resized for the CNN; AgriEngineering 2024 and Agronomy 2022: leaf area by excess
green, Otsu and opening, judged against a standard).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from classifier.errors import ImageError, MethodUnavailable, RoiError
from classifier.evidence import PLANT, Verdict, combine, read_evidence
from classifier.features import (
    COLOUR_OPENING_MM,
    LeafMask,
    add_colour_leaves,
    add_pale_leaves,
    cell_colour,
    cell_features,
    leaf_colour,
    leaf_mask,
    moss_fractions,
    opening_kernel_px,
    substrate,
)
from classifier.grid import CellGrid, fit_grid, nominal_boxes, work_px_per_mm
from classifier.images import check_colour, check_image
from classifier.review import (
    GRID_MOVED_PITCH_MAX,
    NO_REVIEW,
    OUTSIDE_SHARE_MAX,
    TrayReview,
    leaf_colour_trained,
    review_tray,
)
from classifier.roi import (
    SourceImage,
    choose_px_per_mm,
    full_corners,
    mean_sides_px,
    parse_roi,
    rectify,
    view_homography,
    view_size_px,
)
from classifier.threshold import ThresholdStandard
from classifier.white_balance import NO_CORRECTION, CastCorrection, remove_strong_cast
from core.config import ClassifierConfig
from core.errors import UserError
from core.tray import TraySpec

METHODS = ("threshold", "cnn")
MIN_CELL_PX = 12  # a cell narrower than this in the rectified view holds no usable leaf


@dataclass(frozen=True)
class CellAnalysis:
    row: int
    col: int
    index: int
    box_px: tuple[int, int, int, int]  # x0, y0, x1, y1 of the cell opening in the rectified tray
    image: np.ndarray = field(repr=False)  # BGR crop with the configured margin (a view into `rectified`)
    features: dict[str, float]
    cls: str
    confidence: float
    probabilities: dict[str, float]
    centre_px: tuple[float, float]  # the cell's centre in the source image
    doubt: str = ""  # why the measured evidence disagrees with the class; empty when it agrees
    overruled: str = ""  # the evidence rule changed the classifier's class: what it said and what was measured
    outside_share: float = 0.0  # of the cell's opening, the share outside the photograph (a region past its edge)

    def to_dict(self) -> dict:
        extra = {k: round(v, 4) if isinstance(v, float) else v for k, v in self.features.items()
                 if k not in ("leaf_area_px", "leaf_area_mm2")}
        return {
            "row": self.row,
            "col": self.col,
            "index": self.index,
            "class": self.cls,
            "confidence": round(self.confidence, 4),
            "leaf_area_px": int(self.features["leaf_area_px"]),
            "leaf_area_mm2": round(self.features["leaf_area_mm2"], 2),
            "probabilities": {k: round(v, 4) for k, v in self.probabilities.items()},
            "box_px": list(self.box_px),
            "centre_px": [round(v, 1) for v in self.centre_px],
            "features": extra,
            "doubt": self.doubt,
            "overruled": self.overruled,
            "outside_picture_share": round(self.outside_share, 3),
        }


@dataclass(frozen=True)
class TrayAnalysis:
    spec: TraySpec
    roi_corners_px: np.ndarray  # (4, 2) TL, TR, BR, BL of the tray's outer outline in the source image
    rectified: np.ndarray = field(repr=False)  # BGR top view of the tray
    mm_per_px: float  # of the rectified view
    cells: list[CellAnalysis]  # row-major
    timing_ms: dict[str, float]
    method: str = "threshold"
    roi_mode: str = "auto"
    roi_turned_deg: float = 0.0  # the tray found turned by this much inside the upright box given (classifier.box_turn)
    roi_refined: str = ""  # how the region given by hand was corrected, in words ("" as given)
    homography: np.ndarray = field(default=None, repr=False)  # 3x3 source px -> rectified px
    leaf_threshold: float = 0.0  # the ExG level used for leaf pixels
    grid_contrast: float = 0.0  # wall evidence of the fitted grid
    standard_mm2: tuple[float, float] = (0.0, 0.0)  # threshold method: (weak, healthy) standards in force
    grid_mode: str = "fitted"  # "fitted" (walls found) or "nominal" (the region's even grid taken on trust)
    grid_reason: str = ""  # why the grid is nominal
    review: TrayReview = NO_REVIEW
    colour_cast: CastCorrection = NO_CORRECTION  # a strong magenta cast taken out before analysis (classifier.white_balance)

    def cell(self, row: int, col: int) -> CellAnalysis:
        return self.cells[self.spec.index(row, col)]

    def classes(self) -> list[str]:
        return [c.cls for c in self.cells]

    def to_dict(self) -> dict:
        """The documented JSON of `cullreplant classify --json`."""
        return {
            "tray": {
                "name": self.spec.name,
                "rows": self.spec.rows,
                "cols": self.spec.cols,
                "roi": [[round(float(x), 1), round(float(y), 1)] for x, y in self.roi_corners_px],
                "roi_mode": self.roi_mode,
                "roi_turned_deg": round(self.roi_turned_deg, 2),
                "roi_refined": self.roi_refined,
                "mm_per_px": round(self.mm_per_px, 5),
                "rectified_px": [int(self.rectified.shape[1]), int(self.rectified.shape[0])],
                "method": self.method,
                "leaf_exg_threshold": round(self.leaf_threshold, 1),
                "grid_contrast": round(self.grid_contrast, 2),
                "standard_mm2": {"weak": round(self.standard_mm2[0], 1), "healthy": round(self.standard_mm2[1], 1)},
                "colour_cast": self.colour_cast.to_dict(),
            },
            "grid": {"mode": self.grid_mode, "reason": self.grid_reason},
            "review": self.review.to_dict(),
            "cells": [c.to_dict() for c in self.cells],
            "timing_ms": {k: round(v, 2) for k, v in self.timing_ms.items()},
        }


def analyse_tray(
    image_bgr: np.ndarray,
    spec: TraySpec,
    *,
    roi="auto",
    method: str = "threshold",
    config: ClassifierConfig | None = None,
    cnn=None,
    source: str = "image",
) -> TrayAnalysis:
    """Classify every cell of the tray in `image_bgr`.

    roi: 'auto', 'full', 'x0,y0,x1,y1', eight corner numbers or a 4x2 array (see classifier.roi).
    method: 'threshold' (leaf area against the standard) or 'cnn' (classifier.cnn; `cnn` may be
    a loaded CellClassifier, else the checkpoint at config.model_path is loaded).
    source: how the image is named in errors (a path, a camera URL).

    The stages, each timed in `timing_ms`: region (where the tray is), warp and split (its top
    view and cells), features (leaf mask, areas, moss), classes (threshold or CNN), evidence
    (the classes held against the measurements, classifier.evidence) and review (whether the
    tray may be acted on unseen, classifier.review)."""
    config = config or ClassifierConfig()
    if method not in METHODS:
        raise MethodUnavailable(f"method {method!r} unknown; choose one of {', '.join(METHODS)}")
    classifier = cnn_classifier(cnn, config) if method == "cnn" else None
    clock = _Clock()
    image = check_image(image_bgr, source)
    check_colour(image, source)
    image, cast = remove_strong_cast(image)
    region, placed = _region_and_cells(image, spec, roi, config, source, clock)
    grid = placed.grid.scaled(region.px_per_mm / placed.work_px_per_mm)
    pad_px = _reach_past_region_px(grid, spec, region.px_per_mm)
    view = rectify(image, region.corners, spec, region.px_per_mm, coverage=True, pad_px=pad_px)
    grid = grid.shifted(pad_px)
    boxes = [tuple(box) for box in _integer_boxes(grid, view.image.shape).tolist()]
    clock.lap("split")
    measured = _measure(view.image, boxes, placed, spec, region.px_per_mm, config)
    clock.lap("features")
    crops = [_crop(view.image, box, config.cell_margin_pct) for box in boxes]
    if classifier is None:
        verdicts = [measured.standard.classify(f["leaf_area_mm2"]) for f in measured.features]
    else:
        verdicts = [(cls, max(probs.values()), probs) for cls, probs in classifier.predict(crops)]
    clock.lap("classes")
    finals = _weigh_evidence(method, verdicts, measured, view.image, boxes, spec, config)
    outside = _outside_shares(view.coverage, boxes)
    finals = _doubt_cells_outside(finals, outside, config.evidence_doubt_confidence)
    cells = _cells(spec, boxes, crops, measured.features, finals, view.to_source(grid.centres_px).tolist(), outside)
    clock.lap("evidence")
    review = review_tray(cells, method=method, grid_mode=placed.mode, grid_reason=placed.reason,
                         cell_px=max(spec.pitch_x_mm, spec.pitch_y_mm) * region.source_px_per_mm,
                         region_doubt=region.given.doubt if region.given is not None else "",
                         grid_pushed_share=placed.pushed_share,
                         grid_moved_pitch=float(placed.grid.moved_pitch(spec, placed.work_px_per_mm).max(initial=0.0)),
                         found_outside_share=region.location.blob_outside_share if region.location is not None else 0.0,
                         region_proportion=_proportion(region.corners, spec), cast=cast)
    clock.lap("review")
    return TrayAnalysis(
        spec=spec,
        roi_corners_px=np.asarray(region.corners, dtype=np.float64),
        rectified=view.image,
        mm_per_px=1.0 / region.px_per_mm,
        cells=cells,
        timing_ms=clock.laps,
        method=method,
        roi_mode=region.mode,
        roi_turned_deg=region.given.turned_deg if region.given is not None else 0.0,
        roi_refined=region.given.words if region.given is not None else region.words,
        homography=view.homography,
        leaf_threshold=measured.leaf_threshold,
        grid_contrast=grid.contrast,
        standard_mm2=(measured.standard.weak_mm2, measured.standard.healthy_mm2),
        grid_mode=placed.mode,
        grid_reason=placed.reason,
        review=review,
        colour_cast=cast,
    )


@dataclass(frozen=True)
class _Region:
    """Where the tray is in the photograph, and at what scale its top view is made."""

    photo: SourceImage
    mode: str  # "auto", "full" or "manual"
    text: str  # the region as the user gave it (for errors)
    corners: np.ndarray
    px_per_mm: float
    source_px_per_mm: float  # the photograph's own scale over the region (for the cell size it shows)
    location: object = None  # classifier.tray_finder.TrayLocation when auto-found
    given: object = None  # classifier.given_region.GivenRegion for a region given by hand (its fitted grid is reused)
    words: str = ""  # how the region was found where it was not as asked (auto fell back to the whole frame)


@dataclass(frozen=True)
class _PlacedCells:
    """The cell grid in a small working view, with the view and boxes the moss share is measured on."""

    grid: CellGrid
    work_px_per_mm: float
    small_view: np.ndarray
    small_boxes: np.ndarray
    mode: str  # "fitted" or "nominal"
    reason: str
    pushed_share: float = 0.0  # cells moved to the edge of the fit's reach (a direct fit; a lock is checked apart)


@dataclass(frozen=True)
class _Measured:
    features: list[dict[str, float]]
    standard: ThresholdStandard
    leaf_threshold: float
    leaf: LeafMask
    px_per_mm: float


def _find_region(image: np.ndarray, spec: TraySpec, roi, config: ClassifierConfig, source: str) -> _Region:
    photo = SourceImage(image)
    request = parse_roi(roi)
    location = None
    if request.mode == "auto":
        from classifier.tray_finder import locate_tray

        location = locate_tray(photo, spec, source=source)
        corners = location.corners_px
    elif request.mode == "full":
        corners = full_corners(image)
    else:
        corners = request.corners
    px_per_mm = choose_px_per_mm(corners, spec, config.rectified_px_per_mm)
    _check_cell_size(spec, px_per_mm, source)
    given = None
    if request.mode == "corners" and config.grid_refine_pitch > 0:
        from classifier.given_region import correct_given_region

        given = correct_given_region(photo, spec, request, config, source)
        location, corners = given.lock, given.corners
        px_per_mm = choose_px_per_mm(corners, spec, config.rectified_px_per_mm)
        _check_cell_size(spec, px_per_mm, source)
    mode = request.mode if request.mode != "corners" else "manual"
    return _Region(photo, mode, request.text(), np.asarray(corners, dtype=np.float64), px_per_mm,
                   choose_px_per_mm(corners, spec, 0.0), location, given)


def _region_and_cells(image: np.ndarray, spec: TraySpec, roi, config: ClassifierConfig, source: str,
                      clock: _Clock) -> tuple[_Region, _PlacedCells]:
    """The tray's region and its cells. `auto` finds a tray by the background round it, and a photograph framed on the
    tray has none (a real 3x5 flat cut to its box: "no 3x5 tray grid in the region auto"): the whole frame is taken
    then, where its walls fit clearly and no cell moves so far that the review would hold the tray for its region (a
    frame cut inside the tray fits walls a cell along: classifier.review.GRID_MOVED_PITCH_MAX)."""
    try:
        region = _find_region(image, spec, roi, config, source)
        clock.lap("region")
        placed = _place_cells(region, spec, config, source, clock)
        if region.mode == "auto" and _reaches_the_edge(region.corners, image.shape):
            found = region.location.contrast if region.location is not None else placed.grid.contrast
            framed = _framed_tray(image, spec, config, source, clock,
                                  f"the tray auto found reached the picture's edge (wall contrast {found:.2f})")
            if framed is not None and framed[1].grid.contrast > found:
                return framed
        return region, placed
    except RoiError as refused:
        if parse_roi(roi).mode != "auto":
            raise
        refusal = str(refused).removeprefix(f"{source}: ").removesuffix("; check the tray spec and the roi")
        framed = _framed_tray(image, spec, config, source, clock, f"auto found no tray inside the picture ({refusal})")
        if framed is None:
            raise
        return framed


def _proportion(corners: np.ndarray, spec: TraySpec) -> float:
    """The region's proportions (its sides' mean lengths, across over along) over the spec's outer ones."""
    across, along = mean_sides_px(corners)
    return float(across / along / (spec.outer_x_mm / spec.outer_y_mm)) if along > 0 else 0.0


# the auto-found tray's outline within this share of the picture's size of its edge, or past it
EDGE_SHARE = 0.02


def _reaches_the_edge(corners: np.ndarray, shape: tuple[int, ...]) -> bool:
    height, width = shape[:2]
    margin = EDGE_SHARE * np.array([width, height])
    corners = np.asarray(corners, dtype=np.float64)
    return bool(np.any(corners < margin) or np.any(corners > np.array([width, height]) - margin))


def _framed_tray(image: np.ndarray, spec: TraySpec, config: ClassifierConfig, source: str, clock: _Clock,
                 why: str) -> tuple[_Region, _PlacedCells] | None:
    from classifier.tray_finder import GOOD_LOCK

    try:
        region = _find_region(image, spec, "full", config, source)
        placed = _place_cells(region, spec, config, source, clock)
    except UserError:
        return None
    moved = placed.grid.moved_pitch(spec, placed.work_px_per_mm).max(initial=0.0)
    if placed.mode != "fitted" or placed.grid.contrast < GOOD_LOCK or moved > GRID_MOVED_PITCH_MAX:
        return None
    words = (f"{why}; the tray fills the picture: the whole frame, its walls fitted (wall contrast "
             f"{placed.grid.contrast:.2f}, cells moved up to {moved:.2f} pitch)")
    return replace(region, words=words), placed


def _place_cells(region: _Region, spec: TraySpec, config: ClassifierConfig, source: str, clock: _Clock) -> _PlacedCells:
    """The grid fitted to the walls; where a region given by hand shows no walls (separate pots,
    inserts without a shared wall, a tray cut by the image edge), its even nominal grid, said so."""
    from classifier.tray_finder import GOOD_LOCK

    work_scale = work_px_per_mm(spec)
    location = region.location
    if location is not None and config.grid_refine_pitch > 0 and location.contrast >= GOOD_LOCK:
        # the tray finder fitted the grid clearly already: its cells, seen from the final top
        # view, and its own small view for the moss share (no second small warp)
        to_work = view_homography(region.photo, region.corners, spec, work_scale)
        clock.lap("warp")
        grid = _grid_from_centres(spec, work_scale, cv2.perspectiveTransform(
            location.centres_px.reshape(-1, 1, 2), to_work).reshape(-1, 2), location.contrast)
        return _PlacedCells(grid, work_scale, location.view.image, location.view_boxes_px, "fitted", "")
    if region.given is not None and region.given.fit is not None:  # fitted already while the region was looked for
        work, grid = region.given.fit.work, region.given.fit.grid
        clock.lap("warp")
    else:
        work = rectify(region.photo, region.corners, spec, work_scale, coverage=True)
        clock.lap("warp")
        grid = fit_grid(work.image, spec, work_scale, coverage=work.coverage, max_shift_pitch=config.grid_refine_pitch)
    if grid.contrast >= config.min_grid_contrast:
        return _PlacedCells(grid, work_scale, work.image, grid.boxes_px, "fitted", "",
                            _pushed_share(grid, spec, work_scale, config.grid_refine_pitch))
    found = (f"no {spec.rows}x{spec.cols} tray grid in the region {region.text} "
             f"(wall contrast {grid.contrast:.2f} < {config.min_grid_contrast:g})")
    if region.mode == "auto" or grid.contrast < config.min_nominal_contrast:
        raise RoiError(f"{source}: {found}; check the tray spec and the roi")
    nominal = nominal_boxes(spec, work_scale)
    reason = f"{found}: the cells are the region's even grid, taken on trust"
    return _PlacedCells(CellGrid(nominal, nominal, grid.contrast), work_scale, work.image, nominal, "nominal", reason)


def _pushed_share(grid: CellGrid, spec: TraySpec, px_per_mm: float, refine_pitch: float) -> float:
    """The share of cells the grid fit moved to the edge of its reach (90 % of grid_refine_pitch), where the walls do not
    fit clearly: a region that is off by more than the fit can reach leaves most cells there, on walls that are not
    theirs. A clear fit at the edge has found the walls (a real 1x5 strip's box moved 4 %: all its cells at the edge,
    wall contrast 5.5 and 10.8, every cell right)."""
    from classifier.tray_finder import GOOD_LOCK

    if refine_pitch <= 0 or len(grid.boxes_px) == 0 or grid.contrast >= GOOD_LOCK:
        return 0.0
    return float(np.mean(grid.moved_pitch(spec, px_per_mm) >= 0.9 * refine_pitch))


def _measure(view_bgr: np.ndarray, boxes: list[tuple[int, int, int, int]], placed: _PlacedCells, spec: TraySpec,
             px_per_mm: float, config: ClassifierConfig) -> _Measured:
    """Leaf mask over the grid, then per cell: leaf area and shape (with a second look at pale
    seedlings), leaf colour and the moss share."""
    mm_per_px = 1.0 / px_per_mm
    region = (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes), max(b[3] for b in boxes))
    leaf = leaf_mask(view_bgr, px_per_mm=px_per_mm, leaf_exg_min=config.leaf_exg_min, opening_mm=config.opening_mm,
                     region=region, openings=boxes)
    standard = ThresholdStandard.from_config(config, spec.cell_top_x_mm * spec.cell_top_y_mm)
    features = [cell_features(leaf, box, mm_per_px) for box in boxes]
    if config.pale_leaf_level < 1:
        opening_px = opening_kernel_px(px_per_mm, config.opening_mm)
        level = max(config.leaf_exg_min, config.pale_leaf_level * leaf.otsu)
        for index, box in enumerate(boxes):
            if features[index]["leaf_area_mm2"] < standard.healthy_mm2 and add_pale_leaves(
                view_bgr, leaf, box, opening_px=opening_px, level=level, green_min=config.pale_leaf_green_min,
                min_area_px=config.pale_leaf_min_mm2 * px_per_mm**2, grow=features[index]["leaf_area_mm2"] < 4 * standard.weak_mm2,
            ):
                features[index] = cell_features(leaf, box, mm_per_px)
    moss = moss_fractions(placed.small_view, placed.small_boxes, leaf.threshold, config.moss_green_min)
    for values, box, fraction in zip(features, boxes, moss.tolist(), strict=True):
        values["moss_fraction"] = fraction
        values.update(leaf_colour(view_bgr, leaf, box))
    return _Measured(features, standard, leaf.threshold, leaf, px_per_mm)


def _weigh_evidence(method: str, verdicts, measured: _Measured, view_bgr: np.ndarray, boxes, spec: TraySpec,
                    config: ClassifierConfig) -> list[Verdict]:
    """Each cell's class held against its measurements (classifier.evidence), unless the rule is off."""
    if not config.evidence_rule:
        return [Verdict(cls, confidence, probabilities) for cls, confidence, probabilities in verdicts]
    side_mm = min(spec.cell_top_x_mm, spec.cell_top_y_mm)
    faint = _look_for_faint_leaves(method, verdicts, measured, view_bgr, boxes, spec, config)
    # on leaves of a colour the CNN was never trained on (the review's test, over every cell, the last looks' leaves
    # counted: teal ones show only there), its "sure" empty is no surer than any other call, and an empty call it is
    # unsure of is more likely a seedling it cannot see than on the trays it knows
    trained = leaf_colour_trained(measured.features)
    sure_empty_p = config.evidence_sure_empty_p if trained else 0.0
    unsure_empty_p = 0.0 if trained else config.evidence_untrained_empty_p
    return [
        combine(method, cls, confidence, probabilities,
                read_evidence(features, measured.standard, side_mm, config.evidence_seedling_fraction, faint=faint.get(index, "")),
                config.evidence_doubt_confidence, config.evidence_large_weak_multiple, sure_empty_p, unsure_empty_p,
                trained and config.evidence_doubt_healthy_leaf, not trained and config.evidence_untrained_large_weak_healthy)
        for index, ((cls, confidence, probabilities), features) in enumerate(zip(verdicts, measured.features, strict=True))
    ]


def _look_for_faint_leaves(method: str, verdicts, measured: _Measured, view_bgr: np.ndarray, boxes, spec: TraySpec,
                           config: ClassifierConfig) -> dict[int, str]:
    """Last looks at the cells the CNN calls empty where the leaf mask found no plant: a seedling
    of a colour the CNN never saw can be paler than the tray's leaf level, or hardly green at all.
    Each look's leaf is kept only if the evidence rule reads it as a plant; else the cell's mask
    and features are put back (an algal film's specks, grit, a neighbour's leaf are no seedling).

    1. A lower excess green (`evidence_faint_exg`) where no leaf was found.
    2. The chroma look (classifier.features.add_colour_leaves): blobs whose Lab chroma differs from
       the cell's own substrate, in leaf hues (teal, glaucous, blue-green leaves with no excess green).
    3. The pale look: blobs lighter than the substrate, faintly leaf-coloured (near-white chlorotic
       leaves; white perlite grains look alike).
    What looks 1 and 3 find joins the cell's features, and the evidence rule calls such a cell weak
    and unsure at most (culled and replanted as an empty one would be, the operator's rule for
    unsure cells decides), never healthy: the returned index -> why. What look 2 finds is read as
    any other leaf (its leaf-area class). Looks 2 and 3 mark the features `colour_leaf` 1 or 2."""
    if method != "cnn":
        return {}
    found: dict[int, str] = {}
    opening_px = opening_kernel_px(measured.px_per_mm, config.opening_mm)
    colour_opening_px = opening_kernel_px(measured.px_per_mm, min(config.opening_mm, COLOUR_OPENING_MM))
    mm_per_px = 1.0 / measured.px_per_mm
    side_mm = min(spec.cell_top_x_mm, spec.cell_top_y_mm)
    faint_look = config.evidence_faint_exg < measured.leaf_threshold
    tray = None

    def is_plant(values: dict[str, float]) -> bool:
        return read_evidence(values, measured.standard, side_mm, config.evidence_seedling_fraction).kind == PLANT

    for index, ((cls, _, _), features) in enumerate(zip(verdicts, measured.features, strict=True)):
        box = boxes[index]
        if cls != "empty" or is_plant(features):
            continue
        before = measured.leaf.crop(measured.leaf.mask, box).copy()
        if faint_look and features["leaf_area_mm2"] < measured.standard.weak_mm2 and add_pale_leaves(
                view_bgr, measured.leaf, box, opening_px=opening_px, level=config.evidence_faint_exg,
                green_min=config.pale_leaf_green_min, min_area_px=config.pale_leaf_min_mm2 * measured.px_per_mm**2, grow=True):
            faint = _remeasured(measured, view_bgr, box, features, mm_per_px)
            if is_plant(faint):
                features.update(faint)
                found[index] = "faint (below the tray's leaf level)"
                continue
            measured.leaf.crop(measured.leaf.mask, box)[:] = before
        if tray is None:
            tray = substrate(view_bgr, np.asarray(boxes))
        colour = cell_colour(view_bgr, box, tray, index)
        if colour is None:
            continue
        for mark, look, why in ((1.0, "chroma", ""), (2.0, "pale", "pale (lighter than the substrate, hardly coloured)")):
            if add_colour_leaves(colour, measured.leaf, box, opening_px=colour_opening_px, look=look):
                coloured = {**_remeasured(measured, view_bgr, box, features, mm_per_px), "colour_leaf": mark}
                if is_plant(coloured):
                    features.update(coloured)
                    if why:
                        found[index] = why
                    break
            measured.leaf.crop(measured.leaf.mask, box)[:] = before
    return found


def _remeasured(measured: _Measured, view_bgr: np.ndarray, box, features: dict[str, float], mm_per_px: float) -> dict[str, float]:
    """The cell's features from its leaf mask as it is now (the moss share is the first look's)."""
    return {**cell_features(measured.leaf, box, mm_per_px), "moss_fraction": features["moss_fraction"],
            **leaf_colour(view_bgr, measured.leaf, box)}


def _outside_shares(coverage: np.ndarray | None, boxes) -> list[float]:
    """Per cell, the share of its opening that lies outside the photograph (coverage None: the whole region is in it)."""
    if coverage is None:
        return [0.0] * len(boxes)
    return [1.0 - float(np.count_nonzero(coverage[y0:y1, x0:x1])) / max(1, (x1 - x0) * (y1 - y0)) for x0, y0, x1, y1 in boxes]


def _doubt_cells_outside(finals: list[Verdict], outside: list[float], doubt_confidence: float) -> list[Verdict]:
    """A cell partly outside the picture keeps the class of what shows, unsure, saying why (whatever the evidence rule)."""
    out = []
    for final, share in zip(finals, outside, strict=True):
        if share > OUTSIDE_SHARE_MAX:
            why = f"{share:.0%} of the cell lies outside the picture"
            final = replace(final, confidence=min(final.confidence, doubt_confidence),
                            doubt=f"{why}; {final.doubt}" if final.doubt else why)
        out.append(final)
    return out


def _cells(spec: TraySpec, boxes, crops, features, finals: list[Verdict], centres, outside: list[float]) -> list[CellAnalysis]:
    return [
        CellAnalysis(
            row=index // spec.cols + 1, col=index % spec.cols + 1, index=index, box_px=boxes[index], image=crops[index],
            features=features[index], cls=final.cls, confidence=float(final.confidence),
            probabilities={k: float(v) for k, v in final.probabilities.items()}, centre_px=tuple(centres[index]),
            doubt=final.doubt, overruled=final.overruled, outside_share=outside[index],
        )
        for index, final in enumerate(finals)
    ]


class _Clock:
    def __init__(self) -> None:
        self.started = self.last = time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = (now - self.last) * 1000
        self.laps["total"] = (now - self.started) * 1000
        self.last = now


def _check_cell_size(spec: TraySpec, px_per_mm: float, source: str) -> None:
    smallest = min(spec.cell_top_x_mm, spec.cell_top_y_mm) * px_per_mm
    if smallest < MIN_CELL_PX:
        raise ImageError(
            f"{source}: the tray's cells would be {smallest:.0f} px across in this image; "
            f"at least {MIN_CELL_PX} px are needed (a larger image, or a tray with fewer cells)"
        )


def _grid_from_centres(spec: TraySpec, px_per_mm: float, centres: np.ndarray, contrast: float) -> CellGrid:
    half_x, half_y = spec.cell_top_x_mm * px_per_mm / 2, spec.cell_top_y_mm * px_per_mm / 2
    boxes = np.column_stack((centres[:, 0] - half_x, centres[:, 1] - half_y, centres[:, 0] + half_x, centres[:, 1] + half_y))
    return CellGrid(boxes, nominal_boxes(spec, px_per_mm), contrast)


# the least of a cell kept inside the view, px: a CNN input needs two a side
_MIN_CELL_PX = 2


def _reach_past_region_px(grid: CellGrid, spec: TraySpec, px_per_mm: float) -> int:
    """How far (whole view px, 0 if not at all) the fitted cells reach past the region: the top view is widened by that
    much, so a cell the fit found half outside a box drawn tight round the tray is seen whole, not cut at the box's
    edge (where the CNN saw half a seedling and called it weak, sure of it: rendered, bench labelled_boxes at 0.5
    pitch, 4 healthy edge cells called weak at p 0.61-0.90 on trays not held). Beyond the picture, the view's coverage
    marks it, and such a cell is unsure (OUTSIDE_SHARE_MAX)."""
    width, height = view_size_px(spec, px_per_mm)
    boxes = grid.boxes_px
    if len(boxes) == 0:
        return 0
    reach = max(0.0, -boxes[:, 0].min(), -boxes[:, 1].min(), boxes[:, 2].max() - width, boxes[:, 3].max() - height)
    return int(np.ceil(reach))


def _integer_boxes(grid: CellGrid, shape: tuple[int, ...]) -> np.ndarray:
    """The cells' boxes in whole pixels, each at least _MIN_CELL_PX inside the view. The view reaches every fitted cell
    (_reach_past_region_px), so this only mends rounding; before it did, a fit that moved a cell past the region's edge
    (a labelled box half a pitch tight, the grid a pitch out) left it no pixels, and the CNN refused the whole set of
    photographs."""
    height, width = shape[:2]
    boxes = np.rint(grid.boxes_px).astype(int)
    boxes[:, 0] = np.clip(boxes[:, 0], 0, width - _MIN_CELL_PX)
    boxes[:, 1] = np.clip(boxes[:, 1], 0, height - _MIN_CELL_PX)
    boxes[:, 2] = np.clip(boxes[:, 2], boxes[:, 0] + _MIN_CELL_PX, width)
    boxes[:, 3] = np.clip(boxes[:, 3], boxes[:, 1] + _MIN_CELL_PX, height)
    return boxes


def _crop(image: np.ndarray, box: tuple[int, int, int, int], margin_pct: float) -> np.ndarray:
    x0, y0, x1, y1 = (int(v) for v in box)
    dx, dy = round((x1 - x0) * margin_pct / 100), round((y1 - y0) * margin_pct / 100)
    height, width = image.shape[:2]
    x0, x1 = max(0, x0 - dx), min(width, x1 + dx)
    y0, y1 = max(0, y0 - dy), min(height, y1 + dy)
    if x1 <= x0 or y1 <= y0:
        x0, y0, x1, y1 = (int(v) for v in box)
    return image[y0:y1, x0:x1]


_LOADED: dict[str, object] = {}


def cnn_classifier(cnn, config: ClassifierConfig):
    """The CNN to use: the one given, or the checkpoint at config.model_path (loaded once)."""
    if cnn is not None:
        return cnn
    try:
        from classifier.cnn.inference import CellClassifier
    except ImportError as exc:
        raise MethodUnavailable(
            f"cnn method not available: classifier.cnn.inference cannot be imported ({exc}); use the threshold method"
        ) from None
    path = Path(config.model_path)
    if not path.is_absolute():
        package_root = Path(__file__).resolve().parents[1]
        path = path if path.exists() else package_root / path
    if not path.exists():
        raise MethodUnavailable(
            f"cnn method not available: no checkpoint at {path} (train one with `cullreplant train`, "
            "set classifier.model_path, or use the threshold method)"
        )
    key = str(path.resolve())
    if key not in _LOADED:
        _LOADED[key] = CellClassifier.load(path)
    return _LOADED[key]
