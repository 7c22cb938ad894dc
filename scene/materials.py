"""Tray materials and substrate as data: colours (BGR, 0..255, under neutral light) and the sizes that shape them.

White expanded-polystyrene trays have thick walls with a bead texture and deep soft shadows; black
injection-moulded trays have thin glossy walls whose sheen ranges from near-black to the light
blue-grey a diffuse lamp makes of them (as in the real arabidopsis photographs).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Material:
    top_bgr: tuple[float, float, float]
    inner_tone: float  # the cell's sloping inner wall seen from above, relative to the top
    slope_darkening: float  # how much darker the slope gets towards the substrate (0..1)
    wall_frac: tuple[float, float]  # top of the walls between cells, share of the pitch (min, max)
    wall_mm: tuple[float, float]  # ... and in millimetres (min, max): foam walls are thick, plastic ones thin
    corner_radius_frac: float  # of the opening's half-size
    inner_wall_frac: float  # visible slope between the top edge and the substrate, share of the pitch
    shadow_frac: float  # cast shadow of the wall on the substrate, share of the pitch
    ambient_occlusion: float  # darkening of the substrate against the walls (0..1)
    bead_mm: float  # bead size of foam (0: smooth)
    gloss: float  # specular highlight on ridges and slopes (0..1)
    sheen: tuple[float, float]  # range of broad reflected light on the top surface (added grey level)
    colour_jitter: float  # per-tray variation of the colour (fraction)


MATERIAL_TABLE: dict[str, Material] = {
    "white_foam": Material(
        top_bgr=(214.0, 222.0, 226.0),
        inner_tone=0.84,
        slope_darkening=0.45,
        wall_frac=(0.18, 0.30),
        wall_mm=(5.0, 14.0),
        corner_radius_frac=0.35,
        inner_wall_frac=0.055,
        shadow_frac=0.10,
        ambient_occlusion=0.55,
        bead_mm=3.2,
        gloss=0.0,
        sheen=(0.0, 10.0),
        colour_jitter=0.06,
    ),
    "black_plastic": Material(
        top_bgr=(50.0, 48.0, 46.0),
        inner_tone=0.85,
        slope_darkening=0.3,
        wall_frac=(0.03, 0.08),
        wall_mm=(1.5, 4.0),
        corner_radius_frac=0.18,
        inner_wall_frac=0.025,
        shadow_frac=0.06,
        ambient_occlusion=0.35,
        bead_mm=0.0,
        gloss=0.55,
        sheen=(15.0, 110.0),
        colour_jitter=0.10,
    ),
    # grey injection-moulded trays (recycled plastic): mid-grey, less gloss than the black ones
    "grey_plastic": Material(
        top_bgr=(122.0, 122.0, 118.0),
        inner_tone=0.8,
        slope_darkening=0.35,
        wall_frac=(0.03, 0.08),
        wall_mm=(1.5, 4.0),
        corner_radius_frac=0.18,
        inner_wall_frac=0.025,
        shadow_frac=0.06,
        ambient_occlusion=0.4,
        bead_mm=0.0,
        gloss=0.35,
        sheen=(0.0, 45.0),
        colour_jitter=0.12,
    ),
}

# The substrate's base colour, dry and wet (BGR): peat moss, and coir (coco), a redder, lighter brown fibre.
SUBSTRATE_BASES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "peat": ((62.0, 78.0, 96.0), (33.0, 40.0, 50.0)),
    "coco": ((62.0, 98.0, 142.0), (34.0, 56.0, 86.0)),
}


@dataclass(frozen=True)
class Substrate:
    """Peat-based plug mix: dark fibrous peat, white perlite granules, golden vermiculite flakes."""

    peat_dry_bgr: tuple[float, float, float] = (62.0, 78.0, 96.0)
    peat_wet_bgr: tuple[float, float, float] = (33.0, 40.0, 50.0)
    perlite_bgr: tuple[float, float, float] = (206.0, 212.0, 214.0)
    vermiculite_bgr: tuple[float, float, float] = (92.0, 150.0, 196.0)
    # weathered vermiculite and sand: pale tan to cream grains (SceneParams.grit_pale mixes them in)
    grit_pale_bgr: tuple[float, float, float] = (150.0, 178.0, 196.0)
    moss_bgr: tuple[float, float, float] = (48.0, 74.0, 64.0)  # ExG ~ 35: greener than peat, far below a leaf
    algae_bgr: tuple[float, float, float] = (52.0, 108.0, 82.0)
    dark_algae_bgr: tuple[float, float, float] = (30.0, 48.0, 36.0)  # a wet blackish-green film, ExG ~ 30
    # moss sprouts and algae colonies: specks as green as a leaf (OpenCV HSV ranges), too small to be one
    sprout_hsv: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = ((38.0, 62.0), (100.0, 200.0), (80.0, 170.0))
    sprout_mm: tuple[float, float] = (0.3, 1.4)  # speck diameter: about the classical pipeline's 1 mm opening
    clump_mm: float = 3.5
    grain_mm: float = 0.45
    perlite_mm: float = 1.4
    vermiculite_mm: float = 1.4
    speck_scale: tuple[float, float] = (0.75, 1.5)  # grade of the mix per tray: fine to coarse grains
    peat_tone: tuple[float, float] = (0.85, 1.2)  # per-tray brightness of the peat
    perlite_cover: tuple[float, float] = (0.02, 0.09)  # share of the surface, per tray
    vermiculite_cover: tuple[float, float] = (0.02, 0.16)


SUBSTRATE = Substrate()
