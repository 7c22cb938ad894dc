"""What the vision tests share: the real photographs in ../shared/data/real (PlantCV / Donald Danforth Plant Science
Center, CC BY 4.0, MIT and MPL-2.0; each folder's SOURCE.md or licence file gives the attribution), read as `eval` reads
them, and a plain synthetic tray drawn to a spec.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from classifier.photo_spec import spec_for_box
from core.config import ClassifierConfig
from core.tray import TraySpec
from core.typedconfig import build

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
PHOTOS = sorted(REAL.glob("*/labels.json")) if REAL.is_dir() else []
needs_photos = pytest.mark.skipif(not PHOTOS, reason="real photographs not present (../shared/data/real)")

# The operator's standard for these Arabidopsis rosettes (the Agronomy paper sets one per crop
# and age): any rosette at all is more than 0.05 % of the cell, a qualified one at least 3.5 %.
ROSETTE_STANDARD = build(ClassifierConfig, {"weak_area_fraction": 0.0005, "healthy_area_fraction": 0.035})
PITCH_MM = 60.0  # assumed: the photographs carry no scale; areas in px are what the labels give


def photo_trays():
    for labels_path in PHOTOS:
        labels = json.loads(labels_path.read_text())
        for number, tray in enumerate(labels["trays"]):
            yield pytest.param(labels_path.parent / labels["image"], tray, id=f"{labels_path.parent.name}-{number}")


def real_spec(tray: dict) -> TraySpec:
    """A rimless grid whose aspect is the labelled region's (a box or four corners; none: square cells), so rectified
    px are photo px, as `eval` reads a labels file (classifier.photo_spec.spec_for_box)."""
    roi = tuple(tray["roi"]) if tray.get("roi") is not None else None
    return spec_for_box(tray["rows"], tray["cols"], roi, pitch_mm=PITCH_MM)


def labelled_class(label: dict) -> str:
    return str(label["class"]).strip().lower()  # as classifier.cnn.datasets reads a person's labels


def synthetic_tray(spec: TraySpec, px_per_mm: float, plants: dict[int, float], *, wall=(235, 235, 235)) -> np.ndarray:
    """A plain top view: white walls, brown substrate, a green disc of `fraction` of the opening per cell."""
    width, height = round(spec.outer_x_mm * px_per_mm), round(spec.outer_y_mm * px_per_mm)
    image = np.full((height, width, 3), wall, dtype=np.uint8)
    rng = np.random.default_rng(1)
    for cell in spec.cells():
        cx, cy = (v * px_per_mm for v in spec.centre_mm(cell.row, cell.col))
        hx, hy = spec.cell_top_x_mm * px_per_mm / 2, spec.cell_top_y_mm * px_per_mm / 2
        cv2.rectangle(image, (round(cx - hx), round(cy - hy)), (round(cx + hx), round(cy + hy)), (40, 60, 85), -1)
        fraction = plants.get(cell.index, 0.0)
        if fraction:
            radius = np.sqrt(fraction * 4 * hx * hy / np.pi)
            cv2.circle(image, (round(cx), round(cy)), round(radius), (60, 190, 70), -1)
    noise = rng.normal(0, 4, image.shape)
    return np.clip(image + noise, 0, 255).astype(np.uint8)
