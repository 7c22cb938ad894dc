"""Fine-tuning from one corrected tray (issue 13), the whole experiment on rendered trays.

1. Render, seeded: one 200-cell tray of a look (the tray the operator corrected), more 200-cell trays of that
   look (its held-out trays: never trained on), trays of the same production as the corrected one (every look
   axis and the cell size the same: the nursery's next trays), and trays of every other look.
2. Run `cullreplant train TUNE --init BASE --out TUNED` as the operator would (a subprocess: its wall time is the
   command's time on this machine, with the load average beside it).
3. Score BASE and TUNED on each set: the CNN alone on the cut cells, and the whole pipeline (`analyse_tray`,
   method cnn: evidence rule and review on) on the same trays rendered again. 3-class = empty / weak / healthy;
   cull decision = healthy kept vs the rest culled (what the machine does).

Every figure is on rendered pictures. The sets are built in a temporary folder each run (about 3 s a tray).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

MODELS = Path(__file__).resolve().parents[1] / "classifier" / "models"
BASE = MODELS / "default.pt"  # the shipped member trained on the standard look only: pale leaves are unseen to it
LOOK = "leaf_colour=pale_yellow_green"  # the real failure
TUNE_SEED, LOOK_SEED, SAME_SEED, OTHER_SEED = 9001, 9101, 9301, 7001
RECIPE: tuple[str, ...] = ()  # extra `cullreplant train` arguments; () = the command's fine-tune defaults


def _sets(quick: bool):
    """name -> (SceneRecipe, seed, trays); the tuned tray first."""
    from classifier.cnn.datasets import SceneRecipe
    from scene.looks import all_but

    tune = SceneRecipe(presets=(200,), show=(LOOK,))
    plan = tune.tray(0, TUNE_SEED)
    cell_px = plan["tray_px"] * max(plan["spec"].pitch_x_mm, plan["spec"].pitch_y_mm) / plan["spec"].outer_x_mm
    production = all_but(*(f"{axis}={value}" for axis, value in plan["looks"].items()))
    return {
        "tune": (tune, TUNE_SEED, 1),
        "look": (SceneRecipe(presets=(200,), show=(LOOK,)), LOOK_SEED, 2 if quick else 8),
        "same_production": (SceneRecipe(presets=(200,), hold_out=production, cell_px=(0.85 * cell_px, 1.15 * cell_px)),
                            SAME_SEED, 2 if quick else 6),
        "other_looks": (SceneRecipe(hold_out=(LOOK,)), OTHER_SEED, 4 if quick else 16),
    }


def _confusion(truth, predicted) -> np.ndarray:
    matrix = np.zeros((3, 3), np.int64)
    np.add.at(matrix, (np.asarray(truth), np.asarray(predicted)), 1)
    return matrix


def _scores(matrix: np.ndarray) -> dict:
    from classifier.cnn.evaluate import metrics_from_confusion
    from core.config import CLASSES

    m = metrics_from_confusion(matrix, CLASSES)
    return {"3class_pct": round(100 * m["accuracy"], 2), "cull_pct": round(100 * m["cull_decision_accuracy"], 2),
            "confusion": matrix.tolist()}


def _cnn_alone(classifier, root: Path) -> dict:
    from classifier.cnn.data import load_images, scan_image_folder

    images, labels = load_images(scan_image_folder(root, classifier.class_names), classifier.input_size)
    predicted = np.concatenate([classifier.logits(images[i : i + 200]).argmax(1).numpy() for i in range(0, len(images), 200)])
    return _scores(_confusion(labels, predicted))


def _pipeline(classifiers: dict, recipe, seed: int, trays: int) -> dict:
    """Each tray rendered once and analysed by every model, as the host does (its true outline as the region)."""
    from classifier.cnn.datasets import draw_scene
    from classifier.pipeline import analyse_tray
    from core.config import CLASSES, ClassifierConfig
    from scene import render_tray

    config = dataclasses.replace(ClassifierConfig(), min_grid_contrast=0.0)
    matrices = {name: np.zeros((3, 3), np.int64) for name in classifiers}
    flagged = dict.fromkeys(classifiers, 0)
    for index in range(trays):
        plan, truth, params, render_seed = draw_scene(recipe, index, seed)
        scene = render_tray(plan["spec"], truth, params, seed=render_seed)
        true = [CLASSES.index(t.cls) for t in scene.truth]
        for name, classifier in classifiers.items():
            analysis = analyse_tray(scene.image, plan["spec"], roi=np.asarray(scene.tray_corners_px), method="cnn",
                                    cnn=classifier, config=config)
            matrices[name] += _confusion(true, [CLASSES.index(c.cls) for c in analysis.cells])
            flagged[name] += int(analysis.review.needed)
    return {name: {**_scores(matrices[name]), "trays_flagged_for_review": flagged[name]} for name in classifiers}


def run(quick: bool = False, base: Path = BASE, recipe: tuple[str, ...] = RECIPE) -> dict:
    import torch

    from classifier.cnn.datasets import build_scene_dataset
    from classifier.cnn.inference import CellClassifier

    torch.set_num_threads(1)
    sets = _sets(quick)
    figures: dict = {"rendered": True, "base": base.name, "look": LOOK, "recipe": " ".join(recipe) or "fine-tune defaults",
                     "load_1min_before": round(os.getloadavg()[0], 2)}
    with tempfile.TemporaryDirectory(prefix="bench-finetune-") as tmp:
        roots = {}
        for name, (scene_recipe, seed, trays) in sets.items():
            test = 0.0 if name == "tune" else 1.0
            build_scene_dataset(Path(tmp) / name, trays=trays, seed=seed, val_fraction=0.0, test_fraction=test, recipe=scene_recipe)
            roots[name] = Path(tmp) / name / ("train" if name == "tune" else "test")
            figures[f"{name}_cells"] = sum(1 for _ in roots[name].rglob("*.png"))
        tuned = Path(tmp) / "tuned.pt"
        command = [sys.executable, "-m", "cullreplant", "train", str(Path(tmp) / "tune"), "--init", str(base), "--out", str(tuned),
                   "--no-progress", *recipe]
        started = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(MODELS.parents[1])))
        figures["train_command_s"] = round(time.perf_counter() - started, 1)
        figures["load_1min_after_train"] = round(os.getloadavg()[0], 2)
        if done.returncode != 0:
            raise RuntimeError(f"cullreplant train failed: {done.stderr.strip().splitlines()[-1:]}")
        classifiers = {"base": CellClassifier.load(base), "tuned": CellClassifier.load(tuned)}
        for name in ("look", "same_production", "other_looks"):
            for model, classifier in classifiers.items():
                for key, value in _cnn_alone(classifier, roots[name]).items():
                    figures[f"cnn_{name}_{model}_{key}"] = value
            scene_recipe, seed, trays = sets[name]
            for model, scores in _pipeline(classifiers, scene_recipe, seed, trays).items():
                for key, value in scores.items():
                    figures[f"pipeline_{name}_{model}_{key}"] = value
    for kind in ("cnn", "pipeline"):
        for name in ("look", "same_production", "other_looks"):
            figures[f"{kind}_{name}_gain_3class_points"] = round(
                figures[f"{kind}_{name}_tuned_3class_pct"] - figures[f"{kind}_{name}_base_3class_pct"], 2)
    return figures
