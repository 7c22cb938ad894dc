"""Cell boxes in the rectified tray, refined from the tray walls.

A rectified photograph is rarely on the nominal grid: the region is a little off, the tray
is bowed, a soft tray is stretched, so the cells drift by a tenth to a fifth of a pitch
across a large tray, and a box that takes in a neighbour's wall or plant misclassifies.
The walls are what every tray shows whatever its material (white foam, black plastic):
material that is not substrate, in straight bands between the cells. So:

1. wallness: per pixel, how unlike the substrate it is (Mahalanobis distance in Lab colour
   plus local texture, from substrate statistics sampled at the nominal cell centres);
   plant pixels carry no evidence either way and are left out of every mean;
2. a lattice per axis (offset and pitch) that puts wall bands where the wallness is high
   and cell openings where it is low, over the whole tray;
3. the same fit per row band (column walls) and per column band (row walls), which takes
   in rotation and bowing left over by the region;
4. a shift per cell (up to 0.1 pitch) from its own two walls on each axis, kept only where
   the walls say so.

The contrast of the final fit (walls minus openings, in substrate standard deviations) is the
grid evidence: close to zero on an image that shows no tray.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from core.tray import TraySpec

# Low-resolution working pitch: walls of 6-12 % of the pitch stay a few pixels wide.
_WORK_PITCH_PX = 48.0
_GREEN_EXG = 40.0
# Least gain in wall-minus-opening wallness (substrate standard deviations) worth moving for.
_MIN_GAIN = 0.3


@dataclass(frozen=True)
class Lattice:
    """Wall centre lines at offset + k * pitch (k = 0..n) along one axis, in rectified px."""

    offset: float
    pitch: float
    n: int

    def walls(self) -> np.ndarray:
        return self.offset + self.pitch * np.arange(self.n + 1)


@dataclass(frozen=True)
class CellGrid:
    """Where each cell's top opening lies in the rectified image (row-major)."""

    boxes_px: np.ndarray  # (cells, 4): x0, y0, x1, y1, float
    nominal_boxes_px: np.ndarray  # (cells, 4): the spec's grid before refinement
    contrast: float  # wall evidence; ~0 where no tray walls are visible

    @property
    def centres_px(self) -> np.ndarray:
        return np.column_stack(((self.boxes_px[:, 0] + self.boxes_px[:, 2]) / 2, (self.boxes_px[:, 1] + self.boxes_px[:, 3]) / 2))

    @property
    def shift_px(self) -> np.ndarray:
        nominal = self.nominal_boxes_px
        centres = np.column_stack(((nominal[:, 0] + nominal[:, 2]) / 2, (nominal[:, 1] + nominal[:, 3]) / 2))
        return self.centres_px - centres


def nominal_boxes(spec: TraySpec, px_per_mm: float) -> np.ndarray:
    """Each cell's opening (cell_top) around its nominal centre, in rectified px."""
    boxes = np.empty((spec.cell_count, 4))
    half_x, half_y = spec.cell_top_x_mm / 2, spec.cell_top_y_mm / 2
    for cell in spec.cells():
        cx, cy = spec.centre_mm(cell.row, cell.col)
        boxes[cell.index] = ((cx - half_x) * px_per_mm, (cy - half_y) * px_per_mm, (cx + half_x) * px_per_mm, (cy + half_y) * px_per_mm)
    return boxes


def fit_grid(
    rectified_bgr: np.ndarray,
    spec: TraySpec,
    px_per_mm: float,
    *,
    coverage: np.ndarray | None = None,
    max_shift_pitch: float = 0.3,
) -> CellGrid:
    """Cell boxes fitted to the walls of `rectified_bgr` (a top view at `px_per_mm`).

    `coverage` (uint8, same size, 0 where the rectified image lies outside the photograph)
    keeps a tray cut by the image border from reading as walls. `max_shift_pitch` bounds how
    far the grid may move from nominal, as a fraction of the pitch; 0 keeps the nominal grid."""
    nominal = nominal_boxes(spec, px_per_mm)
    pitch_x, pitch_y = spec.pitch_x_mm * px_per_mm, spec.pitch_y_mm * px_per_mm
    scale = min(1.0, _WORK_PITCH_PX / min(pitch_x, pitch_y))
    wall, valid = wallness(rectified_bgr, spec, px_per_mm * scale, coverage)
    origin_x, origin_y = (v * px_per_mm * scale for v in spec.grid_origin_mm)
    half_wall_x = max(1.0, (spec.pitch_x_mm - spec.cell_top_x_mm) * px_per_mm * scale / 2)
    half_wall_y = max(1.0, (spec.pitch_y_mm - spec.cell_top_y_mm) * px_per_mm * scale / 2)
    nominal_x = Lattice(origin_x, pitch_x * scale, spec.cols)
    nominal_y = Lattice(origin_y, pitch_y * scale, spec.rows)
    if max_shift_pitch <= 0:
        contrast = _grid_contrast(wall, valid, nominal_x, nominal_y, half_wall_x, half_wall_y)
        return CellGrid(nominal.copy(), nominal, contrast)

    # 2. one lattice per axis over the whole tray
    lat_x = _fit_lattice(_profile(wall, valid, 0), nominal_x, half_wall_x, max_shift_pitch, 0.08)
    lat_y = _fit_lattice(_profile(wall, valid, 1), nominal_y, half_wall_y, max_shift_pitch, 0.08)
    # 3. per row band (column walls) and per column band (row walls)
    row_walls_x = np.empty((spec.rows, 2 * spec.cols))
    for r in range(spec.rows):
        band = _band(lat_y, r)
        lat = _fit_lattice(_profile(wall, valid, 0, band), lat_x, half_wall_x, 0.15, 0.03)
        row_walls_x[r] = _cell_shifts(_profile(wall, valid, 0, band), lat, half_wall_x)
    col_walls_y = np.empty((spec.cols, 2 * spec.rows))
    for c in range(spec.cols):
        band = _band(lat_x, c)
        lat = _fit_lattice(_profile(wall, valid, 1, band), lat_y, half_wall_y, 0.15, 0.03)
        col_walls_y[c] = _cell_shifts(_profile(wall, valid, 1, band), lat, half_wall_y)

    # 4. boxes: the opening between the two walls on each axis, at full resolution
    boxes = np.empty_like(nominal)
    wall_x_full = (spec.pitch_x_mm - spec.cell_top_x_mm) * px_per_mm / 2
    wall_y_full = (spec.pitch_y_mm - spec.cell_top_y_mm) * px_per_mm / 2
    for cell in spec.cells():
        r, c = cell.row - 1, cell.col - 1
        left, right = row_walls_x[r, 2 * c] / scale, row_walls_x[r, 2 * c + 1] / scale
        top, bottom = col_walls_y[c, 2 * r] / scale, col_walls_y[c, 2 * r + 1] / scale
        boxes[cell.index] = (left + wall_x_full, top + wall_y_full, right - wall_x_full, bottom - wall_y_full)
    contrast = _grid_contrast(wall, valid, lat_x, lat_y, half_wall_x, half_wall_y)
    return CellGrid(boxes, nominal, contrast)


def wallness(
    rectified_bgr: np.ndarray, spec: TraySpec, px_per_mm: float, coverage: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(wallness, valid) at `px_per_mm` (the working scale): float32 distance from the substrate
    and a float32 0/1 mask of the pixels that carry evidence (not plant, inside the photograph)."""
    height, width = rectified_bgr.shape[:2]
    out_w = max(8, round(spec.outer_x_mm * px_per_mm))
    out_h = max(8, round(spec.outer_y_mm * px_per_mm))
    small = cv2.resize(rectified_bgr, (out_w, out_h), interpolation=cv2.INTER_AREA) if (out_w, out_h) != (width, height) else rectified_bgr
    small = cv2.medianBlur(small, 3)
    lab = cv2.cvtColor(small, cv2.COLOR_BGR2LAB).astype(np.float32)
    lightness = lab[..., 0]
    mean = cv2.blur(lightness, (5, 5))
    texture = np.sqrt(np.maximum(cv2.blur(lightness * lightness, (5, 5)) - mean * mean, 0.0))
    features = np.dstack((lab, texture))
    exg = cv2.transform(small, np.array([[-1.0, 2.0, -1.0]], dtype=np.float32))
    plant = cv2.dilate((exg > _GREEN_EXG).astype(np.uint8), np.ones((3, 3), np.uint8))
    valid = plant == 0
    if coverage is not None:
        covered = cv2.resize(coverage, (out_w, out_h), interpolation=cv2.INTER_AREA) > 250
        valid &= covered
    substrate = valid & _centre_mask(spec, px_per_mm, (out_h, out_w))
    samples = features[substrate]
    if len(samples) < 50:
        samples = features[valid] if valid.sum() >= 50 else features.reshape(-1, 4)
    centre = np.median(samples, axis=0)
    covariance = np.cov((samples - centre).T) + np.eye(4) * 1.0
    inverse = np.linalg.inv(covariance).astype(np.float32)
    delta = features - centre.astype(np.float32)
    distance = np.sqrt(np.maximum(np.einsum("...i,ij,...j->...", delta, inverse, delta), 0.0))
    distance = np.minimum(distance, 12.0).astype(np.float32)
    return distance, valid.astype(np.float32)


def _centre_mask(spec: TraySpec, px_per_mm: float, shape: tuple[int, int]) -> np.ndarray:
    """The middle 40 % of every nominal cell: substrate even with the grid off by 0.3 pitch."""
    mask = np.zeros(shape, dtype=bool)
    half_x, half_y = 0.2 * spec.pitch_x_mm * px_per_mm, 0.2 * spec.pitch_y_mm * px_per_mm
    for cell in spec.cells():
        cx, cy = (v * px_per_mm for v in spec.centre_mm(cell.row, cell.col))
        mask[max(0, round(cy - half_y)) : round(cy + half_y), max(0, round(cx - half_x)) : round(cx + half_x)] = True
    return mask


def _profile(wall: np.ndarray, valid: np.ndarray, axis: int, band: tuple[float, float] | None = None) -> np.ndarray:
    """Mean wallness of the valid pixels along axis 0 (x profile) or 1 (y profile), over `band`
    on the other axis; positions with too little evidence read as the profile's median."""
    if axis == 0:
        w, v = wall, valid
    else:
        w, v = wall.T, valid.T
    if band is not None:
        lo = int(np.clip(np.floor(band[0]), 0, w.shape[0] - 1))
        hi = int(np.clip(np.ceil(band[1]), lo + 1, w.shape[0]))
        w, v = w[lo:hi], v[lo:hi]
    num = (w * v).sum(axis=0)
    den = v.sum(axis=0)
    enough = den >= max(1.0, 0.1 * w.shape[0])
    profile = np.where(enough, num / np.maximum(den, 1e-6), np.nan)
    fill = np.nanmedian(profile) if enough.any() else 0.0
    return np.where(enough, profile, fill).astype(np.float64)


def _band(lattice: Lattice, index: int) -> tuple[float, float]:
    """The inner 70 % of one row (or column) between its walls: clear of the crossing walls."""
    start = lattice.offset + lattice.pitch * index
    return (start + 0.15 * lattice.pitch, start + 0.85 * lattice.pitch)


def _interval_means(cumulative: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean of the profile over [start, end) (fractional, clipped to the profile) and the clipped length."""
    length = len(cumulative) - 1
    s = np.clip(starts, 0, length)
    e = np.clip(ends, 0, length)
    grid = np.arange(length + 1, dtype=np.float64)
    span = e - s
    total = np.interp(e, grid, cumulative) - np.interp(s, grid, cumulative)
    return np.where(span >= 1.0, total / np.maximum(span, 1e-9), np.nan), span


def _lattice_scores(profile: np.ndarray, offsets: np.ndarray, pitches: np.ndarray, n: int, half_wall: float) -> np.ndarray:
    """Mean wallness on the wall bands minus mean on the openings, for every (offset, pitch) pair."""
    cumulative = np.concatenate(([0.0], np.cumsum(profile)))
    k = np.arange(n + 1)
    walls = offsets[:, None, None] + pitches[None, :, None] * k[None, None, :]
    wall_means, _ = _interval_means(cumulative, walls - half_wall, walls + half_wall)
    cell_means, _ = _interval_means(cumulative, walls[..., :-1] + half_wall, walls[..., 1:] - half_wall)
    score = _nan_mean(wall_means) - _nan_mean(cell_means)
    return np.nan_to_num(score, nan=-np.inf)


def _nan_mean(values: np.ndarray) -> np.ndarray:
    """Mean over the last axis ignoring NaN; NaN where every value is NaN."""
    good = ~np.isnan(values)
    count = good.sum(axis=-1)
    total = np.where(good, values, 0.0).sum(axis=-1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _fit_lattice(profile: np.ndarray, start: Lattice, half_wall: float, shift_pitch: float, stretch: float) -> Lattice:
    """The best lattice within offset +- shift_pitch pitches and pitch within +- stretch of `start`;
    `start` itself where the walls give no clear answer (cut off, hidden by leaves)."""
    step = max(0.25, start.pitch * 0.01)
    count = int(np.ceil(shift_pitch * start.pitch / step))
    offsets = start.offset + step * np.arange(-count, count + 1)
    pitch_step = max(0.25 / max(1, start.n), 0.001 * start.pitch)
    pitch_count = int(np.ceil(stretch * start.pitch / pitch_step))
    pitches = start.pitch + pitch_step * np.arange(-pitch_count, pitch_count + 1)
    scores = _lattice_scores(profile, offsets, pitches, start.n, half_wall)
    i, j = np.unravel_index(int(np.argmax(scores)), scores.shape)
    if scores[i, j] - scores[count, pitch_count] < _MIN_GAIN:
        return start
    return Lattice(float(offsets[i]), float(pitches[j]), start.n)


def _cell_shifts(profile: np.ndarray, lattice: Lattice, half_wall: float) -> np.ndarray:
    """Left and right wall of every cell along the band: the lattice's, each cell then moved
    by up to 0.1 pitch to where its own two walls are, when that clearly fits better."""
    walls = lattice.walls()
    cumulative = np.concatenate(([0.0], np.cumsum(profile)))
    limit = 0.1 * lattice.pitch
    shifts = np.linspace(-limit, limit, max(3, int(2 * limit / 0.25) | 1))
    left = walls[:-1][:, None] + shifts[None, :]
    right = walls[1:][:, None] + shifts[None, :]
    left_means, _ = _interval_means(cumulative, left - half_wall, left + half_wall)
    right_means, _ = _interval_means(cumulative, right - half_wall, right + half_wall)
    inner_means, _ = _interval_means(cumulative, left + half_wall, right - half_wall)
    # a wall band cut off by the region gives no evidence: score the cell on the other one
    walls_mean = np.where(np.isnan(left_means), right_means, np.where(np.isnan(right_means), left_means, (left_means + right_means) / 2))
    score = np.nan_to_num(walls_mean - inner_means, nan=-np.inf)
    best = np.argmax(score, axis=1)
    zero = len(shifts) // 2
    rows = np.arange(len(best))
    gain = score[rows, best] - score[rows, zero]
    # a small gain is noise (perlite, a leaf edge): keep the band's lattice there
    chosen = np.where(np.isfinite(gain) & (gain > _MIN_GAIN), shifts[best], 0.0)
    out = np.empty(2 * lattice.n)
    out[0::2] = walls[:-1] + chosen
    out[1::2] = walls[1:] + chosen
    return out


def _grid_contrast(wall: np.ndarray, valid: np.ndarray, lat_x: Lattice, lat_y: Lattice, half_x: float, half_y: float) -> float:
    """(median wallness on the wall lines - median in the middle of the openings) / spread in the middles.

    Only the middle half of each opening counts: trays with thick walls (foam) have openings
    smaller than the spec's cell top, and their rims must not count as substrate."""
    height, width = wall.shape
    on_wall = np.zeros((height, width), dtype=bool)
    for x in lat_x.walls():
        on_wall[:, max(0, round(x - half_x)) : max(0, round(x + half_x))] = True
    for y in lat_y.walls():
        on_wall[max(0, round(y - half_y)) : max(0, round(y + half_y)), :] = True
    middle = np.zeros_like(on_wall)
    for x0 in lat_x.walls()[:-1]:
        for y0 in lat_y.walls()[:-1]:
            xa, xb = round(x0 + 0.25 * lat_x.pitch), round(x0 + 0.75 * lat_x.pitch)
            ya, yb = round(y0 + 0.25 * lat_y.pitch), round(y0 + 0.75 * lat_y.pitch)
            middle[max(0, ya) : max(0, yb), max(0, xa) : max(0, xb)] = True
    x0, x1 = lat_x.walls()[[0, -1]]
    y0, y1 = lat_y.walls()[[0, -1]]
    inside = np.zeros_like(on_wall)
    inside[max(0, round(y0)) : max(0, round(y1)), max(0, round(x0)) : max(0, round(x1))] = True
    good = valid > 0
    walls = wall[on_wall & inside & good]
    openings = wall[middle & ~on_wall & good]
    if len(walls) < 20 or len(openings) < 20:
        return 0.0
    return float((np.median(walls) - np.median(openings)) / (np.std(openings) + 0.1))
