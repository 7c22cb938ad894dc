"""Cells cut by the picture's edge (issue 13, item 6): how right the classes are against how much of each cell lies
outside the photograph, which is what `classifier.review.OUTSIDE_SHARE_MAX` (a cell more cut than that is unsure) must
be set from.

Every figure here is on **rendered** pictures: the training recipe's 200-cell white-foam trays of the standard look
(cells 55-70 px, cotyledons to the 4-leaf cross, 15-30 % of the cells bad), each cut four times by a vertical image edge
through a random point of its outer two columns, the region given as the whole tray (beyond the edge), as an operator
draws it on a photograph that misses part of the tray. Each cell is scored by the share of its opening outside the
picture (`CellAnalysis.outside_share`): 3-class, the cull decision (healthy kept vs the rest culled), and the share
left unsure (below `cull.confidence_min`: the operator's rule for unsure cells decides them). No real photograph is used.
"""

from __future__ import annotations

import numpy as np

SEED = 9300
TRAYS, QUICK_TRAYS = 30, 4
CUTS_PER_TRAY = 4
BINS = ((0.0, 0.0), (0.0, 0.1), (0.1, 0.2), (0.2, 0.3), (0.3, 0.4), (0.4, 0.5), (0.5, 0.7), (0.7, 1.0))


def run(quick: bool = False) -> dict:
    from classifier.cnn.datasets import SceneRecipe, draw_scene
    from classifier.pipeline import analyse_tray, cnn_classifier
    from classifier.review import OUTSIDE_SHARE_MAX
    from core.config import ClassifierConfig, load_config
    from scene import render_tray
    from scene.looks import STANDARD

    recipe = SceneRecipe(presets=(200,), hold_out=STANDARD, cell_px=(55.0, 70.0), stage_days=(8.0, 24.0),
                         unqualified_fraction=(0.15, 0.3))
    cnn = cnn_classifier(None, ClassifierConfig())
    confidence_min = load_config().cull.confidence_min
    shares, right, cull_right, unsure = [], [], [], []
    for index in range(QUICK_TRAYS if quick else TRAYS):
        plan, truth, params, render_seed = draw_scene(recipe, index, SEED)
        spec = plan["spec"]
        scene = render_tray(spec, truth, params, seed=render_seed)
        classes = np.array([t.cls for t in scene.truth])
        corners = np.asarray(scene.tray_corners_px, dtype=np.float64)
        left, right_px = corners[:, 0].min(), corners[:, 0].max()
        pitch_px = (right_px - left) / spec.cols
        rng = np.random.default_rng([SEED, index])
        for cut in range(CUTS_PER_TRAY):
            into = (1.0 + rng.uniform()) * pitch_px  # through the outer two columns
            if cut % 2 == 0:  # the right edge
                image, given = scene.image[:, : int(right_px - into)], corners
            else:  # the left edge: the region's x from the new origin
                x0 = int(left + into)
                image, given = scene.image[:, x0:], corners - np.array([x0, 0.0])
            analysis = analyse_tray(image, spec, roi=given, method="cnn", cnn=cnn)
            called = np.array(analysis.classes())
            shares += [cell.outside_share for cell in analysis.cells]
            right += list(called == classes)
            cull_right += list((called == "healthy") == (classes == "healthy"))
            unsure += [cell.confidence < confidence_min for cell in analysis.cells]
    share, ok, decided, doubted = np.array(shares), np.array(right), np.array(cull_right), np.array(unsure)
    figures: dict = {"rendered": True, "trays": QUICK_TRAYS if quick else TRAYS, "cuts_per_tray": CUTS_PER_TRAY,
                     "outside_share_max": OUTSIDE_SHARE_MAX, "bins": []}
    for low, high in BINS:
        inside = (share == 0.0) if high == 0.0 else (share > low) & (share <= high)
        if inside.any():
            figures["bins"].append({"outside_share": "0" if high == 0.0 else f"{low:.0%}-{high:.0%}", "cells": int(inside.sum()),
                                    "3class_pct": round(100.0 * float(ok[inside].mean()), 1),
                                    "cull_decision_pct": round(100.0 * float(decided[inside].mean()), 1),
                                    "unsure_pct": round(100.0 * float(doubted[inside].mean()), 1)})
    return figures


if __name__ == "__main__":
    import json
    import sys

    print(json.dumps(run("--quick" in sys.argv), indent=1))
