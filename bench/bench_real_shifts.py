"""The real photographs under camera shifts (issue 13): how the shipped classifier holds when the same real trays
are taken smaller, with a colour cast, darker or brighter, blurred, noisier, harder JPEG, more or less saturated, with
every hue turned a little, in uneven light, vignetted or with glare, turned on the image, or with the region drawn by
hand less exactly than the labels' one, under grow lights, or by a camera tilted away from square-on.

A nursery's camera differs from the ones that took `shared/data/real` (PlantCV / Donald Danforth Plant Science Center:
CC BY 4.0, MIT and MPL-2.0; each folder's SOURCE.md gives the attribution). Each labelled tray goes through the whole
pipeline (`analyse_tray`, the shipped CNN, the evidence rule, the labels' region scaled with the picture), and each
clear cell (not `borderline`) is scored: 3-class, the cull decision (healthy kept vs the rest culled), and of the wrong
cull decisions how many the machine would act on blindly (weak for empty is no wrong action: both are culled and
replanted): on a tray whose review is not needed (a tray that needs it is held
for the operator, cull.review_action) and at or above `cull.confidence_min` (an unsure cell goes by
`cull.unsure_action`).

Every figure here is on **real photographs, perturbed**; none of them chose or trained a model (MODEL_CARD.md).
The shifts are fixed (the noise seeded): the figures are reproducible. Set CULLREPLANT_REAL_PHOTOS to another folder
of labelled photographs in the same format to run it on those.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

REAL = Path(os.environ.get("CULLREPLANT_REAL_PHOTOS", Path(__file__).resolve().parents[2] / "shared" / "data" / "real"))


def _pixels(change):
    """A shift of the pixels only: the region stays where it was."""
    return lambda image, roi: (change(image), roi)


def _scaled(factor: float):
    return lambda image, roi: (cv2.resize(image, None, fx=factor, fy=factor, interpolation=cv2.INTER_AREA),
                               tuple(v * factor for v in roi))


def _per_channel(blue: float, green: float, red: float):
    return _pixels(lambda image: np.clip(image * np.float32([blue, green, red]), 0, 255).astype(np.uint8))


def _gamma(gamma: float):
    table = np.clip(255.0 * (np.arange(256) / 255.0) ** gamma, 0, 255).astype(np.uint8)
    return _pixels(lambda image: cv2.LUT(image, table))


def _jpeg(quality: int):
    return _pixels(lambda image: cv2.imdecode(cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])[1], cv2.IMREAD_COLOR))


def _blurred(sigma_px: float):
    return _pixels(lambda image: cv2.GaussianBlur(image, (0, 0), sigma_px))


def _hsv(channel: int, scale: float = 1.0, add: int = 0):
    def change(image):
        hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV).astype(np.int32)
        if channel == 0:
            hsv[..., 0] = (hsv[..., 0] + add) % 180
        else:
            hsv[..., channel] = np.clip(hsv[..., channel] * scale, 0, 255)
        return cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2BGR)

    return _pixels(change)


def _noisy(sigma: float):
    return _pixels(lambda image: np.clip(image + np.random.default_rng(0).normal(0.0, sigma, image.shape), 0, 255).astype(np.uint8))


def _shade(darkest: float):
    """Uneven light: the picture darkens steadily to `darkest` of its brightness at the left edge (a shadow, a lamp)."""

    def change(image):
        ramp = np.linspace(darkest, 1.0, image.shape[1], dtype=np.float32)[None, :, None]
        return np.clip(image * ramp, 0, 255).astype(np.uint8)

    return _pixels(change)


def _vignette(strength: float):
    """The lens darkens the corners: brightness 1 - strength x r^2, r = 1 at the corners."""

    def change(image):
        height, width = image.shape[:2]
        yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
        r2 = (((xx - width / 2) / (width / 2)) ** 2 + ((yy - height / 2) / (height / 2)) ** 2) / 2
        return np.clip(image * (1 - strength * r2)[..., None], 0, 255).astype(np.uint8)

    return _pixels(change)


def _glare(spots: int, radius_share: float):
    """Specular glare: `spots` bright blurs (+200 at their centres, `radius_share` of the region's shorter side) at
    seeded places over the region."""

    def shift(image, roi):
        rng = np.random.default_rng(3)
        x0, y0, x1, y1 = roi
        radius = radius_share * min(x1 - x0, y1 - y0)
        height, width = image.shape[:2]
        yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
        out = image.astype(np.float32)
        for _ in range(spots):
            cx, cy = rng.uniform(x0, x1), rng.uniform(y0, y1)
            out += 200 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * radius * radius))[..., None]
        return np.clip(out, 0, 255).astype(np.uint8), roi

    return shift


def turned_picture(image: np.ndarray, degrees: float) -> tuple[np.ndarray, np.ndarray]:
    """The picture turned about its centre (its edges replicated), and the 2x3 matrix that takes its points along."""
    height, width = image.shape[:2]
    matrix = cv2.getRotationMatrix2D((width / 2, height / 2), degrees, 1.0)
    return cv2.warpAffine(image, matrix, (width, height), borderMode=cv2.BORDER_REPLICATE), matrix


def _turned(degrees: float):
    """The camera turned on the tray; the person draws the upright box around the turned region."""

    def shift(image, roi):
        turned, matrix = turned_picture(image, degrees)
        x0, y0, x1, y1 = roi
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float64) @ matrix[:, :2].T + matrix[:, 2]
        return turned, (*corners.min(axis=0), *corners.max(axis=0))

    return shift


def tilted_picture(image: np.ndarray, share: float, edge: str) -> tuple[np.ndarray, np.ndarray]:
    """The picture as a camera tilted away from square-on takes it: the far edge (`top`, or `left` for a tilt to the
    side) `share` of its length shorter at each end (a keystone; edges replicated), and the 3x3 matrix that takes its
    points along."""
    height, width = image.shape[:2]
    square = np.float32([[0, 0], [width, 0], [width, height], [0, height]])
    if edge == "top":
        keystone = np.float32([[width * share, 0], [width * (1 - share), 0], [width, height], [0, height]])
    elif edge == "left":
        keystone = np.float32([[0, height * share], [width, 0], [width, height], [0, height * (1 - share)]])
    else:
        raise ValueError(f"tilt edge {edge!r}: expected 'top' or 'left'")
    matrix = cv2.getPerspectiveTransform(square, keystone)
    return cv2.warpPerspective(image, matrix, (width, height), borderMode=cv2.BORDER_REPLICATE), matrix


def _tilted(share: float, edge: str):
    """The camera tilted; the person draws the upright box around the tray as it now shows."""

    def shift(image, roi):
        tilted, matrix = tilted_picture(image, share, edge)
        x0, y0, x1, y1 = roi
        corners = cv2.perspectiveTransform(np.float32([[[x0, y0], [x1, y0], [x1, y1], [x0, y1]]]), matrix)[0]
        return tilted, (*corners.min(axis=0), *corners.max(axis=0))

    return shift


def _region(grow: float = 0.0, move: float = 0.0):
    """The region drawn by hand: `grow` of its size larger on every side (negative: smaller), moved by `move` of its width."""

    def shift(image, roi):
        x0, y0, x1, y1 = roi
        dx, dy, step = (x1 - x0) * grow, (y1 - y0) * grow, (x1 - x0) * move
        height, width = image.shape[:2]
        return image, (max(0.0, x0 - dx + step), max(0.0, y0 - dy + step), min(width - 1.0, x1 + dx + step),
                       min(height - 1.0, y1 + dy + step))

    return shift


SHIFTS = {
    "as_taken": lambda image, roi: (image, roi),
    "half_size": _scaled(0.5),
    "quarter_size": _scaled(0.25),
    "warm_cast": _per_channel(0.8, 1.0, 1.2),
    "cool_cast": _per_channel(1.2, 1.0, 0.85),
    "darker_gamma_1.6": _gamma(1.6),
    "brighter_gamma_0.6": _gamma(0.6),
    "dim_x0.6": _per_channel(0.6, 0.6, 0.6),
    "jpeg_30": _jpeg(30),
    "blur_1.5px": _blurred(1.5),
    "noise_8": _noisy(8.0),
    "saturation_x0.5": _hsv(1, scale=0.5),
    "saturation_x1.5": _hsv(1, scale=1.5),
    "hue_+8": _hsv(0, add=8),
    "hue_-8": _hsv(0, add=-8),
    "shade_to_0.35": _shade(0.35),
    "vignette_0.6": _vignette(0.6),
    "glare_3_spots": _glare(3, 0.08),
    "turned_2deg": _turned(2.0),
    "turned_5deg": _turned(5.0),
    "region_3pct_loose": _region(grow=0.03),
    "region_8pct_loose": _region(grow=0.08),
    "region_3pct_tight": _region(grow=-0.03),
    "region_moved_4pct": _region(move=0.04),
}
# Grow lights (red and blue LEDs): green falls far below the other channels, beyond every rendered training picture,
# and classifier.white_balance takes the cast out. Run here, not in bench_real_shift_pairs (whose pairs stay as they were).
GROW_LIGHT_SHIFTS = {
    "magenta_cast": _per_channel(1.15, 0.75, 1.2),
    "strong_magenta_cast": _per_channel(1.3, 0.6, 1.3),
    "grow_light_cast": _per_channel(1.4, 0.55, 1.1),
}
# A hand-held or badly mounted camera, not square-on to the tray: its far edge 6 % or 10 % shorter at each end. Run
# here, not in bench_real_shift_pairs, like the grow lights.
TILT_SHIFTS = {
    "tilted_6pct_top": _tilted(0.06, "top"),
    "tilted_10pct_top": _tilted(0.10, "top"),
    "tilted_6pct_side": _tilted(0.06, "left"),
    "tilted_10pct_side": _tilted(0.10, "left"),
}
QUICK = ("as_taken", "half_size", "warm_cast", "jpeg_30")


@dataclass(frozen=True)
class RealTrays:
    """The labelled real trays, their photographs read once, and what analyses them (the shipped configuration)."""

    photographs: int
    trays: list
    images: dict  # id(tray) -> BGR photograph
    config: object
    cnn: object

    def figures(self) -> dict:
        return {"real_photographs_perturbed": True, "photographs": self.photographs, "trays": len(self.trays)}


def real_trays() -> RealTrays | None:
    """None where there are no labelled real photographs."""
    from classifier.cnn.datasets import trays_from_labels
    from classifier.pipeline import cnn_classifier
    from core.config import load_config

    labels = sorted(REAL.glob("*/labels.json"))
    if not labels:
        return None
    config = load_config()
    trays = [tray for path in labels for tray in trays_from_labels(path)]
    images = {id(tray): cv2.imread(str(tray.image_path), cv2.IMREAD_COLOR) for tray in trays}
    return RealTrays(len(labels), trays, images, config, cnn_classifier(None, config.classifier))


def score_counts(score) -> dict:
    """The counts both real-photograph benches report of one scoring (classifier.photo_score.PhotoScore)."""
    return {"clear": score.clear, "right": score.right, "cull_right": score.cull_right,
            "wrong_decision_acted_on": score.wrong_decisions_acted_on, "refused": len(score.refused),
            "trays_for_review": score.trays_for_review}


def no_photographs() -> dict:
    """The figures of a run with no photographs (a new dict: the runner adds its wall time to it)."""
    return {"skipped": f"no labelled real photographs in {REAL} (set CULLREPLANT_REAL_PHOTOS)"}


def run(quick: bool = False) -> dict:
    from classifier.errors import RoiError
    from classifier.photo_score import score_photographs

    real = real_trays()
    if real is None:
        return no_photographs()
    trays, images, config, cnn = real.trays, real.images, real.config, real.cnn
    figures = real.figures()
    shifts = {**SHIFTS, **GROW_LIGHT_SHIFTS, **TILT_SHIFTS}
    for name in QUICK if quick else shifts:
        def analyse(tray, shift=shifts[name]):
            return analyse_shifted(*shift(images[id(tray)], tray.roi), tray, config, cnn)

        score = score_photographs(trays, analyse, config.cull.confidence_min, (RoiError,))
        counts = score_counts(score)
        for key, value in counts.items():
            figures[f"{name}_{key}"] = value
        figures[f"{name}_3class_pct"] = round(100.0 * counts["right"] / max(counts["clear"], 1), 1)
        figures[f"{name}_cull_decision_pct"] = round(100.0 * counts["cull_right"] / max(counts["clear"], 1), 1)
        figures[f"{name}_wrong"] = [f"{w['tray']} ({w['row']},{w['col']}) {w['true']}->{w['predicted']} p {w['confidence']:.2f}"
                                    f"{'' if w['acted_on'] else ' (unsure or tray held for review)'}"
                                    for w in score.wrong]
    return figures


def analyse_shifted(image, roi, tray, config, cnn):
    from classifier.pipeline import analyse_tray

    return analyse_tray(image, tray.spec, roi=roi, method="cnn", config=config.classifier, cnn=cnn, source=str(tray.image_path))
