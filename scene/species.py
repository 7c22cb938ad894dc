"""Crops the renderer can grow, as data: habit, leaf shapes, colour range and how fast true leaves come.

A tray holds one crop sown on one day, so `random_truth` picks one species per tray. Hues are
OpenCV's (0..180, green = 60); the ranges span the yellow-green lettuce and arabidopsis rosettes of
the real photographs to the dark and glaucous greens of pepper and cabbage, because a classifier
trained only on one green fails on the next crop.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LeafShape:
    """Half-width of a leaf along its axis (t: 0 at the base, 1 at the tip), as fractions of its length.

    The blade spans t in [petiole, 1] and is u^a (1-u)^c scaled to `width` at its widest, with
    a = bluntness * widest_at and c = bluntness * (1 - widest_at): bluntness 1 is an ellipse,
    larger is more pointed, smaller is rounder. `notch` pulls the tip in (heart-shaped cotyledons),
    `serration` and `teeth` cut the margin.
    """

    width: float
    widest_at: float = 0.5
    bluntness: float = 1.0
    petiole: float = 0.0
    petiole_width: float = 0.035
    notch: float = 0.0
    serration: float = 0.0
    teeth: int = 0


LEAF_SHAPES: dict[str, LeafShape] = {
    "lanceolate": LeafShape(width=0.17, widest_at=0.42, bluntness=1.6, petiole=0.06),
    "oval": LeafShape(width=0.28, widest_at=0.5, bluntness=1.0, petiole=0.05),
    "round": LeafShape(width=0.42, widest_at=0.55, bluntness=0.8, petiole=0.08),
    "ovate": LeafShape(width=0.30, widest_at=0.4, bluntness=1.3, petiole=0.12),
    "obovate": LeafShape(width=0.36, widest_at=0.65, bluntness=0.9, petiole=0.10),
    "spatulate": LeafShape(width=0.18, widest_at=0.6, bluntness=1.1, petiole=0.40, petiole_width=0.022),
    "juvenile": LeafShape(width=0.32, widest_at=0.62, bluntness=0.85, petiole=0.25, petiole_width=0.03),
    "heart": LeafShape(width=0.50, widest_at=0.55, bluntness=0.7, petiole=0.12, notch=0.12),
    "lobed": LeafShape(width=0.30, widest_at=0.45, bluntness=1.2, petiole=0.14, serration=0.35, teeth=5),
    "serrate": LeafShape(width=0.30, widest_at=0.45, bluntness=1.2, petiole=0.10, serration=0.12, teeth=9),
    # narrow, strap-like true leaves (onion, leek, grasses, some brassica selections): the "elongated" look
    "linear": LeafShape(width=0.09, widest_at=0.45, bluntness=1.8, petiole=0.03, petiole_width=0.03),
}


@dataclass(frozen=True)
class LeafColour:
    """A band of leaf colours (OpenCV HSV ranges) that overrides the species' own, and the floors the
    per-leaf variation may reach (the species' floors keep the standard renders as they were)."""

    hue: tuple[float, float]
    saturation: tuple[float, float]
    value: tuple[float, float]
    saturation_floor: float
    value_floor: float


# Domain randomisation of the crop's colour, independent of its shape: from the pale, unsaturated
# yellow-green of seedlings under high light (the real 200-cell trays) through glaucous blue-green
# (brassicas' wax bloom) to dark green. "species" keeps the species' own range.
LEAF_COLOURS: dict[str, LeafColour | None] = {
    "species": None,
    "pale_yellow_green": LeafColour((30.0, 42.0), (45.0, 115.0), (165.0, 238.0), 35.0, 140.0),
    "yellow_green": LeafColour((36.0, 46.0), (90.0, 170.0), (135.0, 215.0), 70.0, 110.0),
    "mid_green": LeafColour((44.0, 58.0), (100.0, 190.0), (105.0, 190.0), 80.0, 90.0),
    "dark_green": LeafColour((54.0, 68.0), (120.0, 220.0), (60.0, 120.0), 90.0, 50.0),
    "glaucous_blue_green": LeafColour((64.0, 82.0), (40.0, 120.0), (105.0, 185.0), 30.0, 85.0),
}


@dataclass(frozen=True)
class Species:
    """How a crop looks from above as it grows."""

    habit: str  # "rosette": flat leaves radiating on petioles; "upright": true leaves on top of the stem
    cotyledon: str
    true_leaf: str
    hue: tuple[float, float]  # OpenCV hue range of healthy leaves
    saturation: tuple[float, float]  # 0..255
    value: tuple[float, float]  # 0..255
    first_leaf_day: float  # first true leaf visible
    days_per_leaf: float
    max_true_leaves: int
    cotyledon_length: float = 0.30  # at the cotyledon stage, relative to the later plant's leaf length
    stem_visible: float = 0.3  # how much hypocotyl shows from above on a tilted plant (0..1)
    juvenile_leaf: str | None = None  # the first true leaves' shape (rosettes: round, short-stalked) ...
    juvenile_leaves: int = 0  # ... blending into `true_leaf` over this many leaves


SPECIES: dict[str, Species] = {
    "pepper": Species("upright", "lanceolate", "ovate", (54, 64), (130, 200), (95, 165), 12.0, 4.0, 5, 0.40),
    "tomato": Species("upright", "lanceolate", "lobed", (50, 60), (120, 190), (95, 160), 10.0, 3.5, 5),
    "lettuce": Species("rosette", "oval", "obovate", (38, 50), (120, 190), (150, 220), 10.0, 3.0, 8, 0.28,
                       juvenile_leaf="juvenile", juvenile_leaves=2),
    "arabidopsis": Species("rosette", "round", "spatulate", (44, 54), (110, 180), (160, 225), 9.0, 2.5, 12, 0.22,
                           juvenile_leaf="juvenile", juvenile_leaves=2),
    "cabbage": Species("upright", "heart", "serrate", (58, 70), (110, 170), (110, 175), 10.0, 4.0, 5),
    "cucumber": Species("upright", "oval", "heart", (48, 58), (120, 190), (110, 180), 9.0, 4.5, 4),
}
