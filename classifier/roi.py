"""The tray region: how the operator names it, and the perspective warp to a top view.

Modes (the `camera.roi` option, `--roi` of `cullreplant classify`):
- `auto`: the tray is found in the image (`classifier.tray_finder`);
- `full`: the image already is the rectified tray, edge to edge;
- `x0,y0,x1,y1`: an axis-aligned box around the tray's outer edge;
- `x,y,x,y,x,y,x,y`: the four outer corners TL, TR, BR, BL (e.g. from a calibration), in any
  perspective; corners may lie outside the image when the tray is cut by its border.

The region is always the tray's outer outline (the spec's outer_x_mm x outer_y_mm); a spec
with rim_mm = 0 makes it the outline of the cell grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from classifier.errors import RoiError
from core.tray import TraySpec

MODES = ("auto", "full")
MAX_RECTIFIED_SIDE_PX = 6000
_SHRINK_REUSE = 0.05  # relative difference of shrink factors that share one copy


@dataclass(frozen=True)
class RoiRequest:
    mode: str  # "auto", "full" or "corners"
    corners: np.ndarray | None = None  # (4, 2) float: TL, TR, BR, BL in image px
    box: bool = False  # given as an upright box x0,y0,x1,y1 (a tray turned inside it is searched for)

    def text(self) -> str:
        if self.corners is None:
            return self.mode
        return ",".join(f"{v:g}" for v in self.corners.ravel())


def parse_roi(value) -> RoiRequest:
    """A RoiRequest from text ('auto', 'full', 'x0,y0,x1,y1', eight numbers), 4 or 8 numbers, or a 4x2 array."""
    if isinstance(value, RoiRequest):
        return value
    if isinstance(value, str):
        text = value.strip().lower()
        if text in MODES:
            return RoiRequest(text)
        try:
            numbers = [float(part) for part in text.replace(";", ",").replace(" ", ",").split(",") if part]
        except ValueError:
            raise RoiError(f"roi {value!r}: expected auto, full, x0,y0,x1,y1 or x,y,x,y,x,y,x,y (TL TR BR BL)") from None
    else:
        try:
            numbers = [float(v) for v in np.asarray(value, dtype=float).ravel()]
        except (TypeError, ValueError):
            raise RoiError(f"roi {value!r}: expected 4 or 8 numbers") from None
    if not all(np.isfinite(numbers)):
        raise RoiError(f"roi {value!r}: numbers must be finite")
    if len(numbers) == 4:
        x0, y0, x1, y1 = numbers
        if x1 <= x0 or y1 <= y0:
            raise RoiError(f"roi {value!r}: box x0,y0,x1,y1 needs x1 > x0 and y1 > y0")
        return RoiRequest("corners", np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64), box=True)
    if len(numbers) == 8:
        corners = np.array(numbers, dtype=np.float64).reshape(4, 2)
        problem = corner_problem(corners)
        if problem:
            raise RoiError(f"roi {value!r}: {problem}")
        return RoiRequest("corners", corners)
    raise RoiError(f"roi {value!r}: expected auto, full, 4 numbers (x0,y0,x1,y1) or 8 (TL TR BR BL corners), got {len(numbers)}")


def mean_sides_px(corners) -> tuple[float, float]:
    """(across, along): the mean lengths of the top and bottom sides and of the left and right ones of four corners
    TL TR BR BL (a tray turned or seen at a slant)."""
    tl, tr, br, bl = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    return (float(np.linalg.norm(tr - tl) + np.linalg.norm(br - bl)) / 2,
            float(np.linalg.norm(bl - tl) + np.linalg.norm(br - tr)) / 2)


def corner_problem(corners: np.ndarray) -> str | None:
    """Why four corners cannot be a tray seen from above (None if they can)."""
    # image y points down: TL -> TR -> BR -> BL turns clockwise on screen, i.e. every cross product > 0
    turns = []
    for i in range(4):
        (ax, ay), (bx, by), (cx, cy) = corners[i], corners[(i + 1) % 4], corners[(i + 2) % 4]
        turns.append(float((bx - ax) * (cy - by) - (by - ay) * (cx - bx)))
    if all(t < 0 for t in turns):
        return "corners go anticlockwise; give them as TL, TR, BR, BL"
    if not all(t > 0 for t in turns):
        return "corners do not form a convex quadrilateral in the order TL, TR, BR, BL"
    if cv2.contourArea(corners.astype(np.float32)) < 16:
        return "the quadrilateral is too small"
    return None


def full_corners(image: np.ndarray) -> np.ndarray:
    height, width = image.shape[:2]
    return np.array([[0, 0], [width, 0], [width, height], [0, height]], dtype=np.float64)


def choose_px_per_mm(corners: np.ndarray, spec: TraySpec, requested: float = 0.0) -> float:
    """The requested scale, or (0) the photograph's own: the longer of each pair of opposite sides
    over its length in mm, so the warp never throws resolution away, capped at MAX_RECTIFIED_SIDE_PX."""
    if requested > 0:
        scale = requested
    else:
        top, right, bottom, left = (float(np.linalg.norm(corners[(i + 1) % 4] - corners[i])) for i in range(4))
        scale = max(max(top, bottom) / spec.outer_x_mm, max(left, right) / spec.outer_y_mm)
    return min(scale, MAX_RECTIFIED_SIDE_PX / max(spec.outer_x_mm, spec.outer_y_mm))


class SourceImage:
    """A photograph with shrunk copies made once, for the small top views of the tray finder
    and the grid fit (warping a shrunk copy is far cheaper than shrinking a full-size view)."""

    def __init__(self, image: np.ndarray):
        self.image = image
        self._shrunk: dict[float, np.ndarray] = {}

    def shrunk(self, factor: float) -> tuple[np.ndarray, float]:
        """(copy, factor actually used); factors near 1 give the photograph itself, and a copy
        already made within 5 % of `factor` serves again (the tray finder's grid lock and the
        pipeline's top view ask for nearly the same one: a resize of the photograph saved)."""
        if factor >= 0.75:
            return self.image, 1.0
        near = [k for k in self._shrunk if abs(k / factor - 1) <= _SHRINK_REUSE]
        key = min(near, key=lambda k: abs(k / factor - 1)) if near else round(factor, 2)
        if key not in self._shrunk:
            height, width = self.image.shape[:2]
            size = (max(8, round(width * key)), max(8, round(height * key)))
            self._shrunk[key] = cv2.resize(self.image, size, interpolation=cv2.INTER_LINEAR)
        copy = self._shrunk[key]
        return copy, copy.shape[1] / self.image.shape[1]


@dataclass(frozen=True)
class Rectified:
    image: np.ndarray  # BGR top view, outer_x_mm x outer_y_mm at px_per_mm
    homography: np.ndarray  # 3x3, source image px -> rectified px
    px_per_mm: float
    coverage: np.ndarray | None  # uint8 255 where the view lies inside the photograph; None = everywhere

    def to_source(self, points_px: np.ndarray) -> np.ndarray:
        """Rectified px -> source image px."""
        return _transformed(points_px, np.linalg.inv(self.homography))

    def from_source(self, points_px: np.ndarray) -> np.ndarray:
        """Source image px -> rectified px."""
        return _transformed(points_px, self.homography)


def _transformed(points_px: np.ndarray, homography: np.ndarray) -> np.ndarray:
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 1, 2)
    return cv2.perspectiveTransform(pts, homography).reshape(-1, 2)


def rectify(source: np.ndarray | SourceImage, corners: np.ndarray, spec: TraySpec, px_per_mm: float, *, coverage: bool = False,
            pad_px: int = 0) -> Rectified:
    """Warp the tray to a top view. Given a SourceImage and a scale well below the photograph's,
    the warp starts from a shrunk copy. Parts of the tray beyond the image border come out
    black; with `coverage` they are marked, so they are not read as walls or empty substrate.
    `pad_px`: the view reaches that far past the region on every side (the region's own pixels
    land `pad_px` further right and down)."""
    image, homography, factor, size = _plan(source, corners, spec, px_per_mm, pad_px)
    top_view = cv2.warpPerspective(image, homography, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    covered = None
    img_h, img_w = image.shape[:2]
    width, height = size
    seen = _transformed(np.array([[0, 0], [width, 0], [width, height], [0, height]], np.float64), np.linalg.inv(homography))
    inside = (seen[:, 0] >= -0.5) & (seen[:, 0] <= img_w + 0.5)
    inside &= (seen[:, 1] >= -0.5) & (seen[:, 1] <= img_h + 0.5)
    if coverage and not inside.all():
        ones = np.full((img_h, img_w), 255, dtype=np.uint8)
        covered = cv2.warpPerspective(ones, homography, size, flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)
    return Rectified(top_view, _to_view(homography, factor), px_per_mm, covered)


def view_homography(source: np.ndarray | SourceImage, corners: np.ndarray, spec: TraySpec, px_per_mm: float) -> np.ndarray:
    """The 3x3 source px -> view px map of `rectify` with these arguments, without the warp."""
    _, homography, factor, _ = _plan(source, corners, spec, px_per_mm)
    return _to_view(homography, factor)


def view_size_px(spec: TraySpec, px_per_mm: float) -> tuple[int, int]:
    """Width and height of the top view of the tray's region at `px_per_mm` (without a pad)."""
    return max(1, round(spec.outer_x_mm * px_per_mm)), max(1, round(spec.outer_y_mm * px_per_mm))


def _plan(source: np.ndarray | SourceImage, corners: np.ndarray, spec: TraySpec, px_per_mm: float, pad_px: int = 0):
    """(image to warp, its homography to the view, its scale, view size)."""
    image = source.image if isinstance(source, SourceImage) else source
    width, height = view_size_px(spec, px_per_mm)
    target = np.array([[0, 0], [width, 0], [width, height], [0, height]], dtype=np.float32) + np.float32(pad_px)
    factor = 1.0
    if isinstance(source, SourceImage):
        image, factor = source.shrunk(2.0 * px_per_mm / choose_px_per_mm(corners, spec))
    small_corners = (corners * factor).astype(np.float32)
    size = (width + 2 * pad_px, height + 2 * pad_px)
    return image, cv2.getPerspectiveTransform(small_corners, target), factor, size


def _to_view(homography: np.ndarray, factor: float) -> np.ndarray:
    return homography.astype(np.float64) @ np.diag([factor, factor, 1.0])
