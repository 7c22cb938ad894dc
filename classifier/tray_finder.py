"""Finding the tray in a photograph (`roi="auto"`).

Two steps, because an outline alone is not good enough on every tray:

1. outline: the tray is what differs from the background, which the image border shows (the
   tray fills the middle of the view and is cut by the border by a few per cent at most).
   Pixels far from the border's colour and texture statistics, closed over a fraction of a
   pitch, give the tray's blob; its convex hull reduced to four corners is a first region.
   A black tray on a black belt may lose its rim this way, which is why step 2 exists.
2. grid: the first region is warped to a small top view and the cell grid is fitted to the
   tray walls there (`classifier.grid`, which corrects shifts up to almost half a pitch and
   stretches of several per cent); a homography from the fitted cell centres (in mm, by the
   spec) to the image gives the tray's outer corners, wherever its rim and border are, and
   even where the tray runs past the image border.
"""

from __future__ import annotations

import cv2
import numpy as np

from classifier.errors import RoiError
from classifier.grid import fit_grid
from classifier.roi import corner_problem, rectify
from core.tray import TraySpec

_WORK_LONG_SIDE_PX = 512
_GRID_PITCH_PX = 40.0
_MIN_TRAY_SHARE = 0.12  # of the image area
_MIN_GRID_CONTRAST = 0.8


def find_tray(image_bgr: np.ndarray, spec: TraySpec, *, source: str = "image") -> np.ndarray:
    """Outer corners TL, TR, BR, BL of the tray in image px (may lie outside the image)."""
    outline = outline_corners(image_bgr, spec, source=source)
    return grid_corners(image_bgr, spec, outline, source=source)


def outline_corners(image_bgr: np.ndarray, spec: TraySpec, *, source: str = "image") -> np.ndarray:
    """First region: four corners of the blob that differs from the background."""
    height, width = image_bgr.shape[:2]
    scale = min(1.0, _WORK_LONG_SIDE_PX / max(height, width))
    small = cv2.resize(image_bgr, (max(8, round(width * scale)), max(8, round(height * scale))), interpolation=cv2.INTER_AREA)
    distance = _distance_from_border(small)
    level, _ = cv2.threshold(np.clip(distance * 32, 0, 255).astype(np.uint8), 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    foreground = (distance * 32 >= max(level, 3.0 * 32)).astype(np.uint8)
    pitch_px = min(spec.pitch_x_mm, spec.pitch_y_mm) / max(spec.outer_x_mm / small.shape[1], spec.outer_y_mm / small.shape[0])
    close = max(3, int(0.6 * pitch_px) | 1)
    foreground = cv2.morphologyEx(foreground, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (close, close)))
    foreground = cv2.morphologyEx(foreground, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
    contours, _ = cv2.findContours(foreground, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        raise RoiError(f"{source}: no tray found (nothing stands out from the background)")
    blob = max(contours, key=cv2.contourArea)
    hull = cv2.convexHull(blob)
    image_area = small.shape[0] * small.shape[1]
    if cv2.contourArea(hull) < _MIN_TRAY_SHARE * image_area:
        raise RoiError(f"{source}: no tray found (the largest object covers {cv2.contourArea(hull) / image_area:.0%} of the image)")
    corners = _four_corners(hull) / scale
    problem = corner_problem(corners)
    if problem:
        raise RoiError(f"{source}: no tray found (outline: {problem})")
    return corners


def grid_corners(image_bgr: np.ndarray, spec: TraySpec, outline: np.ndarray, *, source: str = "image") -> np.ndarray:
    """The tray's outer corners from the cell grid fitted inside the first region."""
    px_per_mm = _GRID_PITCH_PX / min(spec.pitch_x_mm, spec.pitch_y_mm)
    view = rectify(image_bgr, outline, spec, px_per_mm)
    grid = fit_grid(view.image, spec, px_per_mm, coverage=view.coverage, max_shift_pitch=0.45)
    if grid.contrast < _MIN_GRID_CONTRAST:
        raise RoiError(
            f"{source}: no {spec.rows}x{spec.cols} tray found (wall contrast {grid.contrast:.2f} where the tray seemed to be)"
        )
    nominal = np.array([spec.centre_mm(c.row, c.col) for c in spec.cells()], dtype=np.float64) * px_per_mm
    found = grid.centres_px
    outer = np.array([[0, 0], [spec.outer_x_mm, 0], [spec.outer_x_mm, spec.outer_y_mm], [0, spec.outer_y_mm]]) * px_per_mm
    homography = None
    if spec.rows > 1 and spec.cols > 1:
        homography, _ = cv2.findHomography(nominal, found, cv2.RANSAC, 0.15 * _GRID_PITCH_PX)
    if homography is not None:
        moved = cv2.perspectiveTransform(outer.reshape(-1, 1, 2), homography).reshape(-1, 2)
    else:
        # one row or column cannot fix a homography: a shift and stretch per axis
        moved = outer.copy()
        for axis in (0, 1):
            if np.ptp(nominal[:, axis]) > 0:
                slope, intercept = np.polyfit(nominal[:, axis], found[:, axis], 1)
            else:
                slope, intercept = 1.0, float(np.mean(found[:, axis] - nominal[:, axis]))
            moved[:, axis] = intercept + slope * outer[:, axis]
    corners = view.to_source(moved)
    problem = corner_problem(corners)
    if problem:
        raise RoiError(f"{source}: no tray found (grid: {problem})")
    return corners


def _distance_from_border(small_bgr: np.ndarray) -> np.ndarray:
    """Per pixel: how far its colour and texture lie from what the image border shows (robust z)."""
    blurred = cv2.GaussianBlur(small_bgr, (3, 3), 0)
    lab = cv2.cvtColor(blurred, cv2.COLOR_BGR2LAB).astype(np.float32)
    lightness = lab[..., 0]
    mean = cv2.blur(lightness, (7, 7))
    texture = np.sqrt(np.maximum(cv2.blur(lightness * lightness, (7, 7)) - mean * mean, 0.0))
    features = np.dstack((lab, texture))
    height, width = lightness.shape
    frame = max(2, round(0.02 * min(height, width)))
    border = np.zeros((height, width), dtype=bool)
    border[:frame], border[-frame:], border[:, :frame], border[:, -frame:] = True, True, True, True
    samples = features[border]
    median = np.median(samples, axis=0)
    spread = 1.4826 * np.median(np.abs(samples - median), axis=0)
    spread = np.maximum(spread, np.array([3.0, 2.0, 2.0, 1.5], dtype=np.float32))
    z = (features - median) / spread
    return np.sqrt((z * z).sum(axis=2))


def _four_corners(hull: np.ndarray) -> np.ndarray:
    """TL, TR, BR, BL of a convex hull: the four-vertex polygon closest to it."""
    points = hull.reshape(-1, 2).astype(np.float32)
    perimeter = cv2.arcLength(points, True)
    quad = None
    for fraction in (0.01, 0.02, 0.03, 0.05, 0.08):
        approx = cv2.approxPolyDP(points, fraction * perimeter, True).reshape(-1, 2)
        if len(approx) == 4:
            quad = approx.astype(np.float64)
            break
        if len(approx) < 4:
            break
    if quad is None:
        quad = cv2.boxPoints(cv2.minAreaRect(points)).astype(np.float64)
    return _order_corners(quad)


def _order_corners(quad: np.ndarray) -> np.ndarray:
    """TL, TR, BR, BL by position (the tray is landscape and turned by well under 45 degrees)."""
    centre = quad.mean(axis=0)
    angles = np.arctan2(quad[:, 1] - centre[1], quad[:, 0] - centre[0])
    ordered = quad[np.argsort(angles)]  # from -pi: TL, TR, BR, BL when y points down
    start = int(np.argmin(ordered.sum(axis=1)))
    return np.roll(ordered, -start, axis=0)
