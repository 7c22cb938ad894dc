"""Tray image -> rectified tray -> cells -> leaf features -> classes: the one entry point.

The host's camera loop, the dashboard's algorithm and picture tests, `cullreplant classify`
and the CNN data-set builder all call `analyse_tray`, so they see the same region, the same
cells and the same features (IEEE Access 2023: region of interest, split into cells, each
cell then resized for the CNN; AgriEngineering 2024 and Agronomy 2022: leaf area by excess
green, Otsu and opening, judged against a standard).
"""

from __future__ import annotations

import ctypes
import functools
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from classifier.errors import ImageError, MethodUnavailable, RoiError
from classifier.features import add_pale_leaves, cell_features, leaf_mask, moss_fractions, opening_kernel_px
from classifier.grid import CellGrid, fit_grid, nominal_boxes, work_px_per_mm
from classifier.images import check_image
from classifier.review import NO_REVIEW, TrayReview
from classifier.roi import SourceImage, choose_px_per_mm, full_corners, parse_roi, rectify, view_homography
from classifier.threshold import ThresholdStandard
from core.config import ClassifierConfig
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
    homography: np.ndarray = field(default=None, repr=False)  # 3x3 source px -> rectified px
    leaf_threshold: float = 0.0  # the ExG level used for leaf pixels
    grid_contrast: float = 0.0  # wall evidence of the fitted grid
    standard_mm2: tuple[float, float] = (0.0, 0.0)  # threshold method: (weak, healthy) standards in force
    grid_mode: str = "fitted"  # "fitted" (walls found) or "nominal" (the region's even grid taken on trust)
    grid_reason: str = ""  # why the grid is nominal
    review: TrayReview = NO_REVIEW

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
                "mm_per_px": round(self.mm_per_px, 5),
                "rectified_px": [int(self.rectified.shape[1]), int(self.rectified.shape[0])],
                "method": self.method,
                "leaf_exg_threshold": round(self.leaf_threshold, 1),
                "grid_contrast": round(self.grid_contrast, 2),
                "standard_mm2": {"weak": round(self.standard_mm2[0], 1), "healthy": round(self.standard_mm2[1], 1)},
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
    source: how the image is named in errors (a path, a camera URL)."""
    config = config or ClassifierConfig()
    _keep_freed_image_memory()
    if method not in METHODS:
        raise MethodUnavailable(f"method {method!r} unknown; choose one of {', '.join(METHODS)}")
    classifier = _cnn_classifier(cnn, config) if method == "cnn" else None
    clock = _Clock()
    image = check_image(image_bgr, source)
    photo = SourceImage(image)
    request = parse_roi(roi)
    location = None
    if request.mode == "auto":
        from classifier.tray_finder import GOOD_LOCK, locate_tray

        location = locate_tray(photo, spec, source=source)
        corners = location.corners_px
    elif request.mode == "full":
        corners = full_corners(image)
    else:
        corners = request.corners
    px_per_mm = choose_px_per_mm(corners, spec, config.rectified_px_per_mm)
    _check_cell_size(spec, px_per_mm, source)
    clock.lap("region")

    view = rectify(image, corners, spec, px_per_mm)
    work_scale = work_px_per_mm(spec)
    if location is not None and config.grid_refine_pitch > 0 and location.contrast >= GOOD_LOCK:
        # the tray finder fitted the grid clearly already: its cells, seen from the final top
        # view, and its own small view for the moss share (no second small warp)
        to_work = view_homography(photo, corners, spec, work_scale)
        clock.lap("warp")
        work_grid = _grid_from_centres(spec, work_scale, cv2.perspectiveTransform(
            location.centres_px.reshape(-1, 1, 2), to_work).reshape(-1, 2), location.contrast)
        small_view, small_boxes = location.view.image, location.view_boxes_px
    else:
        work = rectify(photo, corners, spec, work_scale, coverage=True)
        clock.lap("warp")
        work_grid = fit_grid(work.image, spec, work_scale, coverage=work.coverage, max_shift_pitch=config.grid_refine_pitch)
        small_view, small_boxes = work.image, work_grid.boxes_px
    if work_grid.contrast < config.min_grid_contrast:
        raise RoiError(
            f"{source}: no {spec.rows}x{spec.cols} tray grid in the region {request.text()} "
            f"(wall contrast {work_grid.contrast:.2f} < {config.min_grid_contrast:g}); check the tray spec and the roi"
        )
    grid = work_grid.scaled(px_per_mm / work_scale)
    boxes = _integer_boxes(grid, view.image.shape)
    clock.lap("split")

    mm_per_px = 1.0 / px_per_mm
    region = (int(boxes[:, 0].min()), int(boxes[:, 1].min()), int(boxes[:, 2].max()), int(boxes[:, 3].max()))
    leaf = leaf_mask(view.image, px_per_mm=px_per_mm, leaf_exg_min=config.leaf_exg_min, opening_mm=config.opening_mm, region=region)
    standard = ThresholdStandard.from_config(config, spec.cell_top_x_mm * spec.cell_top_y_mm)
    box_list = [tuple(box) for box in boxes.tolist()]
    features = [cell_features(leaf, box, mm_per_px) for box in box_list]
    if config.pale_leaf_level < 1:
        opening_px = opening_kernel_px(px_per_mm, config.opening_mm)
        level = max(config.leaf_exg_min, config.pale_leaf_level * leaf.otsu)
        for index, box in enumerate(box_list):
            if features[index]["leaf_area_mm2"] < standard.healthy_mm2 and add_pale_leaves(
                view.image, leaf, box, opening_px=opening_px, level=level, green_min=config.pale_leaf_green_min,
                min_area_px=config.pale_leaf_min_mm2 * px_per_mm**2, grow=features[index]["leaf_area_mm2"] < 4 * standard.weak_mm2,
            ):
                features[index] = cell_features(leaf, box, mm_per_px)
    moss = moss_fractions(small_view, small_boxes, leaf.threshold, config.moss_green_min)
    for values, fraction in zip(features, moss.tolist(), strict=True):
        values["moss_fraction"] = fraction
    clock.lap("features")

    crops = [_crop(view.image, box, config.cell_margin_pct) for box in box_list]
    if classifier is None:
        verdicts = [standard.classify(f["leaf_area_mm2"]) for f in features]
    else:
        verdicts = [(cls, max(probs.values()), probs) for cls, probs in classifier.predict(crops)]
    centres = view.to_source(grid.centres_px).tolist()
    cells = [
        CellAnalysis(
            row=index // spec.cols + 1,
            col=index % spec.cols + 1,
            index=index,
            box_px=box_list[index],
            image=crops[index],
            features=features[index],
            cls=cls,
            confidence=float(confidence),
            probabilities={k: float(v) for k, v in probabilities.items()},
            centre_px=tuple(centres[index]),
        )
        for index, (cls, confidence, probabilities) in enumerate(verdicts)
    ]
    clock.lap("classes")
    return TrayAnalysis(
        spec=spec,
        roi_corners_px=np.asarray(corners, dtype=np.float64),
        rectified=view.image,
        mm_per_px=mm_per_px,
        cells=cells,
        timing_ms=clock.laps,
        method=method,
        roi_mode=request.mode if request.mode != "corners" else "manual",
        homography=view.homography,
        leaf_threshold=leaf.threshold,
        grid_contrast=grid.contrast,
        standard_mm2=(standard.weak_mm2, standard.healthy_mm2),
    )


@functools.cache
def _keep_freed_image_memory() -> None:
    """Once per process, on glibc: keep freed image buffers for the next tray.

    A tray's analysis allocates and frees some 15-30 MB of images. glibc's adaptive defaults
    often hand that memory back to the OS after a tray, and the next tray faults it in again
    page by page: 10-18 ms of system time per tray on the bench machine, a tenth of the budget.
    With buffers under 32 MB taken from the heap and up to 64 MB of freed heap kept, they are
    reused instead. Other C libraries manage their heaps their own way: nothing is done there."""
    if platform.libc_ver()[0] != "glibc":
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(_M_MMAP_THRESHOLD, 32 << 20)
        libc.mallopt(_M_TRIM_THRESHOLD, 64 << 20)
    except (OSError, AttributeError):
        pass


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)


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


def _integer_boxes(grid: CellGrid, shape: tuple[int, ...]) -> np.ndarray:
    height, width = shape[:2]
    boxes = np.rint(grid.boxes_px).astype(int)
    boxes[:, [0, 2]] = np.clip(boxes[:, [0, 2]], 0, width)
    boxes[:, [1, 3]] = np.clip(boxes[:, [1, 3]], 0, height)
    boxes[:, 2] = np.maximum(boxes[:, 2], boxes[:, 0] + 1)
    boxes[:, 3] = np.maximum(boxes[:, 3], boxes[:, 1] + 1)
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


def _cnn_classifier(cnn, config: ClassifierConfig):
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
