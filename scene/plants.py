"""Seedlings as geometry: leaves (outline polygons with a midrib), stems and, for a fallen one, its plug.

A plant is grown in unit coordinates (a fully grown true leaf is 1 long) from its species and age:
a cotyledon pair from emergence, then true leaves one every `days_per_leaf`, each growing with its
own age, on a golden-angle spiral (rosettes flat on long petioles, upright crops on the stem's top,
more raised and foreshortened). The renderer then scales it so its drawn area is the truth's.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from scene.species import LEAF_COLOURS, LEAF_SHAPES, SPECIES, LeafShape
from scene.truth import CellTruth, true_leaf_count

GOLDEN_ANGLE = math.radians(137.508)
LEAF_GROWTH_DAYS = 7.0  # a leaf reaches 63% of its final length this many days after it shows
COTYLEDON_GROWTH_DAYS = 3.0
EMERGENCE_DAY = 4.0


class LeafOutline(NamedTuple):
    polygon: np.ndarray  # the margin, closed
    midrib: np.ndarray  # polyline along the blade
    lit_half: np.ndarray  # one half of the blade (margin to midrib), drawn a little brighter
    inner: np.ndarray  # the blade's middle, drawn a little lighter (the leaf is slightly domed)
    veins: np.ndarray  # lateral veins, (n, 2, 2) segments


@dataclass(frozen=True)
class Leaf:
    base: tuple[float, float]  # where the petiole starts, plant units
    angle: float  # rad, in the tray plane
    length: float
    shape: LeafShape
    foreshorten: float  # cos of the leaf's rise from horizontal
    bend: float  # sideways curve of the midrib, share of the length
    hsv: tuple[float, float, float]  # OpenCV ranges: hue 0..180, s and v 0..255
    width_scale: float = 1.0

    def outline(self, samples: int) -> LeafOutline:
        """The leaf in the plant's frame (arrays of (x, y) points)."""
        s = self.shape
        t = np.linspace(0.0, 1.0, samples)
        half_width = self._half_width(t) * self.length * self.width_scale
        x = self.length * (t - s.notch * np.clip((t - 0.85) / 0.15, 0.0, 1.0) ** 2)
        y = self.bend * self.length * t * t
        centre = np.column_stack([x, y])
        upper = np.column_stack([x, y + half_width])
        lower = np.column_stack([x, y - half_width])
        blade_start = int(samples * s.petiole)
        midrib = centre[blade_start : max(blade_start + 2, int(samples * 0.88))]
        inner = np.vstack([np.column_stack([x, y + 0.45 * half_width]), np.column_stack([x, y - 0.45 * half_width])[::-1]])
        # lateral veins: from the midrib forwards to three quarters of the way to the margin
        starts = np.linspace(s.petiole + 0.12 * (1 - s.petiole), 0.8, 4)
        i0 = (starts * (samples - 1)).astype(int)
        i1 = (np.minimum(starts + 0.12, 0.95) * (samples - 1)).astype(int)
        tips = [centre[i1] + np.column_stack([np.zeros(4), side * 0.75 * half_width[i1]]) for side in (1.0, -1.0)]
        veins = np.stack([np.vstack([centre[i0], centre[i0]]), np.vstack(tips)], axis=1)
        parts = [np.vstack([upper, lower[::-1]]), midrib, np.vstack([upper, centre[::-1]]), inner, veins.reshape(-1, 2)]
        placed = self._place(np.vstack(parts))  # one transform for all, then split
        polygon, midrib, lit_half, inner, veins = np.split(placed, np.cumsum([len(p) for p in parts])[:-1])
        return LeafOutline(polygon, midrib, lit_half, inner, veins.reshape(-1, 2, 2))

    def area(self) -> float:
        """Area in plant units (the margin's integral), for a first guess of the scale."""
        half_width = self._half_width(np.linspace(0.0, 1.0, 17))
        return float(2.0 * half_width.mean() * self.length**2 * self.width_scale * self.foreshorten)

    def _half_width(self, t: np.ndarray) -> np.ndarray:
        s = self.shape
        u = np.clip((t - s.petiole) / max(1.0 - s.petiole, 1e-6), 0.0, 1.0)
        a, c = s.bluntness * s.widest_at, s.bluntness * (1.0 - s.widest_at)
        peak = s.widest_at**a * (1.0 - s.widest_at) ** c
        blade = (u**a) * ((1.0 - u) ** c) / peak * s.width
        if s.serration > 0 and s.teeth > 0:
            saw = (u * s.teeth) % 1.0
            blade = blade * (1.0 - s.serration * saw * (u > 0.05))
        return np.where(t < s.petiole, s.petiole_width, np.maximum(blade, s.petiole_width * (u < 0.5)))

    def _place(self, points: np.ndarray) -> np.ndarray:
        pts = points * np.array([self.foreshorten, 1.0])
        c, s = math.cos(self.angle), math.sin(self.angle)
        return pts @ np.array([[c, s], [-s, c]]) + np.asarray(self.base)


@dataclass(frozen=True)
class Plant:
    """A seedling in plant units; `apex` is where the leaves meet (moved by a tilted stem)."""

    leaves: tuple[Leaf, ...]  # drawing order: lowest first
    apex: tuple[float, float]
    stem_width: float
    stem_hsv: tuple[float, float, float]
    lean: tuple[float, float, float]  # (cos tilt, direction x, direction y): foreshortening of a leaning plant
    fallen_dir: tuple[float, float] | None = None

    @property
    def max_leaf_length(self) -> float:
        return max((leaf.length for leaf in self.leaves), default=0.0)


def vary_shape(shape: LeafShape, rng: np.random.Generator) -> LeafShape:
    """This plant's version of its species' leaf: no two seedlings have quite the same leaves."""
    return replace(
        shape,
        width=shape.width * float(rng.uniform(0.82, 1.18)),
        widest_at=float(np.clip(shape.widest_at + rng.normal(0.0, 0.05), 0.25, 0.75)),
        bluntness=shape.bluntness * float(rng.uniform(0.85, 1.15)),
        petiole=float(np.clip(shape.petiole * rng.uniform(0.75, 1.25), 0.0, 0.6)),
    )


def blend_shapes(first: LeafShape, last: LeafShape, t: float) -> LeafShape:
    """A leaf shape `t` of the way from `first` to `last` (juvenile leaves turning into adult ones)."""
    mix = {name: (1 - t) * getattr(first, name) + t * getattr(last, name) for name in
           ("width", "widest_at", "bluntness", "petiole", "petiole_width", "notch", "serration")}
    return LeafShape(**mix, teeth=round((1 - t) * first.teeth + t * last.teeth))


def grow(truth: CellTruth, rng: np.random.Generator) -> Plant:
    species = SPECIES[truth.species]
    theta0 = math.radians(truth.rotation_deg)
    colour = PlantColour.draw(truth, rng)
    cotyledon_shape = vary_shape(LEAF_SHAPES[species.cotyledon], rng)
    leaf_shape = vary_shape(LEAF_SHAPES[truth.leaf_shape or species.true_leaf], rng)
    juvenile = species.juvenile_leaf if truth.leaf_shape is None else None  # an override shapes every true leaf
    juvenile_shape = vary_shape(LEAF_SHAPES[juvenile], rng) if juvenile else leaf_shape
    leaves: list[Leaf] = []
    cot_age = max(truth.stage_days - EMERGENCE_DAY, 0.5)
    cot_len = species.cotyledon_length * (1.0 - math.exp(-cot_age / COTYLEDON_GROWTH_DAYS))
    for i in range(1 if truth.single_cotyledon else 2):
        leaves.append(
            Leaf(
                base=(0.0, 0.0),
                angle=theta0 + i * math.pi + rng.normal(0.0, 0.12),
                length=cot_len * rng.normal(1.0, 0.06),
                shape=cotyledon_shape,
                foreshorten=float(rng.uniform(0.85, 1.0)),
                bend=float(rng.normal(0.0, 0.05)),
                hsv=colour.leaf(rng, age_rank=0.0, cotyledon=True),
            )
        )
    count = true_leaf_count(truth)
    rosette = species.habit == "rosette"
    for k in range(count):
        age = max(truth.stage_days - (species.first_leaf_day + k * species.days_per_leaf), 0.7)
        youth = k / max(count - 1, 1)
        leaves.append(
            Leaf(
                base=(0.0, 0.0),
                angle=theta0 + math.pi / 2 + k * GOLDEN_ANGLE + rng.normal(0.0, 0.15),
                length=(1.0 - math.exp(-age / LEAF_GROWTH_DAYS)) * rng.normal(1.0, 0.07),
                shape=blend_shapes(juvenile_shape, leaf_shape, k / species.juvenile_leaves)
                if juvenile and k < species.juvenile_leaves else leaf_shape,
                foreshorten=float(rng.uniform(0.85, 1.0) if rosette else rng.uniform(0.6, 0.95) - 0.15 * youth),
                bend=float(rng.normal(0.0, 0.08)),
                hsv=colour.leaf(rng, age_rank=youth, cotyledon=False),
                width_scale=float(rng.normal(1.0, 0.06)),
            )
        )
    tilt = math.radians(truth.tilt_deg)
    direction = (math.cos(math.radians(truth.tilt_dir_deg)), math.sin(math.radians(truth.tilt_dir_deg)))
    longest = max((leaf.length for leaf in leaves), default=0.3)
    stem_height = (0.9 if not rosette else 0.2) * longest * species.stem_visible / 0.3
    apex = (stem_height * math.sin(tilt) * direction[0], stem_height * math.sin(tilt) * direction[1])
    return Plant(
        leaves=tuple(leaves),
        apex=apex,
        stem_width=0.045 * longest,
        stem_hsv=colour.stem(),
        lean=(math.cos(tilt), direction[0], direction[1]),
        fallen_dir=direction if truth.fallen else None,
    )


def fall_over(plant: Plant, rng: np.random.Generator) -> Plant:
    """Leaves of a plug lying on its side, seen side-on: narrow, swept along the way it fell."""
    assert plant.fallen_dir is not None
    direction = math.atan2(plant.fallen_dir[1], plant.fallen_dir[0])
    leaves = tuple(
        replace(
            leaf,
            angle=direction + rng.normal(0.0, 0.45),
            width_scale=leaf.width_scale * float(rng.uniform(0.2, 0.4)),
            foreshorten=float(rng.uniform(0.7, 1.0)),
        )
        for leaf in plant.leaves
    )
    return replace(plant, leaves=leaves, apex=(0.0, 0.0), lean=(1.0, 1.0, 0.0))


@dataclass(frozen=True)
class PlantColour:
    hue: float
    saturation: float
    value: float
    pale: float
    saturation_floor: float = 110.0
    value_floor: float = 105.0

    @classmethod
    def draw(cls, truth: CellTruth, rng: np.random.Generator) -> PlantColour:
        band = LEAF_COLOURS[truth.leaf_colour] or SPECIES[truth.species]
        floors = {}
        if LEAF_COLOURS[truth.leaf_colour] is not None:
            floors = {"saturation_floor": band.saturation_floor, "value_floor": band.value_floor}
        return cls(
            hue=float(rng.uniform(*band.hue)) + truth.hue_shift,
            saturation=float(rng.uniform(*band.saturation)),
            value=float(rng.uniform(*band.value)),
            pale=truth.pale,
            **floors,
        )

    def leaf(self, rng: np.random.Generator, *, age_rank: float, cotyledon: bool) -> tuple[float, float, float]:
        """Young leaves lighter and yellower; old leaves and cotyledons of a pale plant turn yellow first."""
        yellowing = self.pale * (1.3 if cotyledon else 1.0 - 0.4 * age_rank)
        hue = self.hue + rng.normal(0.0, 1.5) - 3.0 * age_rank - (2.0 if cotyledon else 0.0) - 16.0 * yellowing
        saturation = self.saturation * rng.normal(1.0, 0.05) * (1.0 - 0.3 * min(yellowing, 1.0))
        value = self.value * rng.normal(1.0, 0.04) * (1.0 + 0.08 * age_rank + 0.22 * min(yellowing, 1.0))
        return (
            float(np.clip(hue, 24.0, 86.0)),
            float(np.clip(saturation, self.saturation_floor, 255.0)),
            float(np.clip(value, self.value_floor, 245.0)),
        )

    def stem(self) -> tuple[float, float, float]:
        return (float(np.clip(self.hue - 8.0, 24.0, 86.0)), self.saturation * 0.55, min(235.0, self.value * 1.1))


def hsv_to_bgr(hsv: tuple[float, float, float]) -> tuple[float, float, float]:
    r, g, b = colorsys.hsv_to_rgb(hsv[0] / 180.0, hsv[1] / 255.0, hsv[2] / 255.0)
    return (b * 255.0, g * 255.0, r * 255.0)
