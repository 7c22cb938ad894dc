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

from dataclasses import dataclass, field

import cv2
import numpy as np

from classifier.errors import RoiError
from classifier.grid import fit_grid, work_px_per_mm
from classifier.roi import Rectified, SourceImage, corner_problem, rectify
from core.tray import TraySpec

_WORK_LONG_SIDE_PX = 512
_MIN_TRAY_SHARE = 0.12  # of the image area
_MIN_DISTANCE = 6.0  # robust z from the background below which a pixel is background whatever Otsu says
_MIN_GRID_CONTRAST = 0.8
# (margin of the view around the first region as a share of the tray, shift in pitches, stretch)
_LOCK_ATTEMPTS = ((0.0, 0.45, 0.08), (0.1, 0.8, 0.15))
GOOD_LOCK = 3.0  # wall contrast of a clear fit


@dataclass(frozen=True)
class TrayLocation:
    corners_px: np.ndarray  # (4, 2) outer TL, TR, BR, BL in image px (may lie outside the image)
    centres_px: np.ndarray  # (cells, 2) the fitted cell centres in image px, row-major
    contrast: float  # wall evidence of the fit
    view: Rectified | None = field(default=None, repr=False)  # the small top view the grid was fitted in
    view_boxes_px: np.ndarray | None = field(default=None, repr=False)  # (cells, 4) the fitted cell openings in `view`
    # the share of the object found (the first step's blob) that lies outside the tray fitted in it: more than a few per
    # cent is another tray beside it, or a tray spec that is not this tray's (classifier.review)
    blob_outside_share: float = 0.0


def find_tray(image: np.ndarray | SourceImage, spec: TraySpec, *, source: str = "image") -> np.ndarray:
    """Outer corners TL, TR, BR, BL of the tray in image px (may lie outside the image)."""
    return locate_tray(image, spec, source=source).corners_px


def locate_tray(image: np.ndarray | SourceImage, spec: TraySpec, *, source: str = "image") -> TrayLocation:
    """The tray's corners and its fitted cell centres (the pipeline reuses them instead of fitting again)."""
    photo = image if isinstance(image, SourceImage) else SourceImage(image)
    corners, blob_mask, scale = _outline(photo, spec, source=source)
    return grid_corners(photo, spec, corners, source=source, tray_mask=(blob_mask, scale))


def outline_corners(photo: SourceImage, spec: TraySpec, *, source: str = "image") -> np.ndarray:
    """First region: four corners of the blob that differs from the background."""
    return _outline(photo, spec, source=source)[0]


def _outline(photo: SourceImage, spec: TraySpec, *, source: str) -> tuple[np.ndarray, np.ndarray, float]:
    """(corners in image px, the blob as a filled uint8 mask at the working scale, that scale)."""
    height, width = photo.image.shape[:2]
    base, _ = photo.shrunk(min(1.0, 2 * _WORK_LONG_SIDE_PX / max(height, width)))
    scale = min(1.0, _WORK_LONG_SIDE_PX / max(height, width))
    small = cv2.resize(base, (max(8, round(width * scale)), max(8, round(height * scale))), interpolation=cv2.INTER_AREA)
    distance = _distance_from_border(small)
    level, _ = cv2.threshold(np.clip(distance * 32, 0, 255).astype(np.uint8), 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    foreground = (distance * 32 >= max(level, _MIN_DISTANCE * 32)).astype(np.uint8)
    pitch_px = min(spec.pitch_x_mm, spec.pitch_y_mm) / max(spec.outer_x_mm / small.shape[1], spec.outer_y_mm / small.shape[0])
    close = max(3, int(0.6 * pitch_px) | 1)
    # closed inside a frame of background, or the closing would glue the tray to a near border;
    # then opened, which cuts off belt streaks and shadows that touch the tray
    padded = cv2.copyMakeBorder(foreground, close, close, close, close, cv2.BORDER_CONSTANT, value=0)
    padded = cv2.morphologyEx(padded, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (close, close)))
    foreground = padded[close:-close, close:-close]
    opening = max(5, int(0.35 * pitch_px) | 1)
    foreground = cv2.morphologyEx(foreground, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (opening, opening)))
    contours, _ = cv2.findContours(foreground, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise RoiError(f"{source}: no {spec.rows}x{spec.cols} tray found (nothing stands out from the background)")
    blob = max(contours, key=cv2.contourArea)
    hull = cv2.convexHull(blob)
    image_area = small.shape[0] * small.shape[1]
    if cv2.contourArea(hull) < _MIN_TRAY_SHARE * image_area:
        raise RoiError(
            f"{source}: no {spec.rows}x{spec.cols} tray found (the largest object covers {cv2.contourArea(hull) / image_area:.0%} of the image)"
        )
    corners = _four_corners(blob, small.shape) / scale
    problem = corner_problem(corners)
    if problem:
        raise RoiError(f"{source}: no {spec.rows}x{spec.cols} tray found (outline: {problem})")
    blob_mask = np.zeros(foreground.shape, dtype=np.uint8)
    cv2.drawContours(blob_mask, [blob], -1, 1, thickness=-1)
    return corners, blob_mask, scale


def grid_corners(
    photo: SourceImage, spec: TraySpec, outline: np.ndarray, *, source: str = "image", tray_mask: tuple[np.ndarray, float] | None = None
) -> TrayLocation:
    """The tray's outer corners (and cell centres) from the cell grid fitted inside the first region.

    Where the grid is not clearly found inside the region, a wider view is tried, with a margin
    around the region, the grid free to move by most of a pitch and to stretch by 15 %: a region
    that lost a foam rim to a white belt, or took in a shadow, is still found by its walls. The
    narrow fit comes first because the wide one can mistake a textured belt for a row of cells;
    `tray_mask` (the first step's blob and its scale) marks what is surely not tray, which reads
    as wall, so that no row of cells is placed on the belt."""
    px_per_mm = work_px_per_mm(spec)
    best = None
    for margin, shift, stretch in _LOCK_ATTEMPTS:
        attempt = _lock(photo, spec, outline, px_per_mm, margin, shift, stretch, tray_mask)
        if best is None or attempt[0].contrast > 1.5 * best[0].contrast:
            best = attempt
        if best[0].contrast >= GOOD_LOCK:
            break
    grid, view, origin = best
    if grid.contrast < _MIN_GRID_CONTRAST:
        raise RoiError(
            f"{source}: no {spec.rows}x{spec.cols} tray found (wall contrast {grid.contrast:.2f} where the tray seemed to be)"
        )
    outer_mm = np.array([[0, 0], [spec.outer_x_mm, 0], [spec.outer_x_mm, spec.outer_y_mm], [0, spec.outer_y_mm]], dtype=np.float64)
    nominal = spec.centres_mm() * px_per_mm + origin
    found = grid.centres_px
    outer = outer_mm * px_per_mm + origin
    homography = None
    if spec.rows > 1 and spec.cols > 1:
        homography, _ = cv2.findHomography(nominal, found, cv2.RANSAC, 0.15 * min(spec.pitch_x_mm, spec.pitch_y_mm) * px_per_mm)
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
        raise RoiError(f"{source}: no {spec.rows}x{spec.cols} tray found (grid: {problem})")
    return TrayLocation(corners, view.to_source(found), grid.contrast, view, grid.boxes_px,
                        _outside_share(tray_mask, corners) if tray_mask is not None else 0.0)


def _outside_share(tray_mask: tuple[np.ndarray, float], corners: np.ndarray) -> float:
    blob, scale = tray_mask
    inside = np.zeros_like(blob)
    cv2.fillPoly(inside, [np.round(corners * scale).astype(np.int32)], 1)
    area = int(np.count_nonzero(blob))
    return float(np.count_nonzero(blob & (1 - inside)) / area) if area else 0.0


def _lock(photo: SourceImage, spec: TraySpec, outline: np.ndarray, px_per_mm: float, margin: float, shift: float, stretch: float,
          tray_mask: tuple[np.ndarray, float] | None):
    """(grid, view, origin of the tray in the view) for one attempt of `grid_corners`."""
    margin_x, margin_y = margin * spec.outer_x_mm, margin * spec.outer_y_mm
    outer_mm = np.array([[0, 0], [spec.outer_x_mm, 0], [spec.outer_x_mm, spec.outer_y_mm], [0, spec.outer_y_mm]], dtype=np.float64)
    tray_to_image = cv2.getPerspectiveTransform(outer_mm.astype(np.float32), outline.astype(np.float32))
    wide_mm = outer_mm + np.array([[-margin_x, -margin_y], [margin_x, -margin_y], [margin_x, margin_y], [-margin_x, margin_y]])
    wide = cv2.perspectiveTransform(wide_mm.reshape(-1, 1, 2), tray_to_image).reshape(-1, 2)
    wide_spec = spec.replace(outer_x_mm=spec.outer_x_mm + 2 * margin_x, outer_y_mm=spec.outer_y_mm + 2 * margin_y)
    view = rectify(photo, wide, wide_spec, px_per_mm, coverage=True)
    origin = (margin_x * px_per_mm, margin_y * px_per_mm)
    off_tray = None
    if tray_mask is not None:
        mask, scale = tray_mask
        to_view = view.homography @ np.diag([1.0 / scale, 1.0 / scale, 1.0])
        height, width = view.image.shape[:2]
        off_tray = cv2.warpPerspective(mask, to_view, (width, height), flags=cv2.INTER_NEAREST, borderValue=0) == 0
    grid = fit_grid(view.image, spec, px_per_mm, coverage=view.coverage, max_shift_pitch=shift, max_stretch=stretch,
                    origin_px=origin, off_tray=off_tray)
    return grid, view, origin


def _distance_from_border(small_bgr: np.ndarray) -> np.ndarray:
    """Per pixel: how far its colour and texture lie from what the image border shows (robust z)."""
    blurred = cv2.GaussianBlur(small_bgr, (3, 3), 0)
    # one contiguous plane per feature (fast elementwise loops), split while still 8-bit
    planes = [plane.astype(np.float32) for plane in cv2.split(cv2.cvtColor(blurred, cv2.COLOR_BGR2LAB))]
    lightness = planes[0]
    mean = cv2.blur(lightness, (7, 7))
    planes.append(cv2.sqrt(cv2.max(cv2.blur(cv2.multiply(lightness, lightness), (7, 7)) - cv2.multiply(mean, mean), 0.0)))
    height, width = lightness.shape
    frame = max(2, round(0.02 * min(height, width)))
    # each side of the frame on its own, then the median over the sides: a side the tray runs
    # across (a cut of up to 3 %) does not move the background model
    sides = (np.s_[:frame], np.s_[-frame:], np.s_[:, :frame], np.s_[:, -frame:])
    strips = [np.stack([plane[side].ravel() for plane in planes]) for side in sides]  # per side: features x pixels
    medians = np.array([np.median(strip, axis=1) for strip in strips], dtype=np.float32)
    spreads = np.array([1.4826 * np.median(np.abs(strip - centre[:, None]), axis=1) for strip, centre in zip(strips, medians, strict=True)],
                       dtype=np.float32)
    median = np.median(medians, axis=0)
    spread = np.maximum(np.median(spreads, axis=0), np.array([4.0, 2.0, 2.0, 1.5], dtype=np.float32))
    z = [np.divide(np.subtract(plane, m, out=plane), s, out=plane) for plane, m, s in zip(planes, median, spread, strict=True)]
    # darker than the background counts a third: a shadow is the belt, darker; a black tray still
    # differs by its cells' substrate (colour, texture), and the grid lock finds its rim
    np.divide(z[0], np.float32(3.0), out=z[0], where=z[0] < 0)
    total = np.multiply(z[0], z[0], out=z[0])
    for plane in z[1:]:
        total += np.multiply(plane, plane, out=plane)
    return np.sqrt(total, out=total)


def _four_corners(contour: np.ndarray, image_shape: tuple[int, ...]) -> np.ndarray:
    """TL, TR, BR, BL of the quadrilateral whose sides are fitted to the blob's outline.

    Outline points are sorted onto the four sides of the blob's minimum-area rectangle; points
    on the image border (where the tray runs out of the picture) and near the rectangle's
    corners (rounded tray corners) are left out; each side is a RANSAC line, so a shadow or a
    streak merged into the blob is outvoted. A side with too few points stays the rectangle's."""
    points = contour.reshape(-1, 2).astype(np.float64)
    rect = _order_corners(cv2.boxPoints(cv2.minAreaRect(points.astype(np.float32))).astype(np.float64))
    height, width = image_shape[:2]
    keep = ~((points[:, 0] <= 1) | (points[:, 1] <= 1) | (points[:, 0] >= width - 2) | (points[:, 1] >= height - 2))
    across = []
    for i in range(4):
        a, b = rect[i], rect[(i + 1) % 4]
        length = max(np.linalg.norm(b - a), 1e-9)
        direction = (b - a) / length
        normal = np.array([-direction[1], direction[0]])
        along = (points - a) @ direction / length
        across.append((np.abs((points - a) @ normal), along))
    nearest = np.argmin(np.stack([d for d, _ in across]), axis=0)
    short = min(np.linalg.norm(rect[1] - rect[0]), np.linalg.norm(rect[2] - rect[1]))
    lines = []
    for i in range(4):
        distance, along = across[i]
        chosen = keep & (nearest == i) & (along > 0.08) & (along < 0.92) & (distance < 0.15 * short)
        line = _ransac_line(points[chosen]) if chosen.sum() >= 10 else None
        if line is None:
            a, b = rect[i], rect[(i + 1) % 4]
            line = (a, (b - a) / max(np.linalg.norm(b - a), 1e-9))
        lines.append(line)
    corners = [_intersect(lines[i - 1], lines[i]) for i in range(4)]
    if any(c is None for c in corners) or corner_problem(np.array(corners)):
        return rect  # the lines did not make a tray: the rectangle is a region the grid lock can still correct
    return np.array(corners)


def _ransac_line(points: np.ndarray, tolerance: float = 1.5, tries: int = 60):
    """(point, unit direction) of the line most points lie within `tolerance` of, refitted to them."""
    count = len(points)
    # deterministic: the same outline gives the same line
    pairs = np.array(_distinct_pairs(np.random.default_rng(count), count, tries))
    direction = points[pairs[:, 1]] - points[pairs[:, 0]]
    norm = np.linalg.norm(direction, axis=1)
    usable = norm >= 4
    if not usable.any():
        return None
    pairs, direction, norm = pairs[usable], direction[usable], norm[usable]
    normals = np.column_stack((-direction[:, 1], direction[:, 0])) / norm[:, None]
    # every candidate at once: distance of every point from every candidate line
    offsets = (points[None, :, :] - points[pairs[:, 0]][:, None, :]) @ normals[:, :, None]
    inliers = np.abs(offsets[..., 0]) <= tolerance
    best = inliers[int(np.argmax(inliers.sum(axis=1)))]  # the first of the most supported, as one by one
    if best.sum() < 6:
        return None
    vx, vy, x0, y0 = cv2.fitLine(points[best].astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
    return np.array([x0, y0], dtype=np.float64), np.array([vx, vy], dtype=np.float64)


def _distinct_pairs(rng: np.random.Generator, count: int, tries: int) -> list[list[int]]:
    """`[rng.choice(count, size=2, replace=False) for _ in range(tries)]`, replayed from one
    block of the generator's 32-bit words (numpy's Floyd sampling with Lemire's bounded
    integers and its shuffle of the pair), because the calls themselves cost milliseconds a
    tray; tests check it against numpy's own draws."""
    words = rng.integers(0, 1 << 32, size=3 * tries + 16, dtype=np.uint64).tolist()
    position = 0

    def bounded(top: int) -> int:  # uniform in 0..top
        nonlocal position
        if top == 0:
            return 0
        span = top + 1
        while True:
            if position == len(words):
                words.extend(rng.integers(0, 1 << 32, size=16, dtype=np.uint64).tolist())
            product = words[position] * span
            position += 1
            if (product & 0xFFFFFFFF) >= ((0xFFFFFFFF - top) % span if (product & 0xFFFFFFFF) < span else 0):
                return product >> 32

    pairs = []
    for _ in range(tries):
        first = bounded(count - 2)
        second = bounded(count - 1)
        pair = [first, second if second != first else count - 1]
        swap = bounded(1)
        pair[1], pair[swap] = pair[swap], pair[1]
        pairs.append(pair)
    return pairs


def _intersect(first, second) -> np.ndarray | None:
    (p, u), (q, v) = first, second
    matrix = np.array([[u[0], -v[0]], [u[1], -v[1]]])
    if abs(np.linalg.det(matrix)) < 1e-6:
        return None
    t, _ = np.linalg.solve(matrix, q - p)
    return p + t * u


def _order_corners(quad: np.ndarray) -> np.ndarray:
    """TL, TR, BR, BL by position (the tray is landscape and turned by well under 45 degrees)."""
    centre = quad.mean(axis=0)
    angles = np.arctan2(quad[:, 1] - centre[1], quad[:, 0] - centre[0])
    ordered = quad[np.argsort(angles)]  # from -pi: TL, TR, BR, BL when y points down
    start = int(np.argmin(ordered.sum(axis=1)))
    return np.roll(ordered, -start, axis=0)
