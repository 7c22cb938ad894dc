"""Rendered trays of looks the CNN was never trained on: the training recipe's trays, their leaves recoloured.

The renderer draws leaves within a colour range (scene/plants.py); real nurseries grow pale
yellow-green and glaucous blue-green seedlings outside it. Each tray is rendered twice with the
same seeds, once with its seedlings and once with every cell empty: the pixels that differ are
the seedlings' (the scene's truth of which pixels are plant), and only those are recoloured,
before the photograph is JPEG-compressed as the recipe asked.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from classifier.cnn.datasets import SceneRecipe, draw_scene
from scene import render_tray
from scene.looks import STANDARD as STANDARD_LOOK
from scene.truth import CellTruth


@dataclass(frozen=True)
class Look:
    """A leaf colour: hue (OpenCV 0..180) the leaves are moved to, and scales of saturation and value."""

    name: str
    hue: float
    saturation_scale: float
    value_scale: float


STANDARD = None
# Beyond the renderer's leaf colours (scene/looks.py: pale yellow-green .. glaucous blue-green),
# which the shipped model was trained on: chlorotic near-white leaves and teal ones.
LOOKS = {
    "chlorotic": Look("chlorotic", 30.0, 0.4, 1.25),
    "teal": Look("teal", 104.0, 0.6, 1.0),
}


@dataclass(frozen=True)
class LookTray:
    image: np.ndarray
    truth: tuple[CellTruth, ...]
    spec: object
    corners_px: np.ndarray
    crossing: np.ndarray  # per cell: a neighbour's leaf reaches in


def render_look(index: int, seed: int, look: Look | None, recipe: SceneRecipe = SceneRecipe()) -> LookTray:
    """The recipe's i-th tray (as the data set builder draws it), its leaves in `look` (None: as rendered)."""
    plan, truth, params, render_seed = draw_scene(recipe, index, seed)
    spec = plan["spec"]
    if look is None:
        scene = render_tray(spec, truth, params, seed=render_seed)
        return LookTray(scene.image, scene.truth, spec, np.asarray(scene.tray_corners_px), scene.neighbour_crossing)
    raw = params.replace(jpeg_quality=0)
    scene = render_tray(spec, truth, raw, seed=render_seed)
    bare = render_tray(spec, [_without_plant(t) for t in truth], raw, seed=render_seed)
    plant = cv2.absdiff(scene.image, bare.image).max(axis=2) > 6
    image = recolour(scene.image, plant, look)
    if params.jpeg_quality:
        image = cv2.imdecode(cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, params.jpeg_quality])[1], cv2.IMREAD_COLOR)
    return LookTray(image, scene.truth, spec, np.asarray(scene.tray_corners_px), scene.neighbour_crossing)


def recolour(image_bgr: np.ndarray, mask: np.ndarray, look: Look) -> np.ndarray:
    """The pixels under `mask` moved to the look's hue (keeping each one's offset from the
    leaves' mean hue), their saturation and value scaled."""
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV).astype(np.float32)
    leaf = hsv[mask]
    leaf[:, 0] = np.clip(look.hue + (leaf[:, 0] - np.median(leaf[:, 0])) * 0.5, 0, 179)
    leaf[:, 1] = np.clip(leaf[:, 1] * look.saturation_scale, 0, 255)
    leaf[:, 2] = np.clip(leaf[:, 2] * look.value_scale, 0, 255)
    hsv[mask] = leaf
    return cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2BGR)


def _without_plant(truth: CellTruth) -> CellTruth:
    if not truth.has_plant:
        return truth
    return CellTruth.empty(moss=truth.moss, species=truth.species, label=truth.label, sprouts=truth.sprouts,
                           plug=truth.plug or truth.fallen)


# The real failure of issue 13 as a recipe: 200-cell white-foam trays from above, cells under 70 px,
# seedlings from the cotyledon pair to the 4-leaf cross.
# The trays are of the standard look (species' leaf colours and shapes, peat, white foam): the
# recolouring, not the renderer, gives their leaves the look.
NURSERY_200 = SceneRecipe(presets=(200,), hold_out=STANDARD_LOOK, cell_px=(55.0, 70.0), stage_days=(8.0, 24.0),
                          unqualified_fraction=(0.15, 0.3))


def truth_classes(tray: LookTray) -> np.ndarray:
    return np.array([t.cls for t in tray.truth])
