"""Looks never trained on, through the whole pipeline (issue 13, item 2): the held-out-looks model on the test trays
of each held-out look, the CNN alone and with the evidence rule and the tray review, rendered.

The held-out-looks model (`held2.pt`) is not shipped: it is trained by the two commands in
classifier/models/MODEL_CARD.md ("Held-out looks"; about 15 min on the 2 cores here). Point CULLREPLANT_HELDOUT_MODEL
at it; without it this benchmark says how to build it and returns no figures. The trays are those of the
`test-heldlooks` set (`SceneRecipe(hold_out=HELD, show=HELD)`, seed 7101, 12 per look), rendered again here, each
analysed with its true outline as the region. 3-class = empty / weak / healthy; cull decision = healthy kept vs
the rest culled (what the machine does). Every figure is on rendered pictures.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

HELD = ("leaf_colour=pale_yellow_green", "substrate=coco", "tray_material=grey_plastic", "leaf_shape=elongated")
SEED = 7101
TRAYS_PER_LOOK = 12


def run(quick: bool = False) -> dict:
    model_path = Path(os.environ.get("CULLREPLANT_HELDOUT_MODEL", "held2.pt"))
    if not model_path.is_file():
        return {"skipped": f"no held-out-looks model at {model_path}: build it with the commands of MODEL_CARD.md "
                           "('Held-out looks') and set CULLREPLANT_HELDOUT_MODEL"}
    from classifier.cnn.datasets import SceneRecipe, draw_scene
    from classifier.cnn.inference import CellClassifier
    from classifier.pipeline import analyse_tray
    from core.config import ClassifierConfig
    from scene import render_tray

    model = CellClassifier.load(model_path)
    with_rule = dataclasses.replace(ClassifierConfig(), min_grid_contrast=0.0)
    configs = {"cnn": dataclasses.replace(with_rule, evidence_rule=False), "pipeline": with_rule}
    recipe = SceneRecipe(hold_out=HELD, show=HELD)
    counts: dict[str, dict[str, int]] = {}
    for index in range((1 if quick else TRAYS_PER_LOOK) * len(HELD)):
        plan, truth, params, render_seed = draw_scene(recipe, index, SEED)
        look = _shown(index, plan)
        scene = render_tray(plan["spec"], truth, params, seed=render_seed)
        true = np.array([t.cls for t in scene.truth])
        tally = counts.setdefault(look, {"cells": 0, "trays_flagged": 0})
        tally["cells"] += len(true)
        for name, config in configs.items():
            analysis = analyse_tray(scene.image, plan["spec"], roi=np.asarray(scene.tray_corners_px), method="cnn", cnn=model,
                                    config=config)
            predicted = np.array(analysis.classes())
            for key, value in (("right", predicted == true), ("cull_right", (predicted == "healthy") == (true == "healthy")),
                               ("seedlings_called_empty", (true != "empty") & (predicted == "empty"))):
                tally[f"{name}_{key}"] = tally.get(f"{name}_{key}", 0) + int(value.sum())
            if name == "pipeline":
                tally["trays_flagged"] += int(analysis.review.needed)
    figures: dict = {"rendered": True, "model": str(model_path)}
    for look, tally in counts.items():
        figures[f"{look}_cells"] = tally["cells"]
        figures[f"{look}_trays_flagged"] = tally["trays_flagged"]
        for name in configs:
            figures[f"{look}_{name}_3class_pct"] = round(100.0 * tally[f"{name}_right"] / tally["cells"], 2)
            figures[f"{look}_{name}_cull_decision_pct"] = round(100.0 * tally[f"{name}_cull_right"] / tally["cells"], 2)
            figures[f"{look}_{name}_seedlings_called_empty"] = tally[f"{name}_seedlings_called_empty"]
    return figures


def _shown(index: int, plan: dict) -> str:
    """The held-out look tray `index` shows (the recipe steps its shown looks on as SceneRecipe.tray does)."""
    for look in HELD:
        axis, value = look.split("=")
        if plan["looks"].get(axis) == value:
            return look
    raise RuntimeError(f"tray {index} shows none of the held-out looks: {plan['looks']}")
