"""render_tray: one seeded photograph of a tray with the exact truth of every cell.

Random streams are split by purpose (tray texture, each cell's substrate, each plant, belt, sensor
noise per frame), so re-rendering a tray after some cells changed keeps the rest of it identical:
the bench world photographs the same tray before and after culling and replanting.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from core.tray import TraySpec
from scene.camera import View, canvas_to_tray, make_view
from scene.materials import MATERIAL_TABLE
from scene.optics import background, expose, project
from scene.params import SceneError, SceneParams
from scene.plant_draw import CellSite, draw_label, draw_plant, realise
from scene.plants import grow
from scene.tray_body import (
    BodyStyle,
    CellGrid,
    SubstrateMix,
    TrayLook,
    cell_window_px,
    paint_cavity,
    paint_moss,
    paint_stains,
    render_body,
    render_substrate,
)
from scene.truth import CellTruth

_TRAY, _CELL, _PLANT, _BELT, _SENSOR, _LABEL, _STAIN = 1, 2, 3, 4, 5, 6, 7


@dataclass(frozen=True, eq=False)
class RenderedScene:
    """A photograph and its truth. Areas are in the rectified top view: the tray at `px_per_mm`,
    origin at its outer top-left corner; a cell's box is its pitch rectangle (`cell_box_px`)."""

    image: np.ndarray  # BGR uint8, as decoded from `jpeg` when compressed
    spec: TraySpec
    truth: tuple[CellTruth, ...]
    params: SceneParams
    seed: int
    tray_corners_px: np.ndarray  # 4 x 2: outer TL, TR, BR, BL in image px
    cell_centres_px: np.ndarray  # cells x 2, row-major
    tray_to_image: np.ndarray  # 3 x 3 homography: tray mm -> image px
    px_per_mm: float
    own_leaf_area_px: np.ndarray  # cells; the seedling's own leaves, wherever they reach
    green_in_box_px: np.ndarray  # cells; every leaf pixel inside the cell's box, neighbours' included
    neighbour_crossing: np.ndarray  # cells, bool: a neighbour's leaf reaches into this cell's box
    moss: np.ndarray  # cells, bool
    jpeg: bytes  # the encoded photograph (b"" when jpeg_quality is 0)

    @property
    def mm_per_px(self) -> float:
        return 1.0 / self.px_per_mm

    @property
    def own_leaf_area_mm2(self) -> np.ndarray:
        return self.own_leaf_area_px / self.px_per_mm**2

    @property
    def green_in_box_mm2(self) -> np.ndarray:
        return self.green_in_box_px / self.px_per_mm**2

    @property
    def rectified_size(self) -> tuple[int, int]:
        """(width, height) of the rectified top view the areas refer to."""
        return (int(math.ceil(self.spec.outer_x_mm * self.px_per_mm)), int(math.ceil(self.spec.outer_y_mm * self.px_per_mm)))

    def cell_box_px(self, index: int, px_per_mm: float | None = None) -> tuple[int, int, int, int]:
        """A cell's pitch box in the rectified top view: (x0, y0, x1, y1), pixel ends exclusive."""
        row0, col0 = divmod(index, self.spec.cols)
        return cell_window_px(_grid_of(self.spec, self.params), row0, col0, px_per_mm or self.px_per_mm)

    def rectified(self, px_per_mm: float | None = None) -> np.ndarray:
        """The photograph warped back to the top view by the true homography (what a perfect `roi`
        step would give), at `px_per_mm` (default: the truth's scale), origin at the tray's outer corner."""
        scale = px_per_mm or self.px_per_mm
        size = (int(math.ceil(self.spec.outer_x_mm * scale)), int(math.ceil(self.spec.outer_y_mm * scale)))
        matrix = self.tray_to_image @ canvas_to_tray(scale)
        return cv2.warpPerspective(self.image, matrix, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)

    def to_dict(self) -> dict:
        """The truth as JSON-ready data (the image itself excluded)."""
        return {
            "tray": self.spec.to_dict(),
            "seed": self.seed,
            "image_size": [int(self.image.shape[1]), int(self.image.shape[0])],
            "tray_corners_px": self.tray_corners_px.round(3).tolist(),
            "mm_per_px": self.mm_per_px,
            "cells": [
                {
                    "row": index // self.spec.cols + 1,
                    "col": index % self.spec.cols + 1,
                    "class": truth.cls,
                    "stage_days": round(truth.stage_days, 2),
                    "centre_px": self.cell_centres_px[index].round(3).tolist(),
                    "own_leaf_area_px": int(self.own_leaf_area_px[index]),
                    "own_leaf_area_mm2": round(float(self.own_leaf_area_mm2[index]), 2),
                    "green_in_box_px": int(self.green_in_box_px[index]),
                    "green_in_box_mm2": round(float(self.green_in_box_mm2[index]), 2),
                    "neighbour_crossing": bool(self.neighbour_crossing[index]),
                    "moss": bool(self.moss[index]),
                    "fallen": truth.fallen,
                    "label": truth.label,
                }
                for index, truth in enumerate(self.truth)
            ],
        }


def _grid_of(spec: TraySpec, params: SceneParams) -> CellGrid:
    return CellGrid.from_spec(spec, MATERIAL_TABLE[params.material])


def _check_inputs(spec: TraySpec, truth: tuple[CellTruth, ...], seed: int) -> None:
    if len(truth) != spec.cell_count:
        raise SceneError(f"tray {spec.name} has {spec.cell_count} cells but {len(truth)} cell truths were given")
    for index, cell in enumerate(truth):
        if not isinstance(cell, CellTruth):
            raise SceneError(f"cell truth {index} is a {type(cell).__name__}, not a CellTruth")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SceneError(f"seed must be a non-negative integer, got {seed!r}")


def _paint_tray(spec: TraySpec, truth: tuple[CellTruth, ...], params: SceneParams, seed: int, grid: CellGrid,
                view: View) -> tuple[np.ndarray, np.ndarray, TrayLook]:
    """Stage 1: the empty tray body, its stains, and each cell's cavity or moss (no plants yet)."""
    material = MATERIAL_TABLE[params.material]
    scale = view.px_per_mm
    tray_rng = np.random.default_rng([seed, _TRAY])
    mix = SubstrateMix(params.substrate_moisture_pct, params.peat_tone, params.grit_grade, params.grit_cover, params.grit_pale,
                       params.substrate)
    look = TrayLook.draw(material, mix, tray_rng)
    canvas, alpha = render_body(BodyStyle(grid, material, look, scale, params.light_dir_deg), view.canvas_size, tray_rng)
    if params.stain > 0:
        paint_stains(canvas, grid, look, params.stain, scale, np.random.default_rng([seed, _STAIN]))
    for index, cell in enumerate(truth):
        row0, col0 = divmod(index, spec.cols)
        cell_rng = np.random.default_rng([seed, _CELL, index])
        if not cell.plug or cell.fallen:
            paint_cavity(canvas, grid, look, row0, col0, scale, cell_rng)
        elif cell.moss > 0:
            paint_moss(canvas, grid, row0, col0, cell.moss, scale, cell_rng, cell.sprouts)
    return canvas, alpha, look


@dataclass
class _LeafTally:
    """Stage 2's bookkeeping: each cell's own leaf area, where neighbours' leaves cross in, all leaf pixels."""

    boxes: list[tuple[int, int, int, int]]
    own: np.ndarray
    crossing: np.ndarray
    leaf_mask: np.ndarray

    def add(self, spec: TraySpec, index: int, drawn) -> None:
        row0, col0 = divmod(index, spec.cols)
        solid = drawn.mask >= 128
        self.own[index] = int(np.count_nonzero(solid))
        h, w = drawn.mask.shape
        window = self.leaf_mask[drawn.y0 : drawn.y0 + h, drawn.x0 : drawn.x0 + w]
        np.maximum(window, drawn.mask, out=window)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r, c = row0 + dr, col0 + dc
                if (dr or dc) and 0 <= r < spec.rows and 0 <= c < spec.cols:
                    x0, y0, x1, y1 = self.boxes[r * spec.cols + c]
                    sub = solid[max(y0 - drawn.y0, 0) : max(y1 - drawn.y0, 0), max(x0 - drawn.x0, 0) : max(x1 - drawn.x0, 0)]
                    if sub.any():
                        self.crossing[r * spec.cols + c] = True

    def green_in_boxes(self) -> np.ndarray:
        return np.array([np.count_nonzero(self.leaf_mask[y0:y1, x0:x1] >= 128) for x0, y0, x1, y1 in self.boxes], np.int64)


def _draw_plants(canvas: np.ndarray, spec: TraySpec, truth: tuple[CellTruth, ...], params: SceneParams, seed: int,
                 grid: CellGrid, look: TrayLook, scale: float) -> _LeafTally:
    """Stage 2: labels and seedlings onto the canvas, cell by cell, tallying their leaf pixels."""
    count = spec.cell_count
    tally = _LeafTally([cell_window_px(grid, *divmod(i, spec.cols), scale) for i in range(count)],
                       np.zeros(count, np.int64), np.zeros(count, bool), np.zeros(canvas.shape[:2], np.uint8))
    angle = math.radians(params.light_dir_deg)
    light = (math.cos(angle), math.sin(angle))
    opening_mm = (2 * grid.half_open_mm[0], 2 * grid.half_open_mm[1])

    def plug_texture(size, rng):
        return render_substrate(look, size[0], size[1], scale, rng) * np.float32(0.9)

    for index, cell in enumerate(truth):
        row0, col0 = divmod(index, spec.cols)
        site = CellSite(grid.cell_centre_mm(row0, col0), grid.pitch_mm, opening_mm, spec.depth_mm)
        if cell.label:
            draw_label(canvas, site, scale, light, np.random.default_rng([seed, _LABEL, index]))
        if not cell.has_plant:
            continue
        plant_rng = np.random.default_rng(cell.plant_seed if cell.plant_seed is not None else [seed, _PLANT, index])
        plant = grow(cell, plant_rng)
        placed = realise(cell, plant, site, scale, plant_rng)
        drawn = draw_plant(canvas, placed, scale, light, plant_rng, plug_texture)
        if drawn is not None:
            tally.add(spec, index, drawn)
    return tally


def render_tray(spec: TraySpec, truth: Sequence[CellTruth], params: SceneParams = SceneParams(), seed: int = 0) -> RenderedScene:
    """Render one photograph of `spec` holding `truth` (row-major, one per cell)."""
    truth = tuple(truth)
    _check_inputs(spec, truth, seed)
    view = make_view(spec, params)
    scale = view.px_per_mm
    grid = _grid_of(spec, params)
    canvas, alpha, look = _paint_tray(spec, truth, params, seed, grid, view)
    tally = _draw_plants(canvas, spec, truth, params, seed, grid, look, scale)
    image = project(canvas, alpha, view, background(view, params, np.random.default_rng([seed, _BELT])))
    image, jpeg = expose(image, view, params, np.random.default_rng([seed, _SENSOR, params.frame]))

    centres_mm = [spec.centre_mm(c.row, c.col) for c in spec.cells()]
    return RenderedScene(
        image=image,
        spec=spec,
        truth=truth,
        params=params,
        seed=seed,
        tray_corners_px=view.corners_px(),
        cell_centres_px=view.project(centres_mm),
        tray_to_image=view.tray_to_image,
        px_per_mm=scale,
        own_leaf_area_px=tally.own,
        green_in_box_px=tally.green_in_boxes(),
        neighbour_crossing=tally.crossing,
        moss=np.array([c.moss > 0 and c.plug and not c.fallen for c in truth]),
        jpeg=jpeg,
    )
