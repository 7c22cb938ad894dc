"""Labelled boxes drawn roughly (issue 13): how the classes and the grid hold when the box round a tray's cell grid is
off by up to a given share of a pitch at each edge, as a person draws it (`shared/data/real`'s labels are "approximate
axis-aligned boxes around the cell grid").

Every figure here is on **rendered** pictures: near-upright trays (turned up to 2.5 deg, tilted up to 2 deg) of 50, 72,
128 and 200 cells in white foam, black and grey plastic on four backgrounds, each written as a JPEG photograph, its
box drawn round the true cell grid and each edge moved at random by up to `error` pitches, and read as `cullreplant
eval` reads a labels file (the box's rim-less spec, classifier.photo_spec.spec_for_box; the shipped classifier, the
evidence rule and the review). Besides the classes it counts the trays whose cells landed a half pitch or more off
their true centres (`grid_off`): those not held for review are wrong decisions on a whole tray. No real photograph is
used.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

SEED = 9400
ERRORS_PITCH = (0.0, 0.3, 0.5)
TRAYS, QUICK_TRAYS = 24, 4
PRESETS = ("50", "72", "128", "200")
MATERIALS = ("white_foam", "black_plastic", "grey_plastic")
BACKGROUNDS = ("belt_grey", "belt_black", "bench_steel", "belt_green")


def run(quick: bool = False) -> dict:
    from classifier.cnn.datasets import PhotoTray
    from classifier.errors import RoiError
    from classifier.photo_score import score_photographs
    from classifier.pipeline import cnn_classifier
    from core.config import load_config

    config = load_config()
    cnn = cnn_classifier(None, config.classifier)
    figures = {}
    for error in ERRORS_PITCH:
        rng = np.random.default_rng([SEED, round(error * 100)])
        photos, trays, off = {}, [], {}
        for index in range(QUICK_TRAYS if quick else TRAYS):
            image, box, truth, centres, (rows, cols) = photograph(index, error, rng)
            tray = labelled_tray(PhotoTray, index, rows, cols, box, truth)
            photos[tray.image_path], off[tray.image_path] = image, centres
            trays.append(tray)
        grid_off = []

        def analyse(tray, photos=photos, off=off, grid_off=grid_off):
            analysis = analyse_labelled(photos[tray.image_path], tray, config, cnn)
            if cells_off_pitch(analysis, off[tray.image_path], tray.spec) >= 0.5:
                grid_off.append(analysis.review.needed)
            return analysis

        score = score_photographs(trays, analyse, config.cull.confidence_min, (RoiError,)).to_dict()
        figures[f"error_{error:g}_pitch"] = {
            **score_figures(score),
            "grid_off_trays": len(grid_off), "grid_off_not_held": sum(1 for held in grid_off if not held),
        }
    return {"rendered": True, "seed": SEED, **figures}


def score_figures(score: dict) -> dict:
    """The figures of one scoring (classifier.photo_score.PhotoScore.to_dict) that the boxed benches report."""
    return {
        "trays": score["trays"], "clear_cells": score["clear_cells"], "accuracy": score["accuracy"],
        "cull_decision_accuracy": score["cull_decision_accuracy"],
        "wrong_decisions_acted_on_blindly": score["wrong_decisions_acted_on_blindly"],
        "trays_for_review": score["trays_for_review"], "refused": len(score["refused"]),
    }


def photograph(index: int, error: float, rng: np.random.Generator):
    """A rendered tray as a JPEG photograph, its box round the cell grid with each edge off by up to `error` pitch."""
    from core.tray import parse_tray_spec
    from scene import SceneParams, random_truth, render_tray

    spec = parse_tray_spec(PRESETS[index % len(PRESETS)])
    params = SceneParams(material=MATERIALS[index % len(MATERIALS)], tray_px=float(rng.uniform(900, 1600)),
                         rotation_deg=float(rng.uniform(-2.5, 2.5)), tilt_x_deg=float(rng.uniform(-2, 2)),
                         tilt_y_deg=float(rng.uniform(-2, 2)), background=BACKGROUNDS[index % len(BACKGROUNDS)],
                         margin_frac=float(rng.uniform(0.03, 0.12)))
    scene = render_tray(spec, random_truth(spec, rng), params, seed=index)
    image = cv2.imdecode(cv2.imencode(".jpg", scene.image, [cv2.IMWRITE_JPEG_QUALITY, 92])[1], cv2.IMREAD_COLOR)
    grid = _cell_grid_corners(spec, scene.tray_corners_px)
    (x0, y0), (x1, y1) = grid.min(0), grid.max(0)
    pitch = np.array([(x1 - x0) / spec.cols, (y1 - y0) / spec.rows] * 2)
    x0, y0, x1, y1 = np.array([x0, y0, x1, y1]) + rng.uniform(-error, error, 4) * pitch
    height, width = image.shape[:2]
    box = (max(0.0, x0), max(0.0, y0), min(width - 1.0, x1), min(height - 1.0, y1))
    truth = {(i // spec.cols + 1, i % spec.cols + 1): {"class": t.cls} for i, t in enumerate(scene.truth)}
    return image, box, truth, scene.cell_centres_px, (spec.rows, spec.cols)


def _cell_grid_corners(spec, tray_corners_px: np.ndarray) -> np.ndarray:
    """The cell grid's corners in the photograph (the tray's outline less its rim)."""
    outline = np.float32([[0, 0], [spec.outer_x_mm, 0], [spec.outer_x_mm, spec.outer_y_mm], [0, spec.outer_y_mm]])
    to_photo = cv2.getPerspectiveTransform(outline, np.float32(tray_corners_px))
    x0, y0 = (spec.outer_x_mm - spec.cols * spec.pitch_x_mm) / 2, (spec.outer_y_mm - spec.rows * spec.pitch_y_mm) / 2
    x1, y1 = x0 + spec.cols * spec.pitch_x_mm, y0 + spec.rows * spec.pitch_y_mm
    grid = np.float32([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]).reshape(-1, 1, 2)
    return cv2.perspectiveTransform(grid, to_photo).reshape(-1, 2)


def labelled_tray(photo_tray, index: int, rows: int, cols: int, box: tuple, truth: dict):
    from classifier.photo_spec import spec_for_box

    return photo_tray(Path(f"rendered/tray{index:02d}.jpg"), spec_for_box(rows, cols, box), box, truth)


def analyse_labelled(image, tray, config, cnn):
    from classifier.pipeline import analyse_tray

    return analyse_tray(image, tray.spec, roi=tray.roi, method="cnn", config=config.classifier, cnn=cnn,
                        source=str(tray.image_path))


def cells_off_pitch(analysis, true_centres_px: np.ndarray, spec) -> float:
    """The most any analysed cell lies from its true centre, in pitches of the photograph."""
    found = np.array([c.centre_px for c in analysis.cells])
    (x0, y0), (x1, y1) = true_centres_px.min(0), true_centres_px.max(0)
    pitch_px = np.array([(x1 - x0) / max(spec.cols - 1, 1), (y1 - y0) / max(spec.rows - 1, 1)])
    return float((np.abs(found - true_centres_px) / pitch_px).max())
