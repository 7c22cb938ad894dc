"""Leaf segmentation and per-cell leaf features.

The segmentation is the classical one of the papers: the excess-green grey image 2G-R-B
clipped at 0 (Fu et al., Agronomy 2022, eq. 1; ExG in Liu, Xu & Jiang, AgriEngineering 2024),
a Gaussian blur, Otsu's threshold over the tray (AgriEngineering 2024 chose Otsu over an
adaptive threshold), and a morphological opening that removes specks (5x5 in Agronomy 2022
at 0.36 mm/px, i.e. 1.8 mm; here scaled to the image).

Otsu always splits a histogram in two, even on a tray with no plant at all, where it would
cut the substrate's faint green noise; a floor on the threshold (`leaf_exg_min`) stops that.
Moss and algae are green but dark and fine-grained: below the leaf level, and what the opening
leaves of it is measured as `moss_fraction` rather than counted as leaf.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

_EXG_MATRIX = np.array([[-1.0, 2.0, -1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], dtype=np.float32)  # B, G, R
_EXG_BAND_ROWS = 64
_GREENS_MATRIX = np.array([[-1.0, 1.0, 0.0], [0.0, 1.0, -1.0], [-1.0, 2.0, -1.0]], dtype=np.float32)  # G-B, G-R, ExG
# Gaussian kernel side: 1 mm (5 px at the IEEE Access camera's 0.21 mm/px), so a 2 mm cotyledon
# keeps its colour at any resolution.
_BLUR_MM = 1.0
# Least mean hue (OpenCV 0..180, yellow 30) of a second-look blob: chlorotic leaves are yellow,
# vermiculite and peat fibres orange to brown.
_LEAF_HUE_MIN = 22.0


@dataclass(frozen=True)
class LeafMask:
    """The leaf mask and blurred excess green over a window of the rectified tray (the cell grid
    and a margin: the margin keeps blur and opening exact inside the grid)."""

    mask: np.ndarray  # uint8, 255 = leaf
    exg: np.ndarray  # uint8 blurred excess green
    threshold: float  # the ExG level used (Otsu, or the floor)
    otsu: float  # Otsu's level before the floor
    origin: tuple[int, int] = (0, 0)  # x, y of the window in the rectified tray

    def crop(self, array: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
        """`array` (mask or exg) under `box` (x0, y0, x1, y1 in the rectified tray): a view."""
        x0, y0, x1, y1 = box
        ox, oy = self.origin
        return array[max(0, y0 - oy) : max(0, y1 - oy), max(0, x0 - ox) : max(0, x1 - ox)]


def excess_green(image_bgr: np.ndarray) -> np.ndarray:
    """2G - R - B, saturated to 0..255 (negative values, i.e. not green, become 0).

    As a 3 -> 3 channel transform, whose 8-bit path is OpenCV's fixed-point one (the 3 -> 1
    transform takes a float path three times slower); integer weights keep it exact, and the
    first channel is the one asked for. Done a band of rows at a time through one small
    scratch image, which stays in the cache, instead of a full-size three-channel copy."""
    height, width = image_bgr.shape[:2]
    exg = np.empty((height, width), dtype=np.uint8)
    scratch = np.empty((min(height, _EXG_BAND_ROWS), width, 3), dtype=np.uint8)
    for top in range(0, height, _EXG_BAND_ROWS):
        rows = min(_EXG_BAND_ROWS, height - top)
        cv2.transform(image_bgr[top : top + rows], _EXG_MATRIX, dst=scratch[:rows])
        cv2.extractChannel(scratch[:rows], 0, dst=exg[top : top + rows])
    return exg


def leaf_mask(
    image_bgr: np.ndarray,
    *,
    px_per_mm: float,
    leaf_exg_min: float,
    opening_mm: float,
    region: tuple[int, int, int, int] | None = None,
    openings: list[tuple[int, int, int, int]] | None = None,
) -> LeafMask:
    """Leaf pixels of the rectified tray; Otsu's level is taken over `region` (x0, y0, x1, y1:
    the cell grid), so the background beyond the tray does not shift it. Where most of the grid's
    wall pixels (outside the cell `openings`, boxes inside `region`) pass that level, the walls are
    green plastic and set it, between the substrate and themselves, above pale and weak seedlings'
    green: it is taken over the openings alone. Only `region` and a margin wider than the blur and
    the opening reach are computed (nothing outside is asked for)."""
    blur = _blur_kernel_px(px_per_mm)
    size = opening_kernel_px(px_per_mm, opening_mm)
    height, width = image_bgr.shape[:2]
    if region is None:
        window = (0, 0, width, height)
    else:
        pad = blur + 2 * size + 2
        window = (max(0, region[0] - pad), max(0, region[1] - pad), min(width, region[2] + pad), min(height, region[3] + pad))
    wx0, wy0, wx1, wy1 = window
    tray = image_bgr[wy0:wy1, wx0:wx1]
    exg = in_bands(wy1 - wy0, blur // 2, lambda lo, hi: cv2.GaussianBlur(excess_green(tray[lo:hi]), (blur, blur), 0))
    sample = exg if region is None else exg[region[1] - wy0 : region[3] - wy0, region[0] - wx0 : region[2] - wx0]
    otsu = _otsu(sample if sample.size else exg)
    threshold = max(otsu, float(leaf_exg_min))
    if region is not None and openings and _walls_read_as_leaf(exg, (wx0, wy0), region, openings, threshold):
        otsu = _otsu(np.concatenate([exg[y0 - wy0 : y1 - wy0, x0 - wx0 : x1 - wx0].ravel() for x0, y0, x1, y1 in openings])[None, :])
        threshold = max(otsu, float(leaf_exg_min))
    if size > 1:
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (size, size))
        mask = in_bands(len(exg), 2 * size, lambda lo, hi: cv2.morphologyEx(
            cv2.threshold(exg[lo:hi], threshold, 255, cv2.THRESH_BINARY)[1], cv2.MORPH_OPEN, kernel))
    else:
        _, mask = cv2.threshold(exg, threshold, 255, cv2.THRESH_BINARY)
    return LeafMask(mask, exg, threshold, otsu, (wx0, wy0))


def _otsu(values: np.ndarray) -> float:
    level, _ = cv2.threshold(values, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    return float(level)


def _walls_read_as_leaf(exg: np.ndarray, origin: tuple[int, int], region: tuple[int, int, int, int],
                        openings: list[tuple[int, int, int, int]], threshold: float) -> bool:
    """Whether most of the grid's wall pixels (in `region`, outside the `openings`) pass `threshold`, in `exg` (a window
    of the view whose top-left corner lies at `origin`)."""
    x0, y0 = origin
    walls = np.full((region[3] - region[1], region[2] - region[0]), 255, dtype=np.uint8)
    for bx0, by0, bx1, by1 in openings:
        walls[by0 - region[1] : by1 - region[1], bx0 - region[0] : bx1 - region[0]] = 0
    inside = exg[region[1] - y0 : region[3] - y0, region[0] - x0 : region[2] - x0]
    above = cv2.bitwise_and(cv2.compare(inside, threshold, cv2.CMP_GE), walls)
    return 2 * cv2.countNonZero(above) > cv2.countNonZero(walls) > 0


def in_bands(height: int, reach: int, rows_of, band_rows: int = 128):
    """An image filtered a band of rows at a time, so that its intermediates stay in the cache:
    `rows_of(lo, hi)` filters rows lo..hi of the input into one image (or a tuple of them), and
    a row of the output depends on input rows at most `reach` away, so each band is worked out
    with that many rows around it: the result is the same as filtering the whole image."""
    outs = None
    for top in range(0, height, band_rows):
        bottom = min(height, top + band_rows)
        lo, hi = max(0, top - reach), min(height, bottom + reach)
        parts = rows_of(lo, hi)
        parts = parts if isinstance(parts, tuple) else (parts,)
        if outs is None:
            outs = tuple(np.empty((height,) + part.shape[1:], dtype=part.dtype) for part in parts)
        for out, part in zip(outs, parts, strict=True):
            out[top:bottom] = part[top - lo : bottom - lo]
    return outs if len(outs) > 1 else outs[0]


def add_pale_leaves(
    image_bgr: np.ndarray,
    leaf: LeafMask,
    box: tuple[int, int, int, int],
    *,
    opening_px: int,
    level: float,
    green_min: float,
    min_area_px: float,
    grow: bool,
) -> int:
    """A second look at one cell with little leaf: pale or small seedlings sit below Otsu's
    level, which the tray's healthy plants set. Blobs above the lower `level` that survive the
    opening join the cell's leaf mask if their hue is leaf-like (not the orange of vermiculite)
    and they are clearly green (G above both R and B by `green_min` on average) or, a chlorotic
    seedling being yellow, at least `min_area_px` (bigger than a speck). Blobs that hold leaf
    already are that leaf's blurred rim and stay out, unless `grow` (the cell has next to no
    leaf: what was found is the greenest bit of a pale seedling). Returns the px added."""
    exg = leaf.crop(leaf.exg, box)
    if exg.size == 0 or cv2.minMaxLoc(exg)[1] < level:
        return 0
    _, low = cv2.threshold(exg, level, 255, cv2.THRESH_BINARY)
    if opening_px > 1:
        low = cv2.morphologyEx(low, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_RECT, (opening_px, opening_px)))
    count, labels = cv2.connectedComponents(low, connectivity=8)
    if count <= 1:
        return 0
    # colour statistics over the blobs' own pixels only (a few hundred, not the whole cell)
    ys, xs = np.nonzero(labels)
    blob = labels[ys, xs]
    x0, y0 = box[0], box[1]
    pixels = image_bgr[ys + y0, xs + x0]
    sizes = np.bincount(blob, minlength=count)
    channels = pixels.astype(np.int16)
    greener = (channels[:, 1] - np.maximum(channels[:, 2], channels[:, 0])).astype(np.float64)
    mean_green = np.bincount(blob, weights=greener, minlength=count) / np.maximum(sizes, 1)
    hue = cv2.cvtColor(pixels.reshape(-1, 1, 3), cv2.COLOR_BGR2HSV)[:, 0, 0].astype(np.float64)
    mean_hue = np.bincount(blob, weights=hue, minlength=count) / np.maximum(sizes, 1)
    keep = (mean_hue >= _LEAF_HUE_MIN) & ((mean_green >= green_min) | (sizes >= min_area_px))
    mask = leaf.crop(leaf.mask, box)
    on_leaf = mask[ys, xs] > 0
    if not grow:
        keep &= ~(np.bincount(blob[on_leaf], minlength=count) > 0)
    keep[0] = False
    if not keep.any():
        return 0
    added = keep[blob] & ~on_leaf
    mask[ys[added], xs[added]] = 255
    return int(added.sum())


def opening_kernel_px(px_per_mm: float, opening_mm: float) -> int:
    """Kernel side of `opening_mm` at this scale (at least 2 px; 1 = no opening)."""
    if opening_mm <= 0:
        return 1
    return max(2, int(round(opening_mm * px_per_mm)))


def _blur_kernel_px(px_per_mm: float) -> int:
    return max(3, int(round(_BLUR_MM * px_per_mm)) | 1)


def cell_features(leaf: LeafMask, box: tuple[int, int, int, int], mm_per_px: float) -> dict[str, float]:
    """Leaf area (px, mm^2), leaf fraction, largest component, centroid offset from the box
    centre and green on the box border (a neighbour's leaves reaching in)."""
    mask = leaf.crop(leaf.mask, box)
    height, width = mask.shape
    area_px = height * width
    largest = border_leaf = components = 0
    offset_mm = 0.0
    ring = max(2, round(0.04 * min(height, width)))  # the border ring: the box less its inside
    border_px = max(0, 2 * ring * (height + width) - 4 * ring * ring)
    leaf_px = cv2.countNonZero(mask) if area_px else 0
    if leaf_px:
        # one labelling gives the area and the centroid of every component: the cell's
        # centroid is their area-weighted mean
        labels_16u = area_px < 4 * 65535  # 8-connected components of a cell: at most a quarter of its px
        _, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=cv2.CV_16U if labels_16u else cv2.CV_32S)
        areas = stats[1:, cv2.CC_STAT_AREA]
        largest, components = int(areas.max()), len(areas)
        cx, cy = areas @ centroids[1:] / leaf_px
        offset_mm = math.hypot(cx - width / 2, cy - height / 2) * mm_per_px
        if border_px:
            border_leaf = leaf_px - cv2.countNonZero(mask[ring : height - ring, ring : width - ring])
    return {
        "leaf_area_px": leaf_px,
        "leaf_area_mm2": leaf_px * mm_per_px * mm_per_px,
        "leaf_fraction": leaf_px / area_px if area_px else 0.0,
        "largest_component_px": largest,
        "centroid_offset_mm": offset_mm,
        "border_green_fraction": border_leaf / border_px if border_px else 0.0,
        "border_leaf_share": border_leaf / leaf_px if leaf_px else 0.0,
        "leaf_components": components,
        "cell_area_px": area_px,
    }


def leaf_colour(image_bgr: np.ndarray, leaf: LeafMask, box: tuple[int, int, int, int]) -> dict[str, float]:
    """Hue, saturation and value (OpenCV scales: 0..180, 0..255, 0..255) of the mean colour of the
    cell's leaf pixels: what tells a leaf from moss or a stain, and a tray's leaves from the
    renderer's (all 0 when the cell has no leaf)."""
    mask = leaf.crop(leaf.mask, box)
    x0, y0 = box[0], box[1]
    pixels = image_bgr[y0 : y0 + mask.shape[0], x0 : x0 + mask.shape[1]]
    if mask.size == 0 or cv2.countNonZero(mask) == 0:
        return {"leaf_hue": 0.0, "leaf_saturation": 0.0, "leaf_value": 0.0}
    blue, green, red, _ = cv2.mean(pixels, mask=mask)
    mean = np.array([[[blue, green, red]]], dtype=np.float32) / 255.0
    hue, saturation, value = cv2.cvtColor(mean, cv2.COLOR_BGR2HSV)[0, 0]
    return {"leaf_hue": float(hue) / 2.0, "leaf_saturation": float(saturation) * 255.0, "leaf_value": float(value) * 255.0}


def moss_fractions(view_bgr: np.ndarray, boxes_px: np.ndarray, leaf_exg: float, green_min: float) -> np.ndarray:
    """Per box: the share of pixels that are green (G above both R and B by `green_min`) but
    below the leaf level and off the leaves' rims. Measured on a small view: it is a share.

    Excess green alone cannot tell moss from the yellow of perlite specks (2G-R-B is high for
    both); asking G to exceed R as well as B can."""
    # G-B, G-R and 2G-R-B, each saturated to 0..255, in one fixed-point pass
    greens = cv2.transform(view_bgr, _GREENS_MATRIX)
    least = math.ceil(green_min)  # integer values: at least green_min is at least its ceiling
    green = cv2.inRange(greens, (least, least, 0), (255, 255, 255))
    # integer ExG >= leaf_exg, i.e. above the next integer down from it
    _, leaves = cv2.threshold(cv2.extractChannel(greens, 2), math.ceil(leaf_exg) - 1, 255, cv2.THRESH_BINARY)
    off_leaves = cv2.bitwise_not(cv2.dilate(leaves, np.ones((3, 3), np.uint8)))
    _, moss = cv2.threshold(cv2.bitwise_and(green, off_leaves), 0, 1, cv2.THRESH_BINARY)
    integral = cv2.integral(moss)
    height, width = moss.shape
    boxes = np.rint(boxes_px).astype(int)
    x0, x1 = np.clip(boxes[:, 0], 0, width), np.clip(boxes[:, 2], 0, width)
    y0, y1 = np.clip(boxes[:, 1], 0, height), np.clip(boxes[:, 3], 0, height)
    total = integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]
    area = (x1 - x0) * (y1 - y0)
    return np.where((x1 > x0) & (y1 > y0), total / np.maximum(area, 1), 0.0)



# The colour look (leaves of any plant colour, where excess green sees none). A pixel differs from
# the cell's substrate (the median of the cell's inside, in Lab) when
# - its chroma (a*, b*) lies at least `_CHROMA_MIN` from the substrate's, and `_CHROMA_SPREAD_K` times
#   the tray's substrate texture (coir fibres and perlite vary more than peat does; at most
#   `_CHROMA_MAX`), and its hue is a leaf's other than yellow (`_CHROMA_HUES`: the orange to yellow of
#   vermiculite, perlite and coir grains stays out): teal, glaucous, blue- and yellow-green leaves; or
#   its hue is magenta through red (`RED_LEAF_HUES`; the orange-brown of peat and coir, 0-27, stays
#   out): red and purple leaves (anthocyanin: red lettuce, red cabbage, beet, amaranth), whose excess
#   green is negative. Such a pixel is darker than `_RED_VALUE_MAX` or at least `_RED_SATURATION_MIN`
#   saturated: pale perlite and foam under a warm-magenta white balance (or grow lights) turn a bright,
#   weakly saturated pink (rendered: the recipe's tray 15 of seed 5300, blobs of value 170-234 and
#   saturation 81-98; red leaves of the tests' red look, seed 9100, 79-179 and 81-200, those above
#   value 170 saturated 133-181: both bounds were read off these two, then checked on seeds 9200 and
#   9400 and the real photographs). A red pixel at least `_RED_RELAXED_SATURATION_MIN` saturated needs
#   only `_CHROMA_MIN` of chroma, whatever the tray's texture: the texture is perlite, vermiculite,
#   coir fibres and peat, orange to grey, never saturated magenta-red, while a red leaf darkened on
#   dark peat or in a shaded corner lies only 9-14 from the peat in Lab chroma (Lab compresses chroma
#   as it darkens), under the 15-21 that three times the texture asks (rendered: red looks of seeds
#   9322 and 9500; greyish-pink grains of a pale 200-cell tray of seed 5400, blobs saturated 11-26,
#   stay out; bound read off those, checked on the other seeds and the real photographs); or
# - it is lighter than the substrate by `_LIGHT_MIN` and `_LIGHT_SPREAD_K` times the texture (at most
#   `_LIGHT_MAX`: a mottled substrate's grains are no reason to miss a white leaf), with a
#   leaf hue (`_PALE_HUES`, from yellow) and at least `_PALE_SATURATION_MIN` of saturation: near-white
#   chlorotic leaves (white perlite and foam have next to none).
# Then blobs are kept that may be a seedling's: each look's opened blobs of at least its share of
# the cell (`_CHROMA_BLOB_MIN`, `_PALE_BLOB_MIN`: a pale grain of perlite is the size of a small
# pale leaf, a coloured one is rare), their centroid in the middle `2 * _COLOUR_CENTRE` of the cell
# each way, none reaching into the cell's outer `_COLOUR_RING`: a wall the grid cut into the box (a cream
# foam is as pale and yellow as a chlorotic leaf) or a neighbour's leaf comes in from the edge. Set on rendered trays only (tests/unseen_looks.py with
# a seed other than the tests', and the standard look), never on real photographs.
_CHROMA_MIN = 8.0
_CHROMA_SPREAD_K = 3.0
_CHROMA_MAX = 24.0
_CHROMA_HUES = (28, 118)
RED_LEAF_HUES = (125, 179)  # the evidence rule reads a leaf of these hues as leaf-coloured too
_RED_VALUE_MAX = 170
_RED_SATURATION_MIN = 120
_RED_RELAXED_SATURATION_MIN = 40
_CHROMA_BLOB_MIN = 0.004
_LIGHT_MIN = 30.0
_LIGHT_SPREAD_K = 3.0
_LIGHT_MAX = 60.0
_PALE_HUES = (22, 118)
_PALE_SATURATION_MIN = 20
_PALE_BLOB_MIN = 0.008
_COLOUR_CENTRE = 0.35
_COLOUR_RING = 0.08
COLOUR_OPENING_MM = 0.6  # thinner than the leaf mask's: an elongated pale leaf is 2-3 px wide in a 55 px cell
_SAMPLES_PER_SIDE = 7  # per cell, a 7 x 7 lattice of the inside samples the substrate's texture


@dataclass(frozen=True)
class Substrate:
    """The tray's substrate as the colour looks see it: per cell the Lab median (L, a, b) of a lattice
    of its inside, and the tray's texture (the median over the cells of the lattice's median distance
    from its cell's median, in chroma and in lightness). A leaf holds less than half of almost every
    cell, so the medians are the substrate's."""

    medians: np.ndarray  # (cells, 3) uint8-scale L, a, b
    chroma_spread: float
    light_spread: float


def substrate(image_bgr: np.ndarray, boxes_px: np.ndarray) -> Substrate:
    """The Substrate of the cells under `boxes_px` (x0, y0, x1, y1), from 49 pixels a cell."""
    boxes = np.asarray(boxes_px, dtype=np.float64).reshape(-1, 4)
    if len(boxes) == 0:
        return Substrate(np.zeros((0, 3)), 0.0, 0.0)
    steps = (np.arange(_SAMPLES_PER_SIDE) + 0.5) / _SAMPLES_PER_SIDE * (1 - 2 * _COLOUR_RING) + _COLOUR_RING
    xs = boxes[:, 0:1] + steps[None, :] * (boxes[:, 2:3] - boxes[:, 0:1])
    ys = boxes[:, 1:2] + steps[None, :] * (boxes[:, 3:4] - boxes[:, 1:2])
    height, width = image_bgr.shape[:2]
    xi = np.clip(xs.astype(int), 0, width - 1)[:, None, :].repeat(_SAMPLES_PER_SIDE, axis=1)
    yi = np.clip(ys.astype(int), 0, height - 1)[:, :, None].repeat(_SAMPLES_PER_SIDE, axis=2)
    pixels = image_bgr[yi.reshape(-1), xi.reshape(-1)].reshape(-1, 1, 3)
    lab = cv2.cvtColor(pixels, cv2.COLOR_BGR2LAB).reshape(len(boxes), -1, 3)
    middle = lab.shape[1] // 2  # 49 samples: the 25th is the median
    medians = np.partition(lab, middle, axis=1)[:, middle].astype(np.int16)
    offsets = lab.astype(np.int16) - medians[:, None, :]
    chroma = np.sqrt((offsets[..., 1] ** 2 + offsets[..., 2] ** 2).astype(np.float32))
    light = np.abs(offsets[..., 0])
    return Substrate(medians, float(np.median(np.partition(chroma, middle, axis=1)[:, middle])),
                     float(np.median(np.partition(light, middle, axis=1)[:, middle])))


@dataclass(frozen=True)
class CellColour:
    """One cell's colour, converted once for both colour looks: Lab and HSV channels (uint8, OpenCV
    scales), its substrate's Lab and the tray's substrate texture (Substrate), and the ring's width."""

    light: np.ndarray
    a: np.ndarray
    b: np.ndarray
    hue: np.ndarray
    saturation: np.ndarray
    value: np.ndarray
    substrate: tuple[int, int, int]  # L, a, b
    spread: tuple[float, float]  # chroma, lightness
    ring: int


def cell_colour(image_bgr: np.ndarray, box: tuple[int, int, int, int], tray: Substrate, index: int) -> CellColour | None:
    """The colour of cell `index` under `box` (None when the box holds no inside)."""
    x0, y0, x1, y1 = box
    cell = image_bgr[y0:y1, x0:x1]
    height, width = cell.shape[:2]
    ring = max(2, round(_COLOUR_RING * min(height, width)))
    if height <= 2 * ring or width <= 2 * ring:
        return None
    hue, saturation, value = cv2.split(cv2.cvtColor(cell, cv2.COLOR_BGR2HSV))
    light, a, b = cv2.split(cv2.cvtColor(cell, cv2.COLOR_BGR2LAB))
    light0, a0, b0 = (int(round(float(v))) for v in tray.medians[index])
    return CellColour(light, a, b, hue, saturation, value, (light0, a0, b0), (tray.chroma_spread, tray.light_spread), ring)


def add_colour_leaves(colour: CellColour, leaf: LeafMask, box: tuple[int, int, int, int], *, opening_px: int,
                      look: str) -> int:
    """A look at one cell for leaves of any colour (chlorotic near-white, glaucous or teal blue-green,
    red and purple leaves have little or no excess green): the pixels that differ from the cell's own substrate
    (`colour`: cell_colour of the cell; `look` "chroma" or "pale": the module constants above),
    opened as the leaf mask is, in seedling-sized blobs in
    the middle of the cell, replace the cell's leaf mask. Whether what is left is a seedling is the
    evidence rule's to judge (compact, centred, leaf hue, not moss). Returns the leaf px now in the
    cell (0: the mask is left as it was)."""
    mask = leaf.crop(leaf.mask, box)
    if mask.shape != colour.hue.shape:
        return 0
    height, width = mask.shape
    ring = colour.ring
    light0, a0, b0 = colour.substrate
    spread = colour.spread
    # all in 8-bit OpenCV operations (255 = true): a few microseconds each on a cell
    if look == "chroma":
        level = min(_CHROMA_MAX, max(_CHROMA_MIN, _CHROMA_SPREAD_K * spread[0]))
        da, db = cv2.absdiff(colour.a, a0), cv2.absdiff(colour.b, b0)
        squared = cv2.add(cv2.multiply(da, da, dtype=cv2.CV_16U), cv2.multiply(db, db, dtype=cv2.CV_16U))  # saturates at 65535
        red = cv2.bitwise_and(cv2.inRange(colour.hue, RED_LEAF_HUES[0], RED_LEAF_HUES[1]),
                              cv2.bitwise_or(cv2.compare(colour.value, _RED_VALUE_MAX, cv2.CMP_LE),
                                             cv2.compare(colour.saturation, _RED_SATURATION_MIN, cv2.CMP_GE)))
        hues = cv2.bitwise_or(cv2.inRange(colour.hue, _CHROMA_HUES[0], _CHROMA_HUES[1]), red)
        found = cv2.bitwise_and(cv2.compare(squared, math.ceil(level * level), cv2.CMP_GE), hues)
        saturated_red = cv2.bitwise_and(red, cv2.compare(colour.saturation, _RED_RELAXED_SATURATION_MIN, cv2.CMP_GE))
        found = cv2.bitwise_or(found, cv2.bitwise_and(cv2.compare(squared, math.ceil(_CHROMA_MIN * _CHROMA_MIN), cv2.CMP_GE),
                                                      saturated_red))
        least, edge = _CHROMA_BLOB_MIN, False
    else:
        level = min(_LIGHT_MAX, max(_LIGHT_MIN, _LIGHT_SPREAD_K * spread[1]))
        lighter = cv2.compare(colour.light, min(255, light0 + math.ceil(level)), cv2.CMP_GE)
        coloured = cv2.bitwise_and(cv2.compare(colour.saturation, _PALE_SATURATION_MIN, cv2.CMP_GE),
                                   cv2.inRange(colour.hue, _PALE_HUES[0], _PALE_HUES[1]))
        found = cv2.bitwise_and(lighter, coloured)
        least, edge = _PALE_BLOB_MIN, True
    least_px = least * height * width
    if cv2.countNonZero(found) < least_px:
        return 0
    if not edge:  # a coloured blob is cut at the ring; a pale one reaching it is the wall's (below)
        found[:ring] = 0
        found[height - ring :] = 0
        found[:, :ring] = 0
        found[:, width - ring :] = 0
    if opening_px > 1:
        found = cv2.morphologyEx(found, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_RECT, (opening_px, opening_px)))
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(found, connectivity=8)
    left, top = stats[1:, cv2.CC_STAT_LEFT], stats[1:, cv2.CC_STAT_TOP]
    right, bottom = left + stats[1:, cv2.CC_STAT_WIDTH], top + stats[1:, cv2.CC_STAT_HEIGHT]
    inside = (left >= ring) & (top >= ring) & (right <= width - ring) & (bottom <= height - ring)
    keep = np.zeros(count, dtype=bool)
    keep[1:] = ((stats[1:, cv2.CC_STAT_AREA] >= least_px) & (inside | (not edge))
                & (np.abs(centroids[1:, 0] - width / 2) <= _COLOUR_CENTRE * width)
                & (np.abs(centroids[1:, 1] - height / 2) <= _COLOUR_CENTRE * height))
    if not keep.any():
        return 0
    mask[:] = np.where(keep[labels], 255, 0).astype(np.uint8)
    return cv2.countNonZero(mask)
