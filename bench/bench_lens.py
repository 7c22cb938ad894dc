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

Then the same trays corrected as a user would (`camera.lens`): the lens calibrated by classifier.lens (`cullreplant
camera calibrate`) from rendered chessboard photographs taken through the same lens at the tray photograph's size,
every picture undistorted by it, the box drawn round the cell grid as it then shows (`k_K_calibrated`, with the
calibration's reprojection error).
"""

from __future__ import annotations

import dataclasses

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
        if k > 0:
            figures[f"k_{k:g}_calibrated"] = _calibrated(k, photos, centres, trays, config, cnn)
    return figures


def _calibrated(k: float, photos: dict, centres: dict, trays: list, config, cnn) -> dict:
    """The trays of one strength through the lens correction, each calibrated on chessboards at its own size."""
    from bench.bench_labelled_boxes import analyse_labelled, cells_off_pitch, score_figures
    from classifier.errors import RoiError
    from classifier.lens import Undistorter, calibrate
    from classifier.photo_score import score_photographs
    from classifier.photo_spec import spec_for_box

    corrected, moved, off, rms = {}, {}, [], []
    boxed = []
    for tray in trays:
        image = photos[tray.image_path]
        height, width = image.shape[:2]
        views = {f"board{i}": distorted(view, k) for i, view in enumerate(chessboard_views(width, height))}
        calibration = calibrate(views, BOARD_CORNERS, 25.0)
        rms.append(calibration.rms_px)
        undistort = Undistorter(calibration.lens)
        corrected[tray.image_path] = undistort(image)
        moved[tray.image_path] = undistort.points(centres[tray.image_path], width, height)
        box = _box_round(undistort.points(_edge_points(tray.roi), width, height), image.shape)
        boxed.append(dataclasses.replace(tray, roi=box, spec=spec_for_box(tray.spec.rows, tray.spec.cols, box)))

    def analyse(tray):
        analysis = analyse_labelled(corrected[tray.image_path], tray, config, cnn)
        off.append(cells_off_pitch(analysis, moved[tray.image_path], tray.spec))
        return analysis

    score = score_photographs(boxed, analyse, config.cull.confidence_min, (RoiError,)).to_dict()
    return {**score_figures(score), "cells_off_pitch_max": round(max(off, default=0.0), 2),
            "calibration_rms_px_max": round(max(rms), 3)}


BOARD_SQUARES = (10, 7)
BOARD_CORNERS = (BOARD_SQUARES[0] - 1, BOARD_SQUARES[1] - 1)


def chessboard_views(width: int, height: int, count: int = 10, seed: int = 0, reach: float = 0.75) -> list[np.ndarray]:
    """A printed chessboard of BOARD_SQUARES (and a white margin) as a pinhole camera of this frame size sees it in
    `count` poses: tilted up to 26 degrees either way, turned, anywhere in the picture and wholly in it (a calibration's
    photographs, before any lens: boards in the middle and in the corners; `reach` below 0.75 keeps them nearer the
    middle)."""
    rng = np.random.default_rng(seed)
    square_px = 40
    columns, rows = BOARD_SQUARES
    board = np.full(((rows + 2) * square_px, (columns + 2) * square_px), 255, np.uint8)
    for row in range(rows):
        for column in range(columns):
            if (row + column) % 2 == 0:
                board[(row + 1) * square_px:(row + 2) * square_px, (column + 1) * square_px:(column + 2) * square_px] = 0
    board_h, board_w = board.shape
    focal_px = 1.1 * max(width, height)
    matrix = np.array([[focal_px, 0, width / 2], [0, focal_px, height / 2], [0, 0, 1.0]])
    outline = np.float64([[0, 0, 0], [board_w, 0, 0], [board_w, board_h, 0], [0, board_h, 0]]) - [board_w / 2, board_h / 2, 0]
    flat = np.float32([[0, 0], [board_w, 0], [board_w, board_h], [0, board_h]])
    views = []
    while len(views) < count:
        turn = np.array([rng.uniform(-0.45, 0.45), rng.uniform(-0.45, 0.45), rng.uniform(-0.3, 0.3)])
        distance = rng.uniform(1.2, 2.0) * focal_px * board_w / min(width, height)
        # the board into every part of the picture, its corners too, as a calibration wants (else the correction is
        # extrapolated there)
        half_view = np.array([width, height]) / 2 / focal_px * distance
        place = np.array([*(rng.uniform(-reach, reach, 2) * half_view), distance])
        corners = cv2.projectPoints(outline, turn, place, matrix, None)[0].reshape(-1, 2)
        if corners.min() < 10 or (corners[:, 0].max() > width - 10) or (corners[:, 1].max() > height - 10):
            continue
        view = cv2.warpPerspective(board, cv2.getPerspectiveTransform(flat, np.float32(corners)), (width, height),
                                   flags=cv2.INTER_AREA, borderValue=140)
        views.append(cv2.cvtColor(view, cv2.COLOR_GRAY2BGR))
    return views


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
    return _box_round(distorted_points(_edge_points(box), shape, k), shape)


def _edge_points(box) -> list[tuple[float, float]]:
    """A box's corners and edge middles: where a bend shows most."""
    x0, y0, x1, y1 = box
    xm, ym = (x0 + x1) / 2, (y0 + y1) / 2
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (xm, y0), (xm, y1), (x0, ym), (x1, ym)]


def _box_round(points: np.ndarray, shape) -> tuple[float, float, float, float]:
    """The upright box round `points`, kept inside the picture."""
    height, width = shape[:2]
    return (max(0.0, float(points[:, 0].min())), max(0.0, float(points[:, 1].min())),
            min(width - 1.0, float(points[:, 0].max())), min(height - 1.0, float(points[:, 1].max())))
