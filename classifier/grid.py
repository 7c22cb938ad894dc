"""Cell boxes in the rectified tray, refined from the tray walls.

A rectified photograph is rarely on the nominal grid: the region is a little off, the tray
is bowed, a soft tray is stretched, so the cells drift by a tenth to a fifth of a pitch
across a large tray, and a box that takes in a neighbour's wall or plant misclassifies.
The walls are what every tray shows whatever its material (white foam, black plastic):
material that is not substrate, in straight bands between the cells. So:

1. wallness: per pixel, how unlike the substrate it is (Mahalanobis distance in Lab colour
   plus local texture, from substrate statistics sampled at the nominal cell centres);
   plant pixels carry no evidence either way and are left out of every mean, unless the walls
   themselves read as plant (a green tray: fit_grid tries every pixel where no walls are found);
2. a lattice per axis (offset and pitch) that puts wall bands where the wallness is high
   and cell openings where it is low, over the whole tray;
3. the same fit per row band (column walls) and per column band (row walls), which takes
   in rotation and bowing left over by the region;
4. a shift per cell (up to 0.05 pitch) from its own two walls on each axis, kept only where
   the walls say so.

The contrast of the final fit (walls minus openings, in substrate standard deviations) is the
grid evidence: close to zero on an image that shows no tray.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from classifier.features import excess_green
from core.tray import TraySpec

# Working scale of the fit: walls of 6-12 % of the pitch stay a few pixels wide.
WORK_PITCH_PX = 40.0
_GREEN_EXG = 25.0
# ... above the view's own low green: a colour cast (a blue white balance turned towards green, green shade cloth)
# lifts the excess green of walls and substrate alike, and at a fixed level the substrate passed as plant and no
# pixel was left as wall evidence. The 10th percentile is the substrate's or wall's level unless plants cover 90 % of the view.
_CAST_PERCENTILE = 10.0
# Least gain in wall-minus-opening wallness (substrate standard deviations) worth moving for.
_MIN_GAIN = 0.3
_CELL_GAIN = 0.8  # a single cell moves on its own walls only when they are this clear
# Walls hardly found (contrast) while more than this share of the view reads as plant: the walls may be green plastic.
_PLANT_WALLS_BELOW = 1.0
_PLANT_SHARE_MIN = 0.3
# ... and such a fit is kept only where its wall lines are that plant: rendered green trays' fits 0.83-1.0. A real
# 18-pot flat of large brassicas with its region moved 4 % (bench real_shifts) gave a fit half a pitch off with its
# "walls" on the plants at 0.51, which 0.5 let through: the real check decided this bound, 0.8 sits between the two.
_PLANT_WALLS_SHARE_MIN = 0.8
_MAX_SAMPLES = 6000
_MAX_WALLNESS = 12.0
_FLOATS_PER_BAND = 65536  # pixel-wise float work in bands of this many values: 256 kB, in the cache


def work_px_per_mm(spec: TraySpec) -> float:
    """The scale at which the grid is fitted: WORK_PITCH_PX across the smaller pitch."""
    return WORK_PITCH_PX / min(spec.pitch_x_mm, spec.pitch_y_mm)


@dataclass(frozen=True)
class Lattice:
    """Wall centre lines at offset + k * pitch (k = 0..n) along one axis, in view px."""

    offset: float
    pitch: float
    n: int

    def walls(self) -> np.ndarray:
        return self.offset + self.pitch * np.arange(self.n + 1)


@dataclass(frozen=True)
class _WallFit:
    """One fit of the wall lattices, and the evidence it was made on (`counted`: the pixels that carried it)."""

    contrast: float
    weighted: np.ndarray
    counted: np.ndarray
    lat_x: Lattice
    lat_y: Lattice
    half_wall_x: float
    half_wall_y: float


@dataclass(frozen=True)
class CellGrid:
    """Where each cell's top opening lies (row-major), at the scale asked for."""

    boxes_px: np.ndarray  # (cells, 4): x0, y0, x1, y1, float
    nominal_boxes_px: np.ndarray  # (cells, 4): the spec's grid before refinement
    contrast: float  # wall evidence; ~0 where no tray walls are visible

    @property
    def centres_px(self) -> np.ndarray:
        return _centres(self.boxes_px)

    @property
    def nominal_centres_px(self) -> np.ndarray:
        return _centres(self.nominal_boxes_px)

    @property
    def shift_px(self) -> np.ndarray:
        return self.centres_px - self.nominal_centres_px

    def scaled(self, factor: float) -> CellGrid:
        return CellGrid(self.boxes_px * factor, self.nominal_boxes_px * factor, self.contrast)

    def shifted(self, by_px: float) -> CellGrid:
        """The same grid in a view that reaches `by_px` further left and up (classifier.roi.rectify's pad)."""
        return CellGrid(self.boxes_px + by_px, self.nominal_boxes_px + by_px, self.contrast)

    def moved_pitch(self, spec: TraySpec, px_per_mm: float) -> np.ndarray:
        """How far the fit moved each cell from the region's even grid, in pitches (the larger axis): a cell or more
        says the walls fitted are a neighbour's (classifier.review.GRID_MOVED_PITCH_MAX)."""
        if len(self.boxes_px) == 0:
            return np.zeros(0)
        pitch_px = np.array([spec.pitch_x_mm, spec.pitch_y_mm]) * px_per_mm
        return (np.abs(self.shift_px) / pitch_px).max(axis=1)


def _centres(boxes: np.ndarray) -> np.ndarray:
    return np.column_stack(((boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2))


def nominal_boxes(spec: TraySpec, px_per_mm: float) -> np.ndarray:
    """Each cell's opening (cell_top) around its nominal centre, in px at `px_per_mm`."""
    centres = spec.centres_mm()
    half = np.array([spec.cell_top_x_mm / 2, spec.cell_top_y_mm / 2])
    return np.hstack((centres - half, centres + half)) * px_per_mm


def fit_grid(
    view_bgr: np.ndarray,
    spec: TraySpec,
    px_per_mm: float,
    *,
    coverage: np.ndarray | None = None,
    max_shift_pitch: float = 0.3,
    max_stretch: float = 0.08,
    origin_px: tuple[float, float] = (0.0, 0.0),
    off_tray: np.ndarray | None = None,
) -> CellGrid:
    """Cell boxes fitted to the walls of `view_bgr`, a top view of the tray at `px_per_mm`
    (best at `work_px_per_mm(spec)`: the fit's cost grows with the view's size).

    `coverage` (uint8, same size, 0 where the view lies outside the photograph) keeps a tray
    cut by the image border from reading as walls. `max_shift_pitch` bounds how far the grid
    may move from nominal, as a fraction of the pitch (0 keeps the nominal grid), and
    `max_stretch` how much its pitch may differ from the spec's. `origin_px` is where the
    tray's outer top-left corner lies in the view (a view with a margin around the tray);
    `off_tray` (bool, same size) marks pixels known not to be tray, which count as wall."""
    nominal = nominal_boxes(spec, px_per_mm) + np.array([origin_px[0], origin_px[1], origin_px[0], origin_px[1]])
    features, valid = _features(view_bgr, coverage)
    covered = coverage > 250 if coverage is not None else np.ones_like(valid)
    if off_tray is not None:
        valid = valid | (off_tray & covered)
    origin_x, origin_y = (v * px_per_mm + o for v, o in zip(spec.grid_origin_mm, origin_px, strict=True))
    half_wall_x = max(1.0, (spec.pitch_x_mm - spec.cell_top_x_mm) * px_per_mm / 2)
    half_wall_y = max(1.0, (spec.pitch_y_mm - spec.cell_top_y_mm) * px_per_mm / 2)
    nominal_x = Lattice(origin_x, spec.pitch_x_mm * px_per_mm, spec.cols)
    nominal_y = Lattice(origin_y, spec.pitch_y_mm * px_per_mm, spec.rows)
    if max_shift_pitch <= 0:
        wall = _distance(features, _substrate_samples(features, valid, spec, px_per_mm, "centres", origin_px))
        contrast = _grid_contrast(wall, valid, nominal_x, nominal_y, half_wall_x, half_wall_y)
        return CellGrid(nominal.copy(), nominal, contrast)

    # 1-2. wallness, and one lattice per axis over the whole tray, its walls then centred on the
    #      openings and their real thickness measured (foam walls are thicker than the spec's
    #      cell top says). The substrate is first sampled at the nominal cell centres; where that
    #      finds no grid (centres under leaves, region far off) the darkest or the lightest third
    #      of the tray is taken for substrate instead, whichever shows the grid better.
    off = off_tray if off_tray is not None else np.zeros_like(valid)

    def best_fit(counted: np.ndarray) -> _WallFit:
        best = None
        for strategy in _STRATEGIES:
            wall = _distance(features, _substrate_samples(features, counted & ~off, spec, px_per_mm, strategy, origin_px))
            if off_tray is not None:
                wall[off_tray] = _MAX_WALLNESS
            weighted = wall * counted
            profile_x, profile_y = _profiles(weighted, counted, 0), _profiles(weighted, counted, 1)
            lat_x, hw_x = _centre_on_openings(profile_x, _fit_lattice(profile_x, nominal_x, half_wall_x, max_shift_pitch, max_stretch), half_wall_x)
            lat_y, hw_y = _centre_on_openings(profile_y, _fit_lattice(profile_y, nominal_y, half_wall_y, max_shift_pitch, max_stretch), half_wall_y)
            contrast = _grid_contrast(wall, counted, lat_x, lat_y, hw_x, hw_y)
            if best is None or contrast > best.contrast:
                best = _WallFit(contrast, weighted, counted, lat_x, lat_y, hw_x, hw_y)
            if contrast >= _GOOD_CONTRAST:
                break
        return best

    best = best_fit(valid)
    # a green tray's walls read as plant and carry no evidence: where the walls are hardly found and much of the view
    # reads as plant, every pixel in the photograph is taken as evidence too (leaves lie in the openings, so they do
    # not make walls of their own)
    if best.contrast < _PLANT_WALLS_BELOW and np.mean(~valid[covered]) > _PLANT_SHARE_MIN:
        retried = best_fit(covered)
        if retried.contrast > best.contrast and _walls_are_the_plant(covered & ~valid, retried):
            best = retried
    contrast, weighted, valid = best.contrast, best.weighted, best.counted
    lat_x, lat_y, half_wall_x, half_wall_y = best.lat_x, best.lat_y, best.half_wall_x, best.half_wall_y
    # 3. per row band (column walls) and per column band (row walls), smoothed across the
    #    bands, 4. per cell
    row_walls_x = _band_walls(weighted, valid, 0, lat_x, lat_y, half_wall_x)
    col_walls_y = _band_walls(weighted, valid, 1, lat_y, lat_x, half_wall_y)

    # boxes: the spec's cell top, centred between the cell's two walls on each axis, then held
    # to the tray's plane where single cells disagree with their neighbours
    centres = np.column_stack((
        ((row_walls_x[:, 0::2] + row_walls_x[:, 1::2]) / 2).ravel(),  # rows x cols
        ((col_walls_y[:, 0::2] + col_walls_y[:, 1::2]) / 2).T.ravel(),  # cols x rows, turned row-major
    ))
    centres = _planar_with_coherent_drift(spec, _centres(nominal), centres)
    half_x, half_y = spec.cell_top_x_mm * px_per_mm / 2, spec.cell_top_y_mm * px_per_mm / 2
    boxes = np.column_stack((centres[:, 0] - half_x, centres[:, 1] - half_y, centres[:, 0] + half_x, centres[:, 1] + half_y))
    return CellGrid(boxes, nominal, contrast)


def _planar_with_coherent_drift(spec: TraySpec, nominal: np.ndarray, found: np.ndarray) -> np.ndarray:
    """The tray's plane fitted to all cells (a homography from the nominal centres), plus what
    each cell's walls say beyond it where its neighbours agree (a 3x3 median of the residuals):
    a bowed tray keeps its drift, a label or a leaf over one wall does not move its cell."""
    if spec.rows < 3 or spec.cols < 3:
        return found
    homography, _ = cv2.findHomography(nominal, found, 0)
    if homography is None:
        return found
    planar = cv2.perspectiveTransform(nominal.reshape(-1, 1, 2), homography).reshape(-1, 2)
    residual = (found - planar).reshape(spec.rows, spec.cols, 2)
    padded = np.pad(residual, ((1, 1), (1, 1), (0, 0)), mode="edge")
    stack = np.stack([padded[i : i + spec.rows, j : j + spec.cols] for i in range(3) for j in range(3)])
    return planar + np.median(stack, axis=0).reshape(-1, 2)


def wallness(
    view_bgr: np.ndarray, spec: TraySpec, px_per_mm: float, coverage: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(wallness, valid) of a top view, the substrate sampled at the nominal cell centres:
    float32 distance from the substrate and a float32 0/1 mask of the pixels that carry
    evidence (not plant, inside the photograph)."""
    features, valid = _features(view_bgr, coverage)
    return _distance(features, _substrate_samples(features, valid, spec, px_per_mm, "centres")), valid.astype(np.float32)


_STRATEGIES = ("centres", "dark", "light")
_GOOD_CONTRAST = 3.0


def _features(view_bgr: np.ndarray, coverage: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel Lab colour and local texture (float32, 4 channels), and which pixels count."""
    small = cv2.medianBlur(view_bgr, 3)
    lab = cv2.cvtColor(small, cv2.COLOR_BGR2LAB).astype(np.float32)
    lightness = cv2.extractChannel(lab, 0)
    mean = cv2.blur(lightness, (5, 5))
    texture = cv2.sqrt(cv2.max(cv2.blur(cv2.multiply(lightness, lightness), (5, 5)) - cv2.multiply(mean, mean), 0.0))
    features = cv2.merge((lab, texture))
    exg = excess_green(small)
    _, plant = cv2.threshold(exg, _GREEN_EXG + _low_green(exg), 1, cv2.THRESH_BINARY)
    valid = cv2.dilate(plant, np.ones((3, 3), np.uint8)) == 0
    if coverage is not None:
        valid &= coverage > 250
    return features, valid


def _low_green(exg: np.ndarray) -> float:
    """The view's `_CAST_PERCENTILE` excess green (0 on a photograph without a green cast: walls and substrate are
    not green, and excess green is saturated at 0)."""
    counts = np.cumsum(cv2.calcHist([exg], [0], None, [256], [0, 256]).ravel())
    return float(np.searchsorted(counts, counts[-1] * _CAST_PERCENTILE / 100.0))


def _substrate_samples(
    features: np.ndarray, valid: np.ndarray, spec: TraySpec, px_per_mm: float, strategy: str, origin_px=(0.0, 0.0)
) -> np.ndarray:
    """Feature samples taken to be substrate: the middle of the nominal cells ('centres'), or
    the darkest or lightest third of the grid area ('dark', 'light'), robustly trimmed."""
    flat = features.reshape(-1, 4)
    if strategy == "centres":
        chosen = np.flatnonzero(valid & _centre_mask(spec, px_per_mm, valid.shape, origin_px))
    else:
        grid = np.zeros_like(valid)
        x0, y0 = (max(0, round(v * px_per_mm + o)) for v, o in zip(spec.grid_origin_mm, origin_px, strict=True))
        grid[y0 : y0 + round(spec.grid_y_mm * px_per_mm), x0 : x0 + round(spec.grid_x_mm * px_per_mm)] = True
        chosen = np.flatnonzero(valid & grid)
        if len(chosen) >= 90:
            order = np.argsort(flat[chosen, 0])
            third = len(chosen) // 3
            chosen = chosen[order[:third]] if strategy == "dark" else chosen[order[-third:]]
    if len(chosen) < 50:
        chosen = np.flatnonzero(valid) if valid.sum() >= 50 else np.arange(len(flat))
    if len(chosen) > _MAX_SAMPLES:
        chosen = chosen[:: len(chosen) // _MAX_SAMPLES + 1]
    samples = flat[chosen]  # only the samples kept are gathered, not every chosen pixel
    # the middle of a cell is mostly substrate, but leaves' rims and, on a grid still off, wall
    # get in: keep the samples within 2.5 robust deviations of the median on every feature
    centre = np.median(samples, axis=0)
    spread = 1.4826 * np.median(np.abs(samples - centre), axis=0) + 1.0
    core = samples[(np.abs(samples - centre) <= 2.5 * spread).all(axis=1)]
    return core if len(core) >= 30 else samples


def _distance(features: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """Mahalanobis distance of every pixel from the samples' distribution, capped at 12."""
    centre = np.median(samples, axis=0)
    covariance = np.cov((samples - centre).T) + np.eye(4)
    whitening = np.linalg.cholesky(np.linalg.inv(covariance)).T.astype(np.float32)
    # z = W (f - centre) per pixel, |z| the Mahalanobis distance, all in OpenCV's per-pixel loops,
    # a band of rows at a time through one scratch array that stays in the cache
    matrix = np.hstack((whitening, -(whitening @ centre.astype(np.float32)).reshape(4, 1)))
    height, width = features.shape[:2]
    distance = np.empty((height, width), dtype=np.float32)
    rows = max(1, _FLOATS_PER_BAND // (4 * width))
    z = np.empty((min(rows, height), width, 4), dtype=np.float32)
    for top in range(0, height, rows):
        band = z[: min(rows, height - top)]
        cv2.transform(features[top : top + len(band)], matrix, dst=band)
        squares = cv2.reduce(cv2.multiply(band, band, dst=band).reshape(-1, 4), 1, cv2.REDUCE_SUM)
        cv2.min(cv2.sqrt(squares, dst=squares), _MAX_WALLNESS, dst=squares)
        distance[top : top + len(band)] = squares.reshape(len(band), width)
    return distance


def _centre_mask(spec: TraySpec, px_per_mm: float, shape: tuple[int, int], origin_px=(0.0, 0.0)) -> np.ndarray:
    """The middle 40 % of every nominal cell: substrate even with the grid off by 0.3 pitch.
    Every row meets every column, so the mask is the product of one mask per axis."""
    x0, y0 = spec.grid_origin_mm

    def axis_mask(size: int, origin_mm: float, pitch_mm: float, count: int, offset_px: float) -> np.ndarray:
        mask = np.zeros(size, dtype=bool)
        half = 0.2 * pitch_mm * px_per_mm
        for k in range(count):
            centre = (origin_mm + (k + 0.5) * pitch_mm) * px_per_mm + offset_px
            mask[max(0, round(centre - half)) : max(0, round(centre + half))] = True
        return mask

    rows = axis_mask(shape[0], y0, spec.pitch_y_mm, spec.rows, origin_px[1])
    cols = axis_mask(shape[1], x0, spec.pitch_x_mm, spec.cols, origin_px[0])
    return rows[:, None] & cols[None, :]


def _profiles(weighted: np.ndarray, valid: np.ndarray, axis: int, bands: list[tuple[float, float]] | None = None) -> np.ndarray:
    """Mean wallness of the valid pixels along axis 0 (x profiles) or 1 (y profiles), one row
    per band on the other axis (None: one row over all of it); positions with too little
    evidence read as their row's median. `weighted` is wallness times valid (made once)."""
    if axis == 0:
        w, v = weighted, valid
    else:
        w, v = weighted.T, valid.T
    spans = [(0, w.shape[0])] if bands is None else [_band_rows(band, w.shape[0]) for band in bands]
    num = np.stack([w[lo:hi].sum(axis=0) for lo, hi in spans])
    den = np.stack([v[lo:hi].sum(axis=0) for lo, hi in spans])
    enough = den >= np.array([max(1.0, 0.1 * (hi - lo)) for lo, hi in spans])[:, None]
    profiles = np.where(enough, num / np.maximum(den, 1e-6), np.nan)
    if not enough.all():
        rows = enough.any(axis=1)
        fill = np.zeros(len(spans))
        fill[rows] = _row_medians(profiles[rows])
        profiles = np.where(enough, profiles, fill[:, None])
    return profiles.astype(np.float64)


def _row_medians(values: np.ndarray) -> np.ndarray:
    """np.nanmedian along axis 1 (every row holds a number), by one sort: NaN sorts last."""
    ordered = np.sort(values, axis=1)
    count = (~np.isnan(values)).sum(axis=1)
    rows = np.arange(len(values))
    return (ordered[rows, (count - 1) // 2] + ordered[rows, count // 2]) / 2


def _band_rows(band: tuple[float, float], size: int) -> tuple[int, int]:
    lo = int(np.clip(np.floor(band[0]), 0, size - 1))
    return lo, int(np.clip(np.ceil(band[1]), lo + 1, size))


def _band(lattice: Lattice, index: int) -> tuple[float, float]:
    """The inner 70 % of one row (or column) between its walls: clear of the crossing walls."""
    start = lattice.offset + lattice.pitch * index
    return (start + 0.15 * lattice.pitch, start + 0.85 * lattice.pitch)


# Profiles are handled in batches: one row per band (or a single row for a whole axis), so a
# tray's 30 band fits are a few array operations instead of hundreds of small ones.


def _cumulative(profiles: np.ndarray) -> np.ndarray:
    """Running sums of each row, from 0, with the last sum repeated once (see `_at`)."""
    batch, length = profiles.shape
    cumulative = np.zeros((batch, length + 2))
    np.cumsum(profiles, axis=1, out=cumulative[:, 1 : length + 1])
    cumulative[:, -1] = cumulative[:, -2]
    return cumulative


def _at(cumulative: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Linear interpolation of each row of `cumulative` at positions in [0, length]: shared (1-D)
    or per row (rows first). The repeated last sum makes the right end exact, as numpy's interp."""
    lower = positions.astype(np.intp)  # positions are clipped to >= 0: truncation is floor
    fraction = positions - lower
    if positions.ndim == 1:
        below, above = cumulative[:, lower], cumulative[:, lower + 1]
    else:
        batch = cumulative.shape[0]
        flat = lower.reshape(batch, -1)
        below = np.take_along_axis(cumulative, flat, axis=1).reshape(lower.shape)
        above = np.take_along_axis(cumulative, flat + 1, axis=1).reshape(lower.shape)
    return (above - below) * fraction + below


def _interval_means(cumulative: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean of each row's profile over [start, end) (fractional, clipped to the profile) and the clipped length."""
    length = cumulative.shape[1] - 2
    s = np.clip(starts, 0, length)
    e = np.clip(ends, 0, length)
    span = e - s
    total = _at(cumulative, e) - _at(cumulative, s)
    return np.where(span >= 1.0, total / np.maximum(span, 1e-9), np.nan), span


def _wall_responses(profiles: np.ndarray, half_wall: float, opening: float) -> tuple[np.ndarray, ...]:
    """At every position x of every row: mean wallness on a wall band centred there minus the
    mean over the openings on both sides (inner walls), on the right only (first wall), on the
    left only (last); and the mean over an opening's middle centred there."""
    cumulative = _cumulative(profiles)
    x = np.arange(profiles.shape[1], dtype=np.float64) + 0.5
    wall, _ = _interval_means(cumulative, x - half_wall, x + half_wall)
    right, _ = _interval_means(cumulative, x + half_wall, x + half_wall + opening)
    left, _ = _interval_means(cumulative, x - half_wall - opening, x - half_wall)
    middle = wall - np.where(np.isnan(left), right, np.where(np.isnan(right), left, (left + right) / 2))
    inside, _ = _interval_means(cumulative, x - opening / 2, x + opening / 2)
    return middle, wall - right, wall - left, inside


_SAMPLES_PER_PASS = 8192


class _Tables:
    """Per-pixel responses of every row (several tables per row), laid out for linear
    interpolation at many fractional positions at once: one flat array each of the value, the
    slope to the next value and whether both are finite (an interpolation next to a NaN takes
    no part), every table padded with zeros by more than its length beyond both ends, so that
    the lattices of a search need no clipping."""

    def __init__(self, tables: list[np.ndarray]):
        stacked = np.stack(tables, axis=1)  # (rows, tables, length)
        self.rows, self.count, self.length = stacked.shape
        self.pad = self.length + 2
        self.stride = self.length + 2 * self.pad
        following = np.concatenate((stacked[..., 1:], np.full(stacked.shape[:2] + (1,), np.nan)), axis=2)
        ok = np.isfinite(stacked) & np.isfinite(following)
        shape = (self.rows, self.count, self.stride)
        base, slope, valid = np.zeros(shape), np.zeros(shape), np.zeros(shape, dtype=bool)
        inner = np.s_[..., self.pad : self.pad + self.length]
        base[inner] = np.where(ok, stacked, 0.0)
        slope[inner] = np.where(ok, following - stacked, 0.0)
        valid[inner] = ok
        self.base, self.slope, self.valid = base.ravel(), slope.ravel(), valid.ravel()

    def _origins(self, table: np.ndarray | int, row: int | None, ndim: int) -> np.ndarray:
        """Where position 0 of each row's table lies in the flat layout, less half a pixel
        (positions are pixel centres), shaped to broadcast against positions of `ndim` dims."""
        if row is None:
            rows = (np.arange(self.rows) * self.count).reshape((self.rows,) + (1,) * (ndim - 1))
        else:
            rows = np.array(row * self.count)
        return (rows + table) * self.stride + (self.pad - 0.5)

    def _gather(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(values, ok) at flat fractional indices (>= 0; `index` is used up: it is scratch)."""
        lower = index.astype(np.intp)  # index >= 0: truncation is floor
        fraction = np.subtract(index, lower, out=index)
        values = np.take(self.base, lower)
        values += np.multiply(np.take(self.slope, lower), fraction, out=fraction)
        return values, np.take(self.valid, lower)

    def sample(self, positions: np.ndarray, table: np.ndarray | int = 0, row: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(values, ok) of linear interpolation at fractional positions (rows first, or all in
        `row`), from the given table (one per position along the last axis, or one for all);
        values are 0 where not ok (outside the row, or next to a NaN)."""
        inside = np.clip(positions, 0.5 - self.pad, self.length + self.pad - 1.5)
        return self._gather(inside + self._origins(table, row, positions.ndim))

    def lattice_means(self, offsets: np.ndarray, pitches: np.ndarray, table: np.ndarray) -> np.ndarray:
        """Per row, the mean over the walls k = 0..n of every lattice (offsets x pitches, rows
        first; pitches > 0) of the value at offset + k * pitch, from table[k]; -inf where none is ok."""
        k = np.arange(len(table))
        means = np.empty(offsets.shape + pitches.shape[1:])
        clear = offsets.min() >= 0.5 - self.pad and offsets.max() + pitches.max() * k[-1] <= self.length + self.pad - 1.5
        # the index of every sample: the offsets' part plus the pitches' part, in one pass
        pitch_part = (pitches[:, :, None] * k + self._origins(table, None, 2)[:, None, :])[:, None]
        # a few offsets at a time: the temporaries stay in the cache
        step = max(1, _SAMPLES_PER_PASS // pitch_part.size)
        for start in range(0, offsets.shape[1], step):
            part = offsets[:, start : start + step, None, None]
            if clear:
                values, ok = self._gather(part + pitch_part)
            else:
                values, ok = self.sample(part + pitches[:, None, :, None] * k, table)
            count = ok.sum(axis=-1)
            means[:, start : start + step] = np.where(count > 0, values.sum(axis=-1) / np.maximum(count, 1), -np.inf)
        return means


def _sample(responses: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Linear interpolation of each row's per-pixel response at fractional positions (rows
    first); NaN outside."""
    values, ok = _Tables([responses]).sample(positions)
    return np.where(ok, values, np.nan)


@dataclass(frozen=True)
class _Responses:
    """What the lattice scores sample: the wall responses (first wall, inner walls, last wall,
    see `_wall_responses`) and the openings' mean wallness."""

    walls: _Tables
    openings: _Tables


def _best_lattices(responses: _Responses, offsets: np.ndarray, pitches: np.ndarray, n: int, penalty: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the index (into offsets x pitches, flattened) and the score of the best
    (offset, pitch) lattice (offsets, pitches: rows first; the first of equals). A lattice's
    score is the mean wall response over its n+1 walls, less (`penalty`) half the amount by
    which its most wall-like opening stands out from its median opening.

    The penalty tells a grid from the same grid one cell off: that one has all but one wall
    right too, but one of its openings lies on the tray's rim or the belt. It can only lower a
    score, so it is worked out only for the lattices whose plain score beats the best
    penalised score among the plainly best few: the same winner at a fraction of the work."""
    k = np.arange(n + 1)
    table = np.ones(n + 1, dtype=np.intp)  # inner walls
    table[0], table[-1] = 0, 2
    plain = responses.walls.lattice_means(offsets, pitches, table).reshape(len(offsets), -1)
    if not (penalty and n > 2):
        best = plain.argmax(axis=1)
        return best, plain[np.arange(len(plain)), best]
    found = [_best_penalised(responses.openings, row, plain[row], offsets[row], pitches[row], k[:-1]) for row in range(len(plain))]
    return np.array([f[0] for f in found]), np.array([f[1] for f in found])


_FEW_LATTICES = 32


def _best_penalised(openings: _Tables, row: int, plain: np.ndarray, offsets: np.ndarray, pitches: np.ndarray, k: np.ndarray) -> tuple[int, float]:
    """(index, score) of the best penalised lattice of one row (see `_best_lattices`)."""

    def penalised(index: np.ndarray) -> np.ndarray:
        i, j = np.divmod(index, len(pitches))
        pitch = pitches[j][:, None]
        positions = (offsets[i][:, None] + pitch * k) + pitch / 2
        middles, _ = openings.sample(positions, row=row)
        return plain[index] - 0.5 * (middles.max(axis=-1) - np.median(middles, axis=-1))

    few = np.argpartition(-plain, _FEW_LATTICES)[:_FEW_LATTICES] if len(plain) > _FEW_LATTICES else np.arange(len(plain))
    bar = penalised(few).max()
    contenders = np.flatnonzero(plain >= bar)  # ascending: argmax below is the first of equals
    scores = penalised(contenders)
    best = int(np.argmax(scores))
    return int(contenders[best]), float(scores[best])


def _nan_mean(values: np.ndarray) -> np.ndarray:
    """Mean over the last axis ignoring NaN; NaN where every value is NaN."""
    good = ~np.isnan(values)
    count = good.sum(axis=-1)
    total = np.where(good, values, 0.0).sum(axis=-1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _centre_on_openings(profile: np.ndarray, lattice: Lattice, half_wall: float) -> tuple[Lattice, float]:
    """The lattice moved so its walls sit midway between the openings, and the walls' half
    thickness, from the profile (one row) folded over one pitch (every cell of the axis averaged)."""
    if lattice.n < 3:
        return lattice, half_wall  # one or two cells: their plants and specks would decide, not the walls
    phase = np.arange(0.0, lattice.pitch, 0.5)
    positions = lattice.offset + lattice.pitch * np.arange(max(1, lattice.n))[:, None] + phase[None, :]
    folded = _nan_mean(_sample(profile, positions[None])[0].T)
    if np.isnan(folded).all():
        return lattice, half_wall
    folded = np.convolve(np.nan_to_num(folded, nan=float(np.nanmedian(folded))), np.ones(3) / 3, mode="same")
    low, high = float(folded.min()), float(folded.max())
    if high - low < _MIN_GAIN:
        return lattice, half_wall
    below = folded < (low + high) / 2
    runs = np.flatnonzero(np.diff(np.concatenate(([0], below.astype(np.int8), [0]))))
    starts, ends = runs[0::2], runs[1::2]
    longest = int(np.argmax(ends - starts))
    width = (ends[longest] - starts[longest]) * 0.5
    if not 0.3 * lattice.pitch <= width <= 0.97 * lattice.pitch:
        return lattice, half_wall
    centre = (starts[longest] + ends[longest]) * 0.25
    if abs(centre - lattice.pitch / 2) > 0.2 * lattice.pitch:
        return lattice, half_wall
    moved = Lattice(lattice.offset + centre - lattice.pitch / 2, lattice.pitch, lattice.n)
    return moved, max(1.0, (lattice.pitch - width) / 2)


def _fit_lattice(profile: np.ndarray, start: Lattice, half_wall: float, shift_pitch: float, stretch: float) -> Lattice:
    """The best lattice for one profile (one row): see `_fit_lattices`."""
    offsets, pitches = _fit_lattices(profile, start, half_wall, shift_pitch, stretch)
    return Lattice(float(offsets[0]), float(pitches[0]), start.n)


def _fit_lattices(
    profiles: np.ndarray, start: Lattice, half_wall: float, shift_pitch: float, stretch: float, *, anchored: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the best lattice's (offset, pitch) within offset +- shift_pitch pitches and pitch
    within +- stretch of `start` (coarse then fine); `start`'s where the walls give no clear
    answer (cut off, hidden by leaves). `anchored` (band fits around the tray's lattice, which
    cannot be a cell off) searches coarser and leaves out the one-cell-off penalty."""
    middle, first, last, opening = _wall_responses(profiles, half_wall, max(1.0, 0.4 * start.pitch - half_wall))
    responses = _Responses(_Tables([first, middle, last]), _Tables([opening]))
    batch, rows = len(profiles), np.arange(len(profiles))
    n = max(1, start.n)
    best_offset, best_pitch = np.full(batch, start.offset), np.full(batch, start.pitch)
    offset_span, pitch_span = shift_pitch * start.pitch, stretch * start.pitch
    steps = ((1.0, 2.0 / n), (0.25, 0.25 / n)) if anchored else ((1.0, 1.0 / n), (0.2, 0.2 / n))
    penalty = not anchored
    for offset_step, pitch_step in steps:
        offsets = best_offset[:, None] + np.arange(-offset_span, offset_span + 1e-9, offset_step)
        pitches = best_pitch[:, None] + np.arange(-pitch_span, pitch_span + 1e-9, pitch_step)
        best, best_score = _best_lattices(responses, offsets, pitches, start.n, penalty)
        i, j = np.divmod(best, pitches.shape[1])
        best_offset, best_pitch = offsets[rows, i], pitches[rows, j]
        offset_span, pitch_span = 2 * offset_step, 2 * pitch_step
    _, start_score = _best_lattices(responses, np.full((batch, 1), start.offset), np.full((batch, 1), start.pitch), start.n, penalty)
    keep = best_score - start_score < _MIN_GAIN
    return np.where(keep, start.offset, best_offset), np.where(keep, start.pitch, best_pitch)


def _band_walls(weighted, valid, axis: int, lattice: Lattice, across: Lattice, half_wall: float) -> np.ndarray:
    """Left and right wall of every cell, band by band (the rows for axis 0, the columns for 1).

    Each band's own lattice is kept only where it agrees with a straight-line trend over all
    bands (a turned or sheared tray shifts the bands linearly): a band whose walls are hidden
    by leaves, or read off a speck, takes the trend's lattice instead."""
    profiles = _profiles(weighted, valid, axis, [_band(across, b) for b in range(across.n)])
    offsets, pitches = _fit_lattices(profiles, lattice, half_wall, 0.15, 0.03, anchored=True)
    if across.n >= 3:
        index = np.arange(across.n, dtype=np.float64)
        offsets = _robust_trend(index, offsets, 0.06 * lattice.pitch)
        pitches = _robust_trend(index, pitches, 0.01 * lattice.pitch)
    return _cell_shifts(profiles, offsets, pitches, lattice.n, half_wall)


def _robust_trend(x: np.ndarray, y: np.ndarray, tolerance: float) -> np.ndarray:
    """y where it lies within `tolerance` of its robust straight-line fit over x, the fit elsewhere."""
    keep = np.ones(len(x), dtype=bool)
    for _ in range(3):
        slope, intercept = np.polyfit(x[keep], y[keep], 1)
        residual = np.abs(y - (intercept + slope * x))
        new_keep = residual <= max(tolerance, 2.5 * 1.4826 * float(np.median(residual)))
        if new_keep.sum() < 2 or (new_keep == keep).all():
            break
        keep = new_keep
    trend = intercept + slope * x
    return np.where(np.abs(y - trend) <= tolerance, y, trend)


def _cell_shifts(profiles: np.ndarray, offsets: np.ndarray, pitches: np.ndarray, n: int, half_wall: float) -> np.ndarray:
    """Per band (row of `profiles`, its lattice offset and pitch), the left and right wall of
    every cell along it: the lattice's, each cell then moved by up to 0.05 pitch to where its
    own two walls are, when that clearly fits better."""
    walls = offsets[:, None] + pitches[:, None] * np.arange(n + 1)
    limits = 0.05 * pitches
    counts = np.array([max(3, int(2 * limit / 0.25) | 1) for limit in limits])
    chosen = np.zeros((len(profiles), n))
    for count in np.unique(counts):  # bands of (nearly) one pitch: one group
        group = np.flatnonzero(counts == count)
        shifts = np.linspace(-limits[group], limits[group], count, axis=1)
        cumulative = _cumulative(profiles[group])
        left = walls[group, :-1, None] + shifts[:, None, :]
        right = walls[group, 1:, None] + shifts[:, None, :]
        left_means, _ = _interval_means(cumulative, left - half_wall, left + half_wall)
        right_means, _ = _interval_means(cumulative, right - half_wall, right + half_wall)
        inner_means, _ = _interval_means(cumulative, left + half_wall, right - half_wall)
        # a wall band cut off by the region gives no evidence: score the cell on the other one
        walls_mean = np.where(np.isnan(left_means), right_means, np.where(np.isnan(right_means), left_means, (left_means + right_means) / 2))
        score = np.nan_to_num(walls_mean - inner_means, nan=-np.inf)
        best = np.argmax(score, axis=2)
        with np.errstate(invalid="ignore"):  # a band with no view at all: -inf - -inf, dropped by isfinite below
            gain = np.take_along_axis(score, best[..., None], axis=2)[..., 0] - score[..., count // 2]
        # a small gain is noise (perlite, a leaf edge): keep the band's lattice there
        picked = np.take_along_axis(shifts, best, axis=1)
        chosen[group] = np.where(np.isfinite(gain) & (gain > _CELL_GAIN), picked, 0.0)
    out = np.empty((len(profiles), 2 * n))
    out[:, 0::2] = walls[:, :-1] + chosen
    out[:, 1::2] = walls[:, 1:] + chosen
    return out


def _wall_and_middle_masks(shape: tuple[int, int], lat_x: Lattice, lat_y: Lattice, half_x: float,
                           half_y: float) -> tuple[np.ndarray, np.ndarray]:
    """The pixels on the lattice's wall lines inside the grid, and those in the middle half of its openings."""
    height, width = shape

    def bands(lattice: Lattice, half: float, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        position = np.arange(size) + 0.5
        walls = lattice.walls()
        on_wall = (np.abs(position[:, None] - walls[None, :]) <= half).any(axis=1)
        phase = (position - lattice.offset) / lattice.pitch
        inside = (phase >= 0) & (phase <= lattice.n)
        middle = inside & (np.abs(np.mod(phase, 1.0) - 0.5) <= 0.25)
        return on_wall, middle, inside

    wall_x, middle_x, inside_x = bands(lat_x, half_x, width)
    wall_y, middle_y, inside_y = bands(lat_y, half_y, height)
    on_walls = (wall_y[:, None] | wall_x[None, :]) & (inside_y[:, None] & inside_x[None, :])
    middles = (middle_y[:, None] & middle_x[None, :]) & ~(wall_y[:, None] | wall_x[None, :])
    return on_walls, middles


def _grid_contrast(wall: np.ndarray, valid: np.ndarray, lat_x: Lattice, lat_y: Lattice, half_x: float, half_y: float) -> float:
    """(median wallness on the wall lines - median in the middle of the openings) / spread in the middles.

    Only the middle half of each opening counts: trays with thick walls (foam) have openings
    smaller than the spec's cell top, and their rims must not count as substrate."""
    on_walls, middles = _wall_and_middle_masks(wall.shape, lat_x, lat_y, half_x, half_y)
    good = valid > 0
    walls = wall[on_walls & good]
    openings = wall[middles & good]
    if len(walls) < 20 or len(openings) < 20:
        return 0.0
    return float((np.median(walls) - np.median(openings)) / (np.std(openings) + 0.1))


def _walls_are_the_plant(plant: np.ndarray, fit: _WallFit) -> bool:
    """Whether a fit made with plant pixels as evidence put its walls on them: most of its wall lines read as plant, and
    more of them than of its openings' middles (a green tray). Large plants in pots with no shared walls leave soil
    and rims between them, where such a fit lays its "walls": not the plant."""
    on_walls, middles = _wall_and_middle_masks(plant.shape, fit.lat_x, fit.lat_y, fit.half_wall_x, fit.half_wall_y)
    if not on_walls.any() or not middles.any():
        return False
    on_plant = float(plant[on_walls].mean())
    return on_plant >= _PLANT_WALLS_SHARE_MIN and on_plant > float(plant[middles].mean())
