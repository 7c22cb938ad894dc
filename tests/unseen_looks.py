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
# which the shipped model was trained on: chlorotic near-white leaves and teal ones; and the red and
# purple leaves of anthocyanin-rich crops (red lettuce, red cabbage, beet, amaranth), darker than green.
LOOKS = {
    "chlorotic": Look("chlorotic", 30.0, 0.4, 1.25),
    "teal": Look("teal", 104.0, 0.6, 1.0),
    "red": Look("red", 172.0, 1.0, 0.7),
    "purple": Look("purple", 150.0, 0.8, 0.6),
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


def measure(seed: int, trays: int) -> dict[str, dict[str, float]]:
    """Per look (and as rendered): seedlings called empty, 3-class and cull-decision accuracy, and the empty cells with
    moss or a neighbour's leaf made plants, with the shipped classifier and the evidence rule (rendered pictures)."""
    from classifier.pipeline import analyse_tray, cnn_classifier
    from core.config import ClassifierConfig

    shipped = cnn_classifier(None, ClassifierConfig())
    figures = {}
    for name, look in (("as rendered", None), *LOOKS.items()):
        count = dict.fromkeys(("cells", "right", "cull_right", "seedlings", "called_empty", "distractors", "turned_plant",
                               "turned_healthy", "empty", "empty_made_plant"), 0)
        for index in range(trays):
            tray = render_look(index, seed, look, NURSERY_200)
            truth = truth_classes(tray)
            classes = np.array(analyse_tray(tray.image, tray.spec, roi=tray.corners_px, method="cnn", cnn=shipped).classes())
            seedling = truth != "empty"
            distractor = ~seedling & (np.array([t.moss > 0 for t in tray.truth]) | tray.crossing)
            count["cells"] += len(truth)
            count["right"] += int(np.sum(classes == truth))
            count["cull_right"] += int(np.sum((classes == "healthy") == (truth == "healthy")))
            count["seedlings"] += int(seedling.sum())
            count["called_empty"] += int(np.sum(classes[seedling] == "empty"))
            count["empty"] += int((~seedling).sum())
            count["empty_made_plant"] += int(np.sum(classes[~seedling] != "empty"))
            count["distractors"] += int(distractor.sum())
            count["turned_plant"] += int(np.sum(classes[distractor] != "empty"))
            count["turned_healthy"] += int(np.sum(classes[distractor] == "healthy"))
        figures[name] = count
    return figures


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="figures of the evidence rule on rendered trays of unseen leaf colours")
    parser.add_argument("--seed", type=int, default=9100)
    parser.add_argument("--trays", type=int, default=3)
    options = parser.parse_args()
    for name, c in measure(options.seed, options.trays).items():
        print(f"{name:12s} (rendered, seed {options.seed}, {options.trays} trays): seedlings called empty {c['called_empty']} of "
              f"{c['seedlings']} ({c['called_empty'] / c['seedlings']:.2%}); 3-class {c['right'] / c['cells']:.2%}, cull decision "
              f"{c['cull_right'] / c['cells']:.2%}; empty cells made weak/healthy {c['empty_made_plant']} of {c['empty']}; "
              f"moss/neighbour-leaf empties made plants {c['turned_plant']} of {c['distractors']} (healthy {c['turned_healthy']})")
