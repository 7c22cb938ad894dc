"""Replay for fine-tuning: cells the model already knows, mixed into every epoch so that learning one
corrected tray does not make it forget the rest (the rehearsal remedy for catastrophic forgetting).

The replay comes from a data-set folder (its train split) or is rendered on the fly with the default
recipe, keeping out the looks the checkpoint's own training set held out, so a held-out-looks
experiment stays honest. Either way it is drawn with a seed, so a fine-tune is reproducible.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from classifier.cnn.data import DatasetError, load_images, scan_image_folder, split_roots


def data_recipe(root: str | Path) -> dict:
    """The recipe a built data set was rendered with (dataset.json), or {} for other folders."""
    path = Path(root) / "dataset.json"
    if not path.is_file():
        return {}
    try:
        return dict(json.loads(path.read_text()).get("recipe") or {})
    except (ValueError, AttributeError):
        return {}


def replay_from_folder(root: str | Path, count: int, size: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """`count` cells drawn without replacement from a data set's train split (or the whole folder)."""
    roots = split_roots(root)
    samples = scan_image_folder(roots["train"] if roots and "train" in roots else root)
    chosen = np.random.default_rng(seed).permutation(len(samples))[: max(0, count)]
    return load_images([samples[i] for i in sorted(chosen)], size)


def replay_rendered(count: int, size: int, seed: int, hold_out: tuple[str, ...] = (), max_trays: int = 12):
    """`count` cells from trays rendered now with the default recipe (held-out looks kept out), labelled by truth."""
    from classifier.cnn.datasets import SceneRecipe, render_scene_cells
    from classifier.cnn.preprocess import resize_cell
    from core.config import CLASSES, ClassifierConfig

    recipe = SceneRecipe(hold_out=tuple(hold_out))
    config = ClassifierConfig()
    images: list[np.ndarray] = []
    labels: list[int] = []
    for index in range(max_trays):
        for cell, info in render_scene_cells(index, seed, recipe, config):
            images.append(resize_cell(cell.image, size).transpose(2, 0, 1))
            labels.append(CLASSES.index(info["label"]))
        if len(images) >= count:
            break
    if not images:
        raise DatasetError("replay: no cells rendered")
    chosen = np.sort(np.random.default_rng(seed).permutation(len(images))[:count])
    return np.stack([images[i] for i in chosen]), np.array([labels[i] for i in chosen], np.int64)
