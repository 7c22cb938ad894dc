"""Seedlings placed in their cells at their true size and drawn onto the rectified canvas.

Placing scales a grown plant so that its rasterised leaf area is the truth's `size_frac` of the
cell box, keeps a plant that should not cross inside its box (moving it towards the centre before
shrinking it), and stretches one leaf over the wall when it should cross. Drawing works in a patch
around the plant: soft shadow on the substrate, leaves in order with midribs, shadows of upper
leaves on lower ones, margins darker than the blade; the plant's own mask gives its area.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from scene.plants import LeafOutline, Plant, fall_over, hsv_to_bgr
from scene.truth import CellTruth

SHIFT_BITS = 4
SHIFT = 1 << SHIFT_BITS
FIT_LIMIT = 0.47  # a plant that should not cross stays within this share of the pitch from the cell centre


class _InMillimetres:
    """`leaf.NAME_mm`: the unit outline's NAME scaled and moved into the tray, computed once on first use."""

    def __set_name__(self, owner, name: str) -> None:
        self.name, self.part = name, name.removesuffix("_mm")

    def __get__(self, leaf, owner=None):
        if leaf is None:
            return self
        value = leaf.origin_mm + leaf.scale_mm * getattr(leaf.unit, self.part)
        leaf.__dict__[self.name] = value
        return value


@dataclass
class PlacedLeaf:
    """A leaf in tray millimetres; its outlines are computed when first asked for (most placements are
    only measured by their margin)."""

    unit: LeafOutline  # in plant units, leaning already applied
    scale_mm: float
    origin_mm: np.ndarray
    bgr: tuple[float, float, float]
    length_mm: float
    width_mm: float

    polygon_mm = _InMillimetres()
    midrib_mm = _InMillimetres()
    lit_half_mm = _InMillimetres()
    inner_mm = _InMillimetres()
    veins_mm = _InMillimetres()


@dataclass(frozen=True)
class PlacedPlant:
    leaves: tuple[PlacedLeaf, ...]
    stem_mm: np.ndarray  # polyline base -> apex
    stem_width_mm: float
    stem_bgr: tuple[float, float, float]
    plug_mm: np.ndarray | None  # polygon of a fallen plug

    def bounds_mm(self) -> tuple[float, float, float, float]:
        points = [leaf.polygon_mm for leaf in self.leaves] + [self.stem_mm]
        if self.plug_mm is not None:
            points.append(self.plug_mm)
        allpts = np.vstack(points)
        return (*allpts.min(axis=0), *allpts.max(axis=0))


def place(
    plant: Plant, scale_mm: float, origin_mm: tuple[float, float], px_per_mm: float, cache: dict | None = None
) -> PlacedPlant:
    """Plant units to tray millimetres: lean about the apex, scale, move the stem base to `origin_mm`.

    `cache` keeps the leaves' leaning unit outlines between calls for the same plant.
    """
    origin = np.asarray(origin_mm, dtype=np.float64)
    cache = {} if cache is None else cache
    leaves = []
    for leaf in plant.leaves:
        samples = int(np.clip(leaf.length * scale_mm * px_per_mm / 3.0, 10, 48)) // 4 * 4
        key = (id(leaf), samples)
        unit = cache.get(key)
        if unit is None:
            unit = cache[key] = LeafOutline(*(_lean(plant, pts) for pts in leaf.outline(samples)))
        width = 2 * leaf.shape.width * leaf.width_scale * leaf.length * scale_mm
        leaves.append(PlacedLeaf(unit, scale_mm, origin, hsv_to_bgr(leaf.hsv), leaf.length * scale_mm, width))
    stem = origin + scale_mm * np.array([[0.0, 0.0], plant.apex])
    return PlacedPlant(tuple(leaves), stem, plant.stem_width * scale_mm, hsv_to_bgr(plant.stem_hsv), None)


def _lean(plant: Plant, points: np.ndarray) -> np.ndarray:
    """A leaning plant: foreshortened along the lean, its leaves carried over by the stem's top."""
    cos_tilt, ux, uy = plant.lean
    flat = points.reshape(-1, 2)
    if cos_tilt < 1.0:
        direction = np.array([ux, uy])
        flat = flat - (1.0 - cos_tilt) * (flat @ direction)[:, None] * direction[None, :]
    return (flat + np.asarray(plant.apex)).reshape(points.shape)


@dataclass(frozen=True)
class CellSite:
    """Where a plant grows: its cell's centre, pitch box, opening and depth (tray mm)."""

    centre_mm: tuple[float, float]
    pitch_mm: tuple[float, float]
    opening_mm: tuple[float, float]
    depth_mm: float


def realise(truth: CellTruth, plant: Plant, site: CellSite, px_per_mm: float, rng: np.random.Generator) -> PlacedPlant:
    """The plant at its true size and place in the tray (millimetres)."""
    centre_mm, pitch_mm = site.centre_mm, site.pitch_mm
    target_px = truth.size_frac * pitch_mm[0] * pitch_mm[1] * px_per_mm**2
    origin = (centre_mm[0] + truth.offset_mm[0], centre_mm[1] + truth.offset_mm[1])
    unit_area = sum(leaf.area() for leaf in plant.leaves) * 0.85
    scale = math.sqrt(target_px / px_per_mm**2 / max(unit_area, 1e-9))
    cache: dict = {}
    for _ in range(3):  # area grows as scale squared, but for anti-aliasing and overlaps: correct once or twice
        area = mask_area_px(place(plant, scale, origin, px_per_mm, cache), px_per_mm)
        ratio = target_px / max(area, 1.0)
        scale *= math.sqrt(ratio)
        if abs(ratio - 1.0) < 0.04:
            break
    if truth.fallen:
        return _fallen(plant, scale, site, px_per_mm, rng)
    if truth.cross_dir_deg is not None:
        plant = _stretch_across(plant, truth.cross_dir_deg, scale, origin, site, rng)
        return place(plant, scale, origin, px_per_mm)
    placed = place(plant, scale, origin, px_per_mm, cache)
    x0, y0, x1, y1 = placed.bounds_mm()
    new_origin, shrink = [], 1.0
    for axis, (low, high) in enumerate(((x0, x1), (y0, y1))):
        limit = FIT_LIMIT * pitch_mm[axis]
        below, above = origin[axis] - low, high - origin[axis]
        lowest, highest = centre_mm[axis] - limit + below, centre_mm[axis] + limit - above
        if lowest <= highest:
            new_origin.append(float(np.clip(origin[axis], lowest, highest)))
        else:
            new_origin.append(centre_mm[axis] + (below - above) / 2 * (2 * limit / (below + above)))
            shrink = min(shrink, 2 * limit / (below + above))
    if shrink < 1.0 or tuple(new_origin) != origin:
        # shrinking about the new origin keeps the plant inside because both extents scale together
        placed = place(plant, scale * shrink, tuple(new_origin), px_per_mm, cache)
    return placed


def _stretch_across(
    plant: Plant,
    cross_dir_deg: float,
    scale: float,
    origin: tuple[float, float],
    site: CellSite,
    rng: np.random.Generator,
) -> Plant:
    """Turn the plant's longest leaf towards the neighbour and lengthen it to reach past the wall."""
    centre_mm, pitch_mm = site.centre_mm, site.pitch_mm
    angle = math.radians(cross_dir_deg)
    dx, dy = math.cos(angle), math.sin(angle)
    apex = (origin[0] + scale * plant.apex[0], origin[1] + scale * plant.apex[1])
    reach = []
    for d, a, c, p in ((dx, apex[0], centre_mm[0], pitch_mm[0]), (dy, apex[1], centre_mm[1], pitch_mm[1])):
        if abs(d) > 1e-6:
            reach.append((p / 2 - math.copysign(1.0, d) * (a - c)) / abs(d))
    edge_mm = min(reach)
    over_mm = float(rng.uniform(0.08, 0.25)) * min(pitch_mm)
    index = max(range(len(plant.leaves)), key=lambda i: plant.leaves[i].length)
    leaf = plant.leaves[index]
    length = (edge_mm + over_mm) / (leaf.foreshorten * scale)
    stretched = replace(
        leaf,
        angle=angle - leaf.bend * 0.5,
        length=max(length, leaf.length),
        width_scale=leaf.width_scale * (leaf.length / max(length, leaf.length)) ** 0.8,
    )
    leaves = list(plant.leaves)
    leaves[index] = stretched
    return replace(plant, leaves=tuple(leaves))


def _fallen(plant: Plant, scale: float, site: CellSite, px_per_mm: float, rng: np.random.Generator) -> PlacedPlant:
    """The plug on its side across the cell, the seedling sticking out sideways from its top end."""
    assert plant.fallen_dir is not None
    d = np.asarray(plant.fallen_dir, dtype=np.float64)
    n = np.array([-d[1], d[0]])
    length = min(site.depth_mm, 0.75 * min(site.pitch_mm))
    width = 0.7 * min(site.opening_mm)
    centre = np.asarray(site.centre_mm) + d * length * float(rng.uniform(0.0, 0.2))
    # a tapered plug: the cavity's shape, wide at the top end where the seedling stands
    corners = [centre + sa * d * length / 2 + sb * n * width / 2 for sa, sb in ((-1, -0.55), (1, -1), (1, 1), (-1, 0.55))]
    top_end = centre + d * length / 2
    placed = place(fall_over(plant, rng), scale, tuple(top_end + d * 0.05 * length), px_per_mm)
    stem = np.vstack([top_end, top_end + d * 0.05 * length])
    return replace(placed, stem_mm=stem, plug_mm=np.array(corners))


def soft_blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur; wide ones on a reduced copy (the result is smooth anyway), same size and type out."""
    if sigma <= 3.0:
        return cv2.GaussianBlur(image, (0, 0), sigma)
    factor = int(sigma / 1.5)
    height, width = image.shape[:2]
    small = cv2.resize(image, (max(1, width // factor), max(1, height // factor)), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigma / factor)
    return cv2.resize(small, (width, height), interpolation=cv2.INTER_LINEAR)


def _fixed(points_mm: np.ndarray, px_per_mm: float, origin_px: tuple[int, int]) -> np.ndarray:
    """Tray mm to fixed-point canvas pixel coordinates for cv2's sub-pixel drawing."""
    px = points_mm * px_per_mm - 0.5 - np.asarray(origin_px, dtype=np.float64)
    return np.round(px * SHIFT).astype(np.int32).reshape(-1, 1, 2)


def _patch(placed: PlacedPlant, px_per_mm: float, margin_px: int) -> tuple[int, int, int, int]:
    x0, y0, x1, y1 = placed.bounds_mm()
    return (
        int(math.floor(x0 * px_per_mm)) - margin_px,
        int(math.floor(y0 * px_per_mm)) - margin_px,
        int(math.ceil(x1 * px_per_mm)) + margin_px + 1,
        int(math.ceil(y1 * px_per_mm)) + margin_px + 1,
    )


def _stem_px(placed: PlacedPlant, px_per_mm: float) -> int:
    return max(1, int(round(placed.stem_width_mm * px_per_mm)))


def draw_mask(placed: PlacedPlant, px_per_mm: float, origin_px: tuple[int, int], size: tuple[int, int]) -> np.ndarray:
    """The plant's own leaves and stem, anti-aliased, uint8 (255 inside)."""
    mask = np.zeros((size[1], size[0]), np.uint8)
    for leaf in placed.leaves:  # one call per leaf: a single call with several polygons cuts holes where they overlap
        cv2.fillPoly(mask, [_fixed(leaf.polygon_mm, px_per_mm, origin_px)], 255, cv2.LINE_AA, SHIFT_BITS)
    if len(placed.stem_mm) >= 2 and np.ptp(placed.stem_mm, axis=0).max() * px_per_mm >= 1.0:
        cv2.polylines(
            mask, [_fixed(placed.stem_mm, px_per_mm, origin_px)], False, 255, _stem_px(placed, px_per_mm), cv2.LINE_AA, SHIFT_BITS
        )
    return mask


def mask_area_px(placed: PlacedPlant, px_per_mm: float) -> int:
    x0, y0, x1, y1 = _patch(placed, px_per_mm, 1)
    mask = draw_mask(placed, px_per_mm, (x0, y0), (x1 - x0, y1 - y0))
    return int(np.count_nonzero(mask >= 128))


@dataclass
class DrawnPlant:
    mask: np.ndarray  # uint8, 255 = own leaf, in the canvas window below
    x0: int
    y0: int


def _paint_leaf(colour: np.ndarray, leaf: PlacedLeaf, poly: np.ndarray, px_per_mm: float, origin, *, lit_side: bool) -> None:
    """One leaf in the colour buffer: margin, blade, the half towards the light, a lighter middle, veins."""
    leaf_px = leaf.width_mm * px_per_mm
    bgr = leaf.bgr
    detailed = leaf_px >= 10
    edge = tuple(c * 0.86 for c in bgr) if detailed else bgr
    cv2.polylines(colour, [poly], True, edge, 2 if detailed else 1, cv2.LINE_8, SHIFT_BITS)
    cv2.fillPoly(colour, [poly], bgr, cv2.LINE_8, SHIFT_BITS)
    if not detailed:
        return
    half = tuple(min(255.0, c * (1.05 if lit_side else 0.95)) for c in bgr)
    cv2.fillPoly(colour, [_fixed(leaf.lit_half_mm, px_per_mm, origin)], half, cv2.LINE_8, SHIFT_BITS)
    middle = tuple(min(255.0, c * 1.04) for c in (half if lit_side else bgr))
    cv2.fillPoly(colour, [_fixed(leaf.inner_mm, px_per_mm, origin)], middle, cv2.LINE_8, SHIFT_BITS)
    vein = tuple(min(255.0, c * 1.07 + 6) for c in bgr)
    thickness = max(1, int(round(leaf_px * 0.03)))
    cv2.polylines(colour, [_fixed(leaf.midrib_mm, px_per_mm, origin)], False, vein, thickness, cv2.LINE_AA, SHIFT_BITS)
    if leaf_px >= 30:
        veins = [_fixed(segment, px_per_mm, origin) for segment in leaf.veins_mm]
        faint = tuple(min(255.0, c * 1.04 + 3) for c in bgr)
        cv2.polylines(colour, veins, False, faint, max(1, thickness // 2), cv2.LINE_AA, SHIFT_BITS)


def draw_plant(
    canvas: np.ndarray,
    placed: PlacedPlant,
    px_per_mm: float,
    light: tuple[float, float],
    rng: np.random.Generator,
    plug_texture=None,
) -> DrawnPlant | None:
    """Composite one plant onto the uint8 BGR canvas; returns its own mask clipped to the canvas."""
    longest_px = max((leaf.length_mm for leaf in placed.leaves), default=1.0) * px_per_mm
    shadow_px = np.array([-light[0], -light[1]]) * max(1.0, 0.06 * longest_px)
    margin = int(abs(shadow_px).max() + 3 * max(1.0, 0.04 * longest_px)) + 3
    x0, y0, x1, y1 = _patch(placed, px_per_mm, margin)
    height, width = canvas.shape[:2]
    cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
    if cx0 >= cx1 or cy0 >= cy1:
        return None
    size = (x1 - x0, y1 - y0)
    origin = (x0, y0)
    region = canvas[cy0:cy1, cx0:cx1].astype(np.float32)
    window = (slice(cy0 - y0, cy1 - y0), slice(cx0 - x0, cx1 - x0))

    if placed.plug_mm is not None and plug_texture is not None:
        plug = np.zeros((size[1], size[0]), np.uint8)
        cv2.fillPoly(plug, [_fixed(placed.plug_mm, px_per_mm, origin)], 255, cv2.LINE_AA, SHIFT_BITS)
        plug_shadow = cv2.GaussianBlur(np.roll(plug, (int(shadow_px[1] * 2), int(shadow_px[0] * 2)), (0, 1)), (0, 0), 2.0)
        region *= (1.0 - 0.5 * plug_shadow[window] / 255.0)[..., None]
        texture = plug_texture(size, rng)[window[0], window[1]]
        a = (plug[window] / 255.0)[..., None].astype(np.float32)
        region += (texture - region) * a

    mask = draw_mask(placed, px_per_mm, origin, size)
    # Soft shadow of the whole plant on what lies below.
    sigma = max(0.8, 0.035 * longest_px)
    offset = np.float32([[1, 0, shadow_px[0]], [0, 1, shadow_px[1]]])
    drop = soft_blur(cv2.warpAffine(mask, offset, size), sigma)
    region *= (1.0 - 0.45 * drop[window] / 255.0)[..., None]

    colour = np.zeros((size[1], size[0], 3), np.uint8)
    zbuf = np.zeros((size[1], size[0]), np.uint8)
    shade = np.zeros((size[1], size[0]), np.uint8)
    stem_px = _stem_px(placed, px_per_mm)
    if len(placed.stem_mm) >= 2:
        cv2.polylines(
            colour, [_fixed(placed.stem_mm, px_per_mm, origin)], False, placed.stem_bgr, stem_px + 1, cv2.LINE_8, SHIFT_BITS
        )
    for z, leaf in enumerate(placed.leaves, start=1):
        poly = _fixed(leaf.polygon_mm, px_per_mm, origin)
        _paint_leaf(colour, leaf, poly, px_per_mm, origin, lit_side=bool(z % 2))
        if z > 1:
            shifted = poly + np.round(shadow_px * 0.6 * SHIFT).astype(np.int32)
            cv2.fillPoly(shade, [shifted], z, cv2.LINE_8, SHIFT_BITS)
        cv2.fillPoly(zbuf, [poly], z, cv2.LINE_8, SHIFT_BITS)
    if longest_px >= 24:  # melt the painted bands into gradients
        colour = cv2.GaussianBlur(colour, (0, 0), float(np.clip(0.005 * longest_px, 0.6, 1.5)))
    overlap = ((shade > zbuf) & (zbuf > 0)).astype(np.float32)
    dome = soft_blur(mask, max(0.8, 0.06 * longest_px)).astype(np.float32) / 255.0
    tone = 0.86 + 0.18 * dome
    tone *= 1.0 - 0.15 * cv2.GaussianBlur(overlap, (0, 0), max(0.8, 0.03 * longest_px))
    leaves = colour[window].astype(np.float32) * tone[window][..., None]
    a = (mask[window].astype(np.float32) / 255.0)[..., None]
    region += (leaves - region) * a
    np.clip(region, 0, 255, out=region)
    canvas[cy0:cy1, cx0:cx1] = region.astype(np.uint8)
    return DrawnPlant(mask[window], cx0, cy0)


def draw_label(
    canvas: np.ndarray, site: CellSite, px_per_mm: float, light: tuple[float, float], rng: np.random.Generator
) -> None:
    """A white plant label stuck in the substrate along a wall, seen from above, with a scrawl of ink."""
    side = rng.normal(0.0, 0.25) + rng.integers(0, 4) * math.pi / 2
    inward = np.array([math.cos(side), math.sin(side)])
    along = np.array([-inward[1], inward[0]])
    reach = 0.5 * min(site.opening_mm)
    width = float(rng.uniform(0.10, 0.16)) * min(site.pitch_mm)
    length = float(rng.uniform(0.45, 0.8)) * reach * 2
    base = np.asarray(site.centre_mm) + inward * reach * 0.72 + along * rng.uniform(-0.2, 0.2) * reach
    tip = 0.6 * width
    outline = [
        (-length / 2, -width / 2),
        (length / 2 - tip, -width / 2),
        (length / 2, 0.0),
        (length / 2 - tip, width / 2),
        (-length / 2, width / 2),
    ]
    polygon = np.array([base + a * along + b * inward for a, b in outline])
    x0 = int(math.floor(polygon[:, 0].min() * px_per_mm)) - 8
    y0 = int(math.floor(polygon[:, 1].min() * px_per_mm)) - 8
    x1 = int(math.ceil(polygon[:, 0].max() * px_per_mm)) + 9
    y1 = int(math.ceil(polygon[:, 1].max() * px_per_mm)) + 9
    height, width_px = canvas.shape[:2]
    if x0 < 0 or y0 < 0 or x1 > width_px or y1 > height:
        return
    size = (x1 - x0, y1 - y0)
    mask = np.zeros((size[1], size[0]), np.uint8)
    cv2.fillPoly(mask, [_fixed(polygon, px_per_mm, (x0, y0))], 255, cv2.LINE_AA, SHIFT_BITS)
    shift = np.float32([[1, 0, -light[0] * 4], [0, 1, -light[1] * 4]])
    shadow = soft_blur(cv2.warpAffine(mask, shift, size), 2.0).astype(np.float32) / 255.0
    region = canvas[y0:y1, x0:x1].astype(np.float32)
    region *= (1.0 - 0.45 * shadow)[..., None]
    face = np.full_like(region, float(rng.uniform(215, 245)))
    for _ in range(int(rng.integers(2, 5))):  # handwriting: short dark strokes along the label
        a, b = rng.uniform(-0.4, 0.3, 2) * length
        offset = rng.uniform(-0.25, 0.25) * width
        stroke = np.array(
            [base + a * along + offset * inward, base + (a + abs(b) * 0.5 + 0.05 * length) * along + offset * inward]
        )
        cv2.polylines(
            face,
            [_fixed(stroke, px_per_mm, (x0, y0))],
            False,
            (40.0, 40.0, 60.0),
            max(1, int(0.25 * width * px_per_mm / 4)),
            cv2.LINE_AA,
            SHIFT_BITS,
        )
    alpha = (mask.astype(np.float32) / 255.0)[..., None]
    region += (face - region) * alpha
    canvas[y0:y1, x0:x1] = np.clip(region, 0, 255).astype(np.uint8)
