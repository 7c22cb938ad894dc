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
    min_wall_frac: float  # walls at least this share of the pitch (foam walls are thick)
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
        min_wall_frac=0.20,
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
        top_bgr=(44.0, 41.0, 39.0),
        inner_tone=0.78,
        min_wall_frac=0.04,
        corner_radius_frac=0.18,
        inner_wall_frac=0.035,
        shadow_frac=0.06,
        ambient_occlusion=0.35,
        bead_mm=0.0,
        gloss=0.55,
        sheen=(10.0, 95.0),
        colour_jitter=0.10,
    ),
}


@dataclass(frozen=True)
class Substrate:
    """Peat-based plug mix: dark fibrous peat, white perlite granules, golden vermiculite flakes."""

    peat_dry_bgr: tuple[float, float, float] = (62.0, 78.0, 96.0)
    peat_wet_bgr: tuple[float, float, float] = (33.0, 40.0, 50.0)
    perlite_bgr: tuple[float, float, float] = (206.0, 212.0, 214.0)
    vermiculite_bgr: tuple[float, float, float] = (104.0, 150.0, 186.0)
    moss_bgr: tuple[float, float, float] = (48.0, 74.0, 64.0)  # ExG ~ 35: greener than peat, far below a leaf
    algae_bgr: tuple[float, float, float] = (52.0, 108.0, 82.0)
    clump_mm: float = 3.5
    grain_mm: float = 0.45
    perlite_mm: float = 1.1
    vermiculite_mm: float = 1.4
    perlite_cover: tuple[float, float] = (0.02, 0.10)  # share of the surface, per tray
    vermiculite_cover: tuple[float, float] = (0.01, 0.08)


SUBSTRATE = Substrate()
