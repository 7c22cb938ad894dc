"""The tray and its substrate in the rectified top view: walls, cell openings, slopes, shadows, peat, specks.

The whole grid is described by one signed distance field to the nearest cell opening (negative
inside), computed from two 1-D axis profiles so it costs a handful of array operations at any
resolution; every region and shade (top surface, inner slope, substrate, cast shadow, ambient
occlusion, plastic ridge highlight) is a function of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import cv2
import numpy as np

from core.tray import TraySpec, cell_centres_mm
from scene.materials import SUBSTRATE, SUBSTRATE_BASES, Material
from scene.noise import fractal_noise, ramp, smooth_noise, smoothstep


@dataclass(frozen=True)
class CellGrid:
    """Cell openings as rounded rectangles on the pitch grid, in tray millimetres."""

    rows: int
    cols: int
    origin_mm: tuple[float, float]
    pitch_mm: tuple[float, float]
    half_open_mm: tuple[float, float]
    radius_mm: float
    inner_mm: float  # visible sloping wall inside the opening
    outer_mm: tuple[float, float]
    outer_radius_mm: float

    @classmethod
    def from_spec(cls, spec: TraySpec, material: Material) -> CellGrid:
        pitch = (spec.pitch_x_mm, spec.pitch_y_mm)
        # The spec's opening is nominal; the material decides how thick its walls look (cell centres never move).
        wall = min(float(np.clip(min(pitch) - min(spec.cell_top_x_mm, spec.cell_top_y_mm), *material.wall_mm)), min(pitch) * 0.4)
        wall = float(np.clip(wall, material.wall_frac[0] * min(pitch), material.wall_frac[1] * min(pitch)))
        half_open = tuple((p - wall) / 2 for p in pitch)
        return cls(
            rows=spec.rows,
            cols=spec.cols,
            origin_mm=spec.grid_origin_mm,
            pitch_mm=pitch,
            half_open_mm=half_open,
            radius_mm=material.corner_radius_frac * min(half_open),
            inner_mm=material.inner_wall_frac * min(pitch),
            outer_mm=(spec.outer_x_mm, spec.outer_y_mm),
            outer_radius_mm=min(8.0, 0.1 * min(spec.outer_x_mm, spec.outer_y_mm)),
        )

    def cell_centre_mm(self, row0: int, col0: int) -> tuple[float, float]:
        """Centre of a cell, 0-based row and column."""
        x, y = cell_centres_mm(self.origin_mm, self.pitch_mm, row0, col0)
        return (float(x), float(y))

    def _axis_q(self, coords_mm: np.ndarray, axis: int) -> np.ndarray:
        count = self.cols if axis == 0 else self.rows
        pitch = self.pitch_mm[axis]
        index = np.clip(np.floor((coords_mm - self.origin_mm[axis]) / pitch), 0, count - 1)
        centre = self.origin_mm[axis] + (index + 0.5) * pitch
        return (np.abs(coords_mm - centre) - (self.half_open_mm[axis] - self.radius_mm)).astype(np.float32)

    def opening_sdf(self, xs_mm: np.ndarray, ys_mm: np.ndarray) -> np.ndarray:
        """Signed distance (mm) to the nearest opening's edge at each (y, x) of the two axes; < 0 inside."""
        return _rounded_sdf(self._axis_q(xs_mm, 0), self._axis_q(ys_mm, 1), self.radius_mm)

    def outline_sdf(self, xs_mm: np.ndarray, ys_mm: np.ndarray) -> np.ndarray:
        """Signed distance (mm) to the tray's outer outline; < 0 on the tray."""
        half_x, half_y = self.outer_mm[0] / 2, self.outer_mm[1] / 2
        r = self.outer_radius_mm
        qx = (np.abs(xs_mm - half_x) - (half_x - r)).astype(np.float32)
        qy = (np.abs(ys_mm - half_y) - (half_y - r)).astype(np.float32)
        return _rounded_sdf(qx, qy, r)


def _rounded_sdf(qx: np.ndarray, qy: np.ndarray, radius: float) -> np.ndarray:
    outside = np.sqrt(np.maximum(qx, 0)[None, :] ** 2 + np.maximum(qy, 0)[:, None] ** 2)
    inside = np.minimum(np.maximum(qx[None, :], qy[:, None]), 0)
    outside += inside
    outside -= np.float32(radius)
    return outside


def pixel_axes_mm(x0_px: int, y0_px: int, width: int, height: int, px_per_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Tray millimetres of the pixel centres of a canvas window."""
    xs = (np.arange(x0_px, x0_px + width, dtype=np.float64) + 0.5) / px_per_mm
    ys = (np.arange(y0_px, y0_px + height, dtype=np.float64) + 0.5) / px_per_mm
    return xs, ys


@dataclass(frozen=True)
class SubstrateMix:
    """The photograph's substrate (SceneParams): moisture and, as factors on the per-tray draws, the peat's
    tone and the grit's grade, cover and colour (1, 1, 1, 0: the standard mix)."""

    moisture_pct: float = 55.0
    peat_tone: float = 1.0
    grit_grade: float = 1.0
    grit_cover: float = 1.0
    grit_pale: float = 0.0
    base: str = "peat"  # scene.materials.SUBSTRATE_BASES


@dataclass(frozen=True)
class TrayLook:
    """Per-tray draws: the same tray model varies in colour and sheen from tray to tray."""

    top_bgr: np.ndarray
    sheen: float
    peat_bgr: np.ndarray
    perlite_cover: float
    vermiculite_cover: float
    speck_scale: float  # grade of the mix: fine to coarse perlite and vermiculite
    grit_bgr: np.ndarray  # this mix's vermiculite: golden flakes to pale tan grains

    @classmethod
    def draw(cls, material: Material, mix: SubstrateMix, rng: np.random.Generator) -> TrayLook:
        # mostly brightness, a little tint: white foam stays white, black plastic stays grey
        s = SUBSTRATE
        jitter = (1.0 + rng.normal(0.0, material.colour_jitter)) * (1.0 + rng.normal(0.0, 0.015, 3))
        tint = rng.uniform(0.9, 1.1)
        wet = float(np.clip((mix.moisture_pct - 30.0) / 50.0, 0.0, 1.0))
        dry_bgr, wet_bgr = SUBSTRATE_BASES[mix.base]
        peat = (1 - wet) * np.array(dry_bgr) + wet * np.array(wet_bgr)
        peat = peat * (rng.uniform(*s.peat_tone) * mix.peat_tone) * np.array([1.0, 1.0, tint])
        return cls(
            top_bgr=np.array(material.top_bgr) * jitter,
            sheen=float(rng.uniform(*material.sheen)),
            peat_bgr=peat,
            perlite_cover=float(min(0.45, rng.uniform(*s.perlite_cover) * mix.grit_cover)),
            vermiculite_cover=float(min(0.45, rng.uniform(*s.vermiculite_cover) * mix.grit_cover)),
            speck_scale=float(rng.uniform(*s.speck_scale) * mix.grit_grade),
            grit_bgr=(1 - mix.grit_pale) * np.array(s.vermiculite_bgr) + mix.grit_pale * np.array(s.grit_pale_bgr),
        )

    @property
    def inner_bgr(self) -> np.ndarray:
        return self.top_bgr * 0.8


def _coverage(d: np.ndarray, offset_mm: float, px_per_mm: float) -> np.ndarray:
    """Anti-aliased share of each pixel inside the contour d = -offset_mm (d in mm, < 0 inside)."""
    out = d * np.float32(-px_per_mm)
    out += np.float32(0.5 - offset_mm * px_per_mm)
    np.clip(out, 0.0, 1.0, out=out)
    return out


STRIP_ROWS = 48  # rows per pass: the temporaries of a strip stay in the CPU's cache
SHIFT_BITS = 4  # sub-pixel bits of cv2 drawing
SHIFT = 1 << SHIFT_BITS


@dataclass(frozen=True)
class BodyTextures:
    """A tray's random fields at full size, drawn once and read strip by strip."""

    clumps: np.ndarray
    grain: np.ndarray
    specks: np.ndarray  # (h, w, 2): perlite, vermiculite
    beads: np.ndarray | None  # foam only
    sheen: np.ndarray

    @classmethod
    def draw(cls, material: Material, look: TrayLook, width: int, height: int, px_per_mm: float, rng: np.random.Generator):
        s = SUBSTRATE
        speck_px = 1.6 * s.perlite_mm * look.speck_scale * px_per_mm
        coarse = smooth_noise(rng, width // 32 + 2, height // 32 + 2, 40.0 * px_per_mm / 32)
        return cls(
            clumps=fractal_noise(rng, width, height, s.clump_mm * px_per_mm, octaves=2),
            grain=smooth_noise(rng, width, height, s.grain_mm * px_per_mm),
            specks=fractal_noise(rng, width, height, speck_px, octaves=2, persistence=0.7, channels=2),
            beads=foam_beads(rng, width, height, material.bead_mm * px_per_mm) if material.bead_mm > 0 else None,
            sheen=cv2.resize(coarse, (width, height), interpolation=cv2.INTER_LINEAR),
        )


@dataclass(frozen=True)
class BodyStyle:
    """How one tray is drawn: its grid, material, look and light, at the canvas scale."""

    grid: CellGrid
    material: Material
    look: TrayLook
    px_per_mm: float
    light_dir_deg: float

    @property
    def shadow_mm(self) -> float:
        return self.material.shadow_frac * min(self.grid.pitch_mm)

    @property
    def light_mm(self) -> tuple[float, float]:
        """From a point of the substrate towards the light, as far as a wall's shadow reaches."""
        angle = math.radians(self.light_dir_deg)
        return (math.cos(angle) * self.shadow_mm, math.sin(angle) * self.shadow_mm)


def render_body(style: BodyStyle, canvas_size: tuple[int, int], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The empty tray filled with substrate: (BGR uint8 canvas, alpha float32 of the tray outline).

    Every pixel is four weights (tray material, neutral grey light, peat, vermiculite) times their
    colours; the weights are functions of the openings' distance field and the textures, computed
    a strip of rows at a time so that the few dozen passes run in cache.
    """
    width, height = canvas_size
    textures = BodyTextures.draw(style.material, style.look, width, height, style.px_per_mm, rng)
    canvas = np.empty((height, width, 3), np.uint8)
    xs, ys = pixel_axes_mm(0, 0, width, height, style.px_per_mm)
    for y0 in range(0, height, STRIP_ROWS):
        rows = slice(y0, min(height, y0 + STRIP_ROWS))
        canvas[rows] = _body_rows(style, textures, xs, ys[rows], rows)
    return canvas, _outline_alpha(style.grid, width, height, style.px_per_mm)


def _body_rows(style: BodyStyle, textures: BodyTextures, xs: np.ndarray, ys: np.ndarray, rows: slice) -> np.ndarray:
    """One strip of the body, in stages: shading, wall slope, reflected light, the four weights, colour.
    The stages reuse each other's buffers (`out=`), so their order matters."""
    f32 = np.float32
    lx, ly = style.light_mm
    d = style.grid.opening_sdf(xs, ys)
    d_lit = style.grid.opening_sdf(xs + lx, ys + ly)
    shade, occlusion = _substrate_shade(style, d, d_lit)
    facing, deep, slope_tone = _wall_slope(style, d, d_lit)  # facing takes d_lit's buffer
    light = _reflected_light(style, textures.sheen[rows], d, facing, deep)  # spends facing

    t_open = _coverage(d, 0.0, style.px_per_mm)
    w_sub = _coverage(d, style.grid.inner_mm, style.px_per_mm)
    slope = np.subtract(t_open, w_sub, out=deep)
    slope *= slope_tone
    w_top = np.subtract(f32(1.0), t_open, out=t_open)
    w_material = w_top * textures.beads[rows] if textures.beads is not None else w_top.copy()
    w_material += slope
    slope *= f32(0.8)  # the broad light falls on the slopes too
    slope += w_top
    neutral = np.multiply(slope, light, out=light)
    w_sub *= shade
    w_peat, w_verm = _substrate_weights(style.look, textures, rows, w_sub, neutral, spare=shade)

    channels = []
    look = style.look
    for c in range(3):  # colour = weights x colours, one channel at a time
        acc = cv2.scaleAdd(w_material, float(look.top_bgr[c]), neutral, dst=occlusion if c == 0 else None)
        cv2.scaleAdd(w_peat, float(look.peat_bgr[c]), acc, dst=acc)
        cv2.scaleAdd(w_verm, float(look.grit_bgr[c]), acc, dst=acc)
        channels.append(cv2.convertScaleAbs(acc))
    return cv2.merge(channels)


def _substrate_shade(style: BodyStyle, d: np.ndarray, d_lit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The wall's shadow where the way towards the light runs into it, times occlusion against every wall;
    and the occlusion buffer (free afterwards)."""
    f32 = np.float32
    grid, inner, shadow_mm = style.grid, style.grid.inner_mm, style.shadow_mm
    shade = ramp(d_lit, -inner - 0.35 * shadow_mm, -inner + 0.35 * shadow_mm)
    shade *= f32(-0.45)
    shade += f32(1.0)
    occlusion = d + f32(inner)
    occlusion *= f32(1.0 / (0.12 * min(grid.pitch_mm)))
    occlusion += f32(1.0)
    np.clip(occlusion, 0.0, 1.0, out=occlusion)
    occlusion *= occlusion
    occlusion *= f32(-style.material.ambient_occlusion)
    occlusion += f32(1.0)
    shade *= occlusion
    return shade, occlusion


def _wall_slope(style: BodyStyle, d: np.ndarray, d_lit: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sloping inner wall: darker further down, brighter where it faces the light."""
    f32 = np.float32
    material = style.material
    facing = np.subtract(d, d_lit, out=d_lit)
    facing *= f32(1.0 / style.shadow_mm)
    np.clip(facing, -1.0, 1.0, out=facing)
    deep = d * f32(-1.0 / max(style.grid.inner_mm, 1.0 / style.px_per_mm))
    np.clip(deep, 0.0, 1.0, out=deep)
    slope_tone = facing * f32(0.2)
    slope_tone += f32(1.0)
    slope_tone *= f32(1.0) - f32(material.slope_darkening) * deep
    slope_tone *= f32(material.inner_tone)
    return facing, deep, slope_tone


def _reflected_light(style: BodyStyle, sheen: np.ndarray, d: np.ndarray, facing: np.ndarray, deep: np.ndarray) -> np.ndarray:
    """Broad reflected light, and for plastic highlights along the ridges and on slopes facing the light."""
    f32 = np.float32
    grid, material, look = style.grid, style.material, style.look
    light = sheen * f32(0.2 * look.sheen)
    light += f32(look.sheen)
    if material.gloss > 0:
        ridge_mm = (min(grid.pitch_mm) - 2 * max(grid.half_open_mm)) / 2
        bump = d - f32(ridge_mm)
        bump *= f32(1.0 / max(0.25 * ridge_mm, 1.5 / style.px_per_mm))
        bump *= bump
        np.subtract(f32(1.0), bump, out=bump)
        np.clip(bump, 0.0, 1.0, out=bump)
        bump *= bump
        bump *= f32(material.gloss * (15.0 + 0.3 * look.sheen))
        light += bump
        glint = np.clip(facing, 0.0, 1.0, out=facing)
        glint *= f32(1.0) - deep
        glint *= f32(material.gloss * (30.0 + 0.5 * look.sheen))
        light += glint
    return light


def _substrate_weights(look: TrayLook, textures: BodyTextures, rows: slice, w_sub: np.ndarray, neutral: np.ndarray,
                       spare: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Peat and vermiculite weights of the substrate; perlite (white) goes into `neutral`. `spare` is overwritten."""
    f32 = np.float32
    grain = textures.grain[rows]
    peat_tone = textures.clumps[rows] * f32(0.16)
    peat_tone += f32(0.22) * grain
    peat_tone += f32(1.0)
    np.clip(peat_tone, 0.35, 1.8, out=peat_tone)
    specks = textures.specks[rows]
    perlite = ramp(specks[..., 0], _quantile(look.perlite_cover), _quantile(look.perlite_cover) + 0.45)
    vermiculite = ramp(specks[..., 1], _quantile(look.vermiculite_cover), _quantile(look.vermiculite_cover) + 0.45)
    bare = np.add(perlite, vermiculite, out=spare)
    np.subtract(f32(1.0), bare, out=bare)
    np.maximum(bare, f32(0.0), out=bare)
    peat_tone *= bare
    w_peat = np.multiply(peat_tone, w_sub, out=peat_tone)
    body = grain * f32(0.12)
    body += f32(0.85)
    body *= w_sub
    perlite *= body
    perlite *= f32(np.mean(SUBSTRATE.perlite_bgr))
    neutral += perlite
    w_verm = np.multiply(vermiculite, body, out=vermiculite)
    return w_peat, w_verm


def paint_stains(canvas: np.ndarray, grid: CellGrid, look: TrayLook, amount: float, px_per_mm: float,
                 rng: np.random.Generator) -> None:
    """Soil smeared and dried on the tray's top (a used foam tray): blotches of thinned peat colour over
    about `amount` of the walls, never inside the openings (the substrate is already soil)."""
    height, width = canvas.shape[:2]
    small_w, small_h = max(2, width // 4), max(2, height // 4)
    field = fractal_noise(rng, small_w, small_h, 6.0 * px_per_mm / 4, octaves=3)
    field = cv2.resize(field, (width, height), interpolation=cv2.INTER_LINEAR)
    cut = float(np.quantile(field[::7, ::7], 1.0 - amount))
    blot = smoothstep(cut, cut + 0.25, field) * np.float32(rng.uniform(0.35, 0.7))
    xs, ys = pixel_axes_mm(0, 0, width, height, px_per_mm)
    blot *= np.clip(grid.opening_sdf(xs, ys) * np.float32(px_per_mm), 0.0, 1.0)
    colour = (look.peat_bgr * rng.uniform(1.1, 1.6)).astype(np.float32)
    blend_into(canvas, (slice(0, height), slice(0, width)), colour, blot)


def _outline_alpha(grid: CellGrid, width: int, height: int, px_per_mm: float) -> np.ndarray:
    """Anti-aliased tray outline: 1 inside; only the border strips (rounded corners) are computed."""
    alpha = np.ones((height, width), np.float32)
    strip = min(int(math.ceil(grid.outer_radius_mm * px_per_mm)) + 2, width // 2, height // 2)
    xs, ys = pixel_axes_mm(0, 0, width, height, px_per_mm)
    for rows, cols in (
        (slice(0, strip), slice(None)),
        (slice(height - strip, height), slice(None)),
        (slice(None), slice(0, strip)),
        (slice(None), slice(width - strip, width)),
    ):
        d = grid.outline_sdf(xs[cols], ys[rows])
        np.minimum(alpha[rows, cols], _coverage(d, 0.0, px_per_mm), out=alpha[rows, cols])
    return alpha


def _quantile(cover: float) -> float:
    """Threshold of a unit normal field that a share `cover` of it exceeds."""
    return NormalDist().inv_cdf(1.0 - cover)


def foam_beads(rng: np.random.Generator, width: int, height: int, bead_px: float) -> np.ndarray:
    """Expanded polystyrene: packed beads, each a low dome (darker where beads meet), varying a little in tone."""
    f32 = np.float32
    if bead_px < 2.5:  # too small to resolve: a faint mottle
        return f32(0.96) + f32(0.03) * smooth_noise(rng, width, height, 1.0)
    seeds = np.full((height, width), 255, np.uint8)
    count = int(width * height / (0.6 * bead_px * bead_px))
    seeds[rng.integers(0, height, count), rng.integers(0, width, count)] = 0
    distance = cv2.distanceTransform(seeds, cv2.DIST_L2, cv2.DIST_MASK_3)
    distance *= f32(1.0 / (0.7 * bead_px))
    np.clip(distance, 0.0, 1.0, out=distance)
    distance *= distance
    tone = distance * f32(-0.06)
    tone += f32(0.98)
    tone += f32(0.025) * smooth_noise(rng, width, height, 20.0 * bead_px)
    return tone


def render_substrate(look: TrayLook, width: int, height: int, px_per_mm: float, rng: np.random.Generator) -> np.ndarray:
    """A patch of plug substrate (peat, perlite, vermiculite), float32 BGR: for a plug lying on its side."""
    s = SUBSTRATE
    tone = 1.0 + 0.16 * fractal_noise(rng, width, height, s.clump_mm * px_per_mm, octaves=2)
    tone += 0.22 * smooth_noise(rng, width, height, s.grain_mm * px_per_mm)
    image = look.peat_bgr.astype(np.float32) * np.clip(tone, 0.35, 1.8)[..., None]
    specks = fractal_noise(
        rng, width, height, 1.6 * s.perlite_mm * look.speck_scale * px_per_mm, octaves=2, persistence=0.7, channels=2
    )
    for channel, cover, colour in ((0, look.perlite_cover, s.perlite_bgr), (1, look.vermiculite_cover, look.grit_bgr)):
        amount = ramp(specks[..., channel], _quantile(cover), _quantile(cover) + 0.45)
        image += (np.asarray(colour, np.float32) - image) * amount[..., None]
    return image


def cell_window_px(grid: CellGrid, row0: int, col0: int, px_per_mm: float) -> tuple[int, int, int, int]:
    """The canvas pixels whose centres lie in a cell's pitch box: (x0, y0, x1, y1), end exclusive."""
    left = grid.origin_mm[0] + col0 * grid.pitch_mm[0]
    top = grid.origin_mm[1] + row0 * grid.pitch_mm[1]
    return (
        int(math.ceil(left * px_per_mm - 0.5)),
        int(math.ceil(top * px_per_mm - 0.5)),
        int(math.ceil((left + grid.pitch_mm[0]) * px_per_mm - 0.5)),
        int(math.ceil((top + grid.pitch_mm[1]) * px_per_mm - 0.5)),
    )


def _cell_field(
    grid: CellGrid, row0: int, col0: int, px_per_mm: float, canvas_shape
) -> tuple[tuple[slice, slice], np.ndarray, int, int]:
    x0, y0, x1, y1 = cell_window_px(grid, row0, col0, px_per_mm)
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, canvas_shape[1]), min(y1, canvas_shape[0])
    xs, ys = pixel_axes_mm(x0, y0, x1 - x0, y1 - y0, px_per_mm)
    return (slice(y0, y1), slice(x0, x1)), grid.opening_sdf(xs, ys), x1 - x0, y1 - y0


def paint_cavity(
    canvas: np.ndarray, grid: CellGrid, look: TrayLook, row0: int, col0: int, px_per_mm: float, rng: np.random.Generator
) -> None:
    """A cell without its plug (culled): the tapering walls go down into the dark, a few crumbs at the bottom."""
    window, d, width, height = _cell_field(grid, row0, col0, px_per_mm, canvas.shape)
    depth = np.clip(-d / (0.7 * min(grid.half_open_mm)), 0.0, 1.0)
    tone = 1.0 - 0.82 * depth**0.7
    cavity = look.inner_bgr.astype(np.float32) * tone[..., None]
    crumbs = smoothstep(1.3, 1.6, smooth_noise(rng, width, height, SUBSTRATE.clump_mm * 0.5 * px_per_mm))
    crumbs *= depth > 0.6
    cavity += (look.peat_bgr.astype(np.float32) * 0.6 - cavity) * crumbs[..., None]
    blend_into(canvas, window, cavity, np.clip(0.5 - d * px_per_mm, 0.0, 1.0))


def paint_moss(
    canvas: np.ndarray,
    grid: CellGrid,
    row0: int,
    col0: int,
    coverage: float,
    px_per_mm: float,
    rng: np.random.Generator,
    sprouts_per_mm2: float = 0.0,
) -> None:
    """Moss and algae on the substrate, in patches: a fine-grained dull green film, or a scatter of
    tiny algae dots (too small to survive the classical pipeline's opening), or both. With sprouts, an
    algal growth instead: a dark wet film, thin or thick, and bright green specks (moss sprouts, algae
    colonies) as green as a leaf but each too small to be one: what a tiny seedling has to be told
    apart from."""
    window, d, width, height = _cell_field(grid, row0, col0, px_per_mm, canvas.shape)
    inside = np.clip(0.5 - (d + grid.inner_mm) * px_per_mm, 0.0, 1.0)
    patches = fractal_noise(rng, width, height, 4.0 * px_per_mm, octaves=3)
    threshold = NormalDist().inv_cdf(1.0 - coverage)
    amount = smoothstep(threshold - 0.3, threshold + 0.3, patches) * inside
    fine = smooth_noise(rng, width, height, 0.3 * px_per_mm)
    if sprouts_per_mm2 > 0:
        moss = np.asarray(SUBSTRATE.dark_algae_bgr, np.float32) * (0.8 + 0.18 * fine)[..., None]
        weight = amount * float(rng.uniform(0.15, 0.85))
        colour, cover = _sprouts(amount, sprouts_per_mm2, px_per_mm, rng)
        moss += (colour - moss) * cover[..., None]
        np.maximum(weight, cover, out=weight)
        blend_into(canvas, window, moss, weight)
        return
    film, dots = ((0.9, 0.0), (0.45, 1.0), (0.7, 1.0))[int(rng.integers(0, 3))]
    moss = np.asarray(SUBSTRATE.moss_bgr, np.float32) * (0.8 + 0.18 * fine)[..., None]
    speckle = smoothstep(1.6, 2.0, smooth_noise(rng, width, height, 0.45 * px_per_mm)) * dots
    moss += (np.asarray(SUBSTRATE.algae_bgr, np.float32) - moss) * speckle[..., None]
    blend_into(canvas, window, moss, amount * np.maximum(film, speckle))


def _sprouts(
    amount: np.ndarray, per_mm2: float, px_per_mm: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Bright green specks over the patches: (BGR float32 colour, coverage 0..1). One candidate per cell of
    a jittered grid, kept where the patch is, so specks seldom run together into something leaf-sized."""
    height, width = amount.shape
    s = SUBSTRATE
    spacing = px_per_mm / math.sqrt(per_mm2)
    nx, ny = int(math.ceil(width / spacing)), int(math.ceil(height / spacing))
    gx, gy = np.meshgrid(np.arange(nx), np.arange(ny))
    xs = ((gx + rng.uniform(0.25, 0.75, gx.shape)) * spacing).ravel()
    ys = ((gy + rng.uniform(0.25, 0.75, gy.shape)) * spacing).ravel()
    inside = (xs < width) & (ys < height)
    xs, ys = xs[inside], ys[inside]
    keep = rng.uniform(size=len(xs)) < amount[ys.astype(int), xs.astype(int)]
    xs, ys = xs[keep], ys[keep]
    hue, sat, val = (float(rng.uniform(*band)) for band in s.sprout_hsv)
    colour = np.zeros((height, width, 3), np.uint8)
    cover = np.zeros((height, width), np.uint8)
    for x, y in zip(xs, ys, strict=True):
        radius = float(rng.uniform(*s.sprout_mm)) * px_per_mm / 2
        centre = (int(round(x * SHIFT)), int(round(y * SHIFT)))
        hsv = np.uint8([[[np.clip(hue + rng.normal(0, 3), 0, 179), sat, np.clip(val * rng.normal(1, 0.12), 0, 255)]]])
        bgr = tuple(int(v) for v in cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0])
        cv2.circle(colour, centre, int(round((radius + 1.0) * SHIFT)), bgr, -1, cv2.LINE_8, SHIFT_BITS)
        cv2.circle(cover, centre, max(1, int(round(radius * SHIFT))), 255, -1, cv2.LINE_AA, SHIFT_BITS)
    return colour.astype(np.float32), cover.astype(np.float32) * np.float32(1.0 / 255.0)


def blend_into(canvas: np.ndarray, window: tuple[slice, slice], colour: np.ndarray, amount: np.ndarray) -> None:
    """canvas[window] (uint8 BGR) moves towards `colour` (float32 BGR) by `amount` (0..1 per pixel)."""
    region = canvas[window].astype(np.float32)
    region += (colour - region) * amount[..., None]
    np.clip(region, 0, 255, out=region)
    canvas[window] = region.astype(np.uint8)
