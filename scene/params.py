"""How a tray is photographed: material, scale, camera pose, lighting and sensor, as one validated value.

The geometry fields (scale, rotation, tilt, cut) are explicit so that the ground truth is exact and
a test can ask for a particular view; `random_params` draws the whole set for domain randomisation
(a classifier trained on renders must survive whatever a nursery's camera does).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from core.errors import UserError

MATERIALS = ("white_foam", "black_plastic", "grey_plastic")
RANDOM_MATERIALS = ("white_foam", "black_plastic")  # what random_params draws unless told (scene.looks widens it)
SUBSTRATES = ("peat", "coco")
BACKGROUNDS = ("belt_grey", "belt_black", "belt_green", "belt_white", "bench_steel")
CUT_SIDES = ("left", "right", "top", "bottom")
# a line is set up so the camera sees the tray against its belt: no white tray on a white belt
CONTRASTING_BACKGROUNDS = {
    "white_foam": ("belt_grey", "belt_black", "belt_green", "bench_steel"),
    "black_plastic": ("belt_grey", "belt_green", "belt_white", "bench_steel"),
    "grey_plastic": ("belt_black", "belt_green", "belt_white"),
}


class SceneError(UserError):
    """A scene parameter or cell truth that cannot be rendered; the message names the field."""


@dataclass(frozen=True)
class SceneParams:
    """Everything about one photograph of a tray except what grows in it.

    Image coordinates follow OpenCV: x right, y down, pixel centres at integer coordinates.
    `tray_px` is the tray's outer length (outer_x_mm) in pixels in the rectified top view; the
    photograph has about the same scale at the tray's centre.
    """

    material: str = "black_plastic"
    tray_px: float = 2548.0
    image_size: tuple[int, int] | None = None  # (width, height); None: the tray plus margin_frac all round
    margin_frac: float = 0.04
    offset_px: tuple[float, float] = (0.0, 0.0)  # tray centre from the image centre
    rotation_deg: float = 0.0
    tilt_x_deg: float = 0.0  # camera tilt: perspective that narrows the tray towards one side
    tilt_y_deg: float = 0.0  # ... towards the top or bottom
    fov_deg: float = 55.0  # horizontal field of view that the tray fills; smaller = weaker perspective
    cut_fraction: float = 0.0  # share of the tray's extent pushed past the image border
    cut_side: str = "right"
    background: str = "belt_grey"
    light_dir_deg: float = 135.0  # where the light comes from, in the tray plane (image angle, y down)
    light_gradient: float = 0.15  # brightness change across the image (fraction)
    vignetting: float = 0.25  # brightness loss in the image corners (fraction)
    exposure: float = 1.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)  # B, G, R gains
    substrate_moisture_pct: float = 55.0  # wetter peat is darker
    peat_tone: float = 1.0  # the peat's brightness on top of moisture (0.5: near-black peat)
    grit_grade: float = 1.0  # size of the perlite and vermiculite grains (factor: < 1 finer, > 1 coarser)
    grit_cover: float = 1.0  # their share of the surface (factor)
    grit_pale: float = 0.0  # the vermiculite's colour: 0 golden flakes .. 1 pale tan grains
    substrate: str = "peat"  # the mix's base fibre: peat or coco (coir)
    stain: float = 0.0  # share of the tray's top smeared with soil (used foam trays; 0: clean)
    shadow: float = 0.0  # a soft cast shadow (gantry, a person) darkening part of the picture by this share
    shadow_edge: float = 0.0  # where its edge lies across the picture, from the centre (-0.5 .. 0.5)
    glare: float = 0.0  # a bright specular spot (wet leaves, plastic, a lamp) of this strength (share of white)
    sharpen: float = 0.0  # the camera's unsharp-mask amount (0: none)
    blur_px: float = 0.6  # Gaussian sigma of the optics in image px (0: sharp)
    noise_sigma: float = 2.0  # sensor noise, grey levels at mid-grey (0: none)
    haze: float = 0.0  # veiling glare of flat, diffuse light: share of the picture pulled to its mean (0: none)
    jpeg_quality: int = 90  # 0: no compression
    frame: int = 0  # varies only the sensor noise between captures of the same scene

    def __post_init__(self) -> None:
        _choice("material", self.material, MATERIALS)
        _choice("background", self.background, BACKGROUNDS)
        _choice("cut_side", self.cut_side, CUT_SIDES)
        _choice("substrate", self.substrate, SUBSTRATES)
        _range("stain", self.stain, 0.0, 0.6)
        _range("shadow", self.shadow, 0.0, 0.7)
        _range("shadow_edge", self.shadow_edge, -0.5, 0.5)
        _range("glare", self.glare, 0.0, 0.6)
        _range("sharpen", self.sharpen, 0.0, 3.0)
        _range("tray_px", self.tray_px, 64, 20000)
        _range("margin_frac", self.margin_frac, 0.0, 1.0)
        _range("rotation_deg", self.rotation_deg, -180.0, 180.0)
        _range("tilt_x_deg", self.tilt_x_deg, -25.0, 25.0)
        _range("tilt_y_deg", self.tilt_y_deg, -25.0, 25.0)
        _range("fov_deg", self.fov_deg, 5.0, 100.0)
        _range("cut_fraction", self.cut_fraction, 0.0, 0.25)
        _range("light_dir_deg", self.light_dir_deg, -360.0, 360.0)
        _range("light_gradient", self.light_gradient, 0.0, 0.8)
        _range("vignetting", self.vignetting, 0.0, 0.8)
        _range("exposure", self.exposure, 0.2, 3.0)
        _range("substrate_moisture_pct", self.substrate_moisture_pct, 0.0, 100.0)
        _range("peat_tone", self.peat_tone, 0.3, 2.0)
        _range("grit_grade", self.grit_grade, 0.2, 4.0)
        _range("grit_cover", self.grit_cover, 0.0, 4.0)
        _range("grit_pale", self.grit_pale, 0.0, 1.0)
        _range("blur_px", self.blur_px, 0.0, 20.0)
        _range("noise_sigma", self.noise_sigma, 0.0, 40.0)
        _range("haze", self.haze, 0.0, 0.6)
        if isinstance(self.jpeg_quality, bool) or not isinstance(self.jpeg_quality, int) or not 0 <= self.jpeg_quality <= 100:
            raise SceneError(f"jpeg_quality must be an integer 0..100 (0: no compression), got {self.jpeg_quality!r}")
        if len(self.white_balance) != 3 or not all(_is_number(g) and 0.3 <= g <= 3.0 for g in self.white_balance):
            raise SceneError(f"white_balance must be three gains (B, G, R) in 0.3..3, got {self.white_balance!r}")
        if len(self.offset_px) != 2 or not all(_is_number(v) for v in self.offset_px):
            raise SceneError(f"offset_px must be two numbers (dx, dy), got {self.offset_px!r}")
        if self.image_size is not None:
            if len(self.image_size) != 2 or not all(
                isinstance(v, int) and not isinstance(v, bool) and 16 <= v <= 30000 for v in self.image_size
            ):
                raise SceneError(f"image_size must be (width, height) in pixels, 16..30000 each, got {self.image_size!r}")
        if isinstance(self.frame, bool) or not isinstance(self.frame, int) or self.frame < 0:
            raise SceneError(f"frame must be a non-negative integer, got {self.frame!r}")

    def replace(self, **changes) -> SceneParams:
        return dataclasses.replace(self, **changes)

    @classmethod
    def clean(cls, **changes) -> SceneParams:
        """A calibration view: straight top view, even light, no blur, noise or compression."""
        base = dict(light_gradient=0.0, vignetting=0.0, blur_px=0.0, noise_sigma=0.0, jpeg_quality=0)
        base.update(changes)
        return cls(**base)


def random_params(rng: np.random.Generator, **fixed) -> SceneParams:
    """A plausible photograph drawn at random (domain randomisation); keyword arguments are kept as given.

    Rotation and tilt stay within the 8 degrees the vision pipeline is specified for, the cut within 3%,
    and the belt contrasts with the tray (CONTRASTING_BACKGROUNDS); two thirds of the draws are
    hazy, low-contrast photographs (diffuse light, veiling glare), and the substrate ranges from the
    standard mix to near-black peat with dense, fine, pale grit.
    """
    material = str(fixed.get("material", rng.choice(RANDOM_MATERIALS)))
    draw: dict = {
        "material": material,
        "rotation_deg": float(rng.uniform(-8.0, 8.0)),
        "tilt_x_deg": float(rng.uniform(-6.0, 6.0)),
        "tilt_y_deg": float(rng.uniform(-6.0, 6.0)),
        "fov_deg": float(rng.uniform(35.0, 70.0)),
        "margin_frac": float(rng.uniform(0.02, 0.10)),
        "cut_fraction": float(rng.choice([0.0, 0.0, rng.uniform(0.0, 0.03)])),
        "cut_side": str(rng.choice(CUT_SIDES)),
        "background": str(rng.choice(CONTRASTING_BACKGROUNDS[material])),
        "light_dir_deg": float(rng.uniform(0.0, 360.0)),
        "light_gradient": float(rng.uniform(0.0, 0.35)),
        "vignetting": float(rng.uniform(0.0, 0.45)),
        "exposure": float(rng.uniform(0.75, 1.3)),
        "white_balance": _random_white_balance(rng),
        "substrate_moisture_pct": float(rng.uniform(35.0, 75.0)),
        "blur_px": float(rng.choice([0.0, rng.uniform(0.3, 1.0), rng.uniform(0.8, 2.0)])),
        "noise_sigma": float(rng.uniform(0.5, 6.0)),
        "jpeg_quality": int(rng.integers(60, 97)),
        "haze": float(rng.choice([0.0, rng.uniform(0.0, 0.15), rng.uniform(0.1, 0.35)])),
        "peat_tone": float(rng.uniform(0.5, 1.15)),
        "grit_grade": float(rng.uniform(0.55, 1.2)),
        "grit_cover": float(rng.uniform(0.7, 2.0)),
        "grit_pale": float(rng.uniform(0.0, 1.0)),
    }
    draw.update(fixed)
    return SceneParams(**draw)


def _random_white_balance(rng: np.random.Generator) -> tuple[float, float, float]:
    """Colour casts of real cameras and lamps: warm (LED, sodium), cool (daylight, fluorescent) or neutral."""
    temperature = rng.normal(0.0, 0.08)  # + cool / blue, - warm / red
    tint = rng.normal(0.0, 0.03)  # + green, - magenta
    return (float(1.0 + temperature), float(1.0 + tint), float(1.0 - temperature))


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _range(name: str, value, low: float, high: float) -> None:
    if not _is_number(value) or not low <= value <= high:
        raise SceneError(f"{name} must be a number in {low:g}..{high:g}, got {value!r}")


def _choice(name: str, value, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise SceneError(f"{name} {value!r} is not one of {', '.join(choices)}")
