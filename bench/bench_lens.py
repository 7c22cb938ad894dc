"""Lens distortion (issue 13): how far barrel distortion may bend the tray before the grid leaves the cells.

A wide-angle camera close over the conveyor, or a cheap webcam, bends straight walls: the tray's middle bulges out
and its corners are drawn in. The grid fit takes each row and column band's walls on a straight-line trend (plus the
drift its neighbours agree on), so a strong enough bend puts corner cells off their openings. Every figure here is on
**rendered** pictures: bench_labelled_boxes' near-upright JPEG trays of 50, 72, 128 and 200 cells, each distorted by
the radial model below at strength `k`, its box drawn round the distorted cell grid and read as `cullreplant eval`
reads a labels file (the shipped classifier, the evidence rule and the review). At strength `k` the corner of the
picture shows the scene 1 + k half-diagonals out from the centre, so a scene point at the corner moves in by about 4, 8
and 13 % of the half-diagonal at k 0.05, 0.1 and 0.2 (a mild webcam to a near fisheye). Per
strength: the cells right, the cull decisions right, the wrong decisions acted on blindly, the trays held, and the
farthest any analysed cell lies from its true centre, in pitches. No real photograph is used.
"""

from __future__ import annotations

import cv2
import numpy as np

SEED = 9400
STRENGTHS = (0.0, 0.05, 0.1, 0.15, 0.2)
TRAYS, QUICK_TRAYS = 12, 4


def run(quick: bool = False) -> dict:
    from bench.bench_labelled_boxes import analyse_labelled, cells_off_pitch, labelled_tray, photograph, score_figures
    from classifier.cnn.datasets import PhotoTray
    from classifier.errors import RoiError
    from classifier.photo_score import score_photographs
    from classifier.pipeline import cnn_classifier
    from core.config import load_config

    config = load_config()
    cnn = cnn_classifier(None, config.classifier)
    figures: dict = {"rendered": True, "seed": SEED}
    for k in STRENGTHS[::2] if quick else STRENGTHS:
        rng = np.random.default_rng([SEED, 0])  # the same trays at every strength
        photos, centres, trays, off = {}, {}, [], []
        for index in range(QUICK_TRAYS if quick else TRAYS):
            image, box, truth, true_centres, (rows, cols) = photograph(index, 0.0, rng)
            tray = labelled_tray(PhotoTray, index, rows, cols, distorted_box(box, image.shape, k), truth)
            photos[tray.image_path], centres[tray.image_path] = distorted(image, k), distorted_points(true_centres, image.shape, k)
            trays.append(tray)

        def analyse(tray, photos=photos, centres=centres, off=off):
            analysis = analyse_labelled(photos[tray.image_path], tray, config, cnn)
            off.append(cells_off_pitch(analysis, centres[tray.image_path], tray.spec))
            return analysis

        score = score_photographs(trays, analyse, config.cull.confidence_min, (RoiError,)).to_dict()
        figures[f"k_{k:g}"] = {**score_figures(score), "cells_off_pitch_max": round(max(off, default=0.0), 2)}
    return figures


def _centre_and_scale(shape) -> tuple[float, float, float]:
    height, width = shape[:2]
    return (width - 1) / 2.0, (height - 1) / 2.0, float(np.hypot(width, height) / 2.0)


def distorted(image: np.ndarray, k: float) -> np.ndarray:
    """The picture through a barrel lens of strength `k`: the output pixel at radius r (a share of the half-diagonal)
    shows the scene at r (1 + k r^2)."""
    cx, cy, scale = _centre_and_scale(image.shape)
    ys, xs = np.mgrid[0 : image.shape[0], 0 : image.shape[1]].astype(np.float32)
    dx, dy = (xs - cx) / scale, (ys - cy) / scale
    gain = 1.0 + k * (dx * dx + dy * dy)
    return cv2.remap(image, (cx + dx * gain * scale).astype(np.float32), (cy + dy * gain * scale).astype(np.float32),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def distorted_points(points_px, shape, k: float) -> np.ndarray:
    """Where scene points land in the distorted picture (the inverse of `distorted`'s map, by fixed-point steps)."""
    cx, cy, scale = _centre_and_scale(shape)
    u = (np.asarray(points_px, dtype=np.float64).reshape(-1, 2) - (cx, cy)) / scale
    r_scene = np.hypot(u[:, 0], u[:, 1])
    r = r_scene.copy()
    for _ in range(60):  # r (1 + k r^2) = r_scene; converges for k r^2 < 1/3
        r = r_scene / (1.0 + k * r * r)
    shrink = np.divide(r, r_scene, out=np.ones_like(r), where=r_scene > 0)
    return u * shrink[:, None] * scale + (cx, cy)


def distorted_box(box, shape, k: float) -> tuple[float, float, float, float]:
    """The upright box a person draws round the distorted cell grid: round the distorted corners and edge middles of
    the undistorted box, kept inside the picture."""
    x0, y0, x1, y1 = box
    xm, ym = (x0 + x1) / 2, (y0 + y1) / 2
    points = distorted_points([(x0, y0), (x1, y0), (x1, y1), (x0, y1), (xm, y0), (xm, y1), (x0, ym), (x1, ym)], shape, k)
    height, width = shape[:2]
    return (max(0.0, float(points[:, 0].min())), max(0.0, float(points[:, 1].min())),
            min(width - 1.0, float(points[:, 0].max())), min(height - 1.0, float(points[:, 1].max())))
