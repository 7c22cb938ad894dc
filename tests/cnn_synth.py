"""Tiny synthetic cell images for the CNN tests: dark substrate, no / a small / a large green plant.

Not a stand-in for the renderer: just images whose class a small network can learn in seconds, so
the training, checkpoint and evaluation code is exercised for real.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

CLASSES = ("empty", "weak", "healthy")
# (substrate BGR, plant BGR) of a look: the standard one, and one the base model never sees (a light substrate
# with pale, low-contrast leaves, as the pale yellow-green nursery trays of issue 13)
LOOKS = {"standard": ((35, 45, 55), (40, 175, 70)), "pale": ((150, 170, 185), (150, 215, 205))}


def cell(rng: np.random.Generator, cls: str, size: int = 40, look: str = "standard") -> np.ndarray:
    substrate, plant = LOOKS[look]
    base = np.array(substrate) + rng.integers(-10, 11, 3)
    image = np.clip(base + rng.normal(0, 8, (size, size, 3)), 0, 255).astype(np.uint8)
    if cls != "empty":
        radius = size * (rng.uniform(0.06, 0.1) if cls == "weak" else rng.uniform(0.28, 0.4))
        centre = (int(size / 2 + rng.integers(-3, 4)), int(size / 2 + rng.integers(-3, 4)))
        axes = (max(1, int(radius)), max(1, int(radius * 0.75)))
        cv2.ellipse(image, centre, axes, float(rng.uniform(0, 180)), 0, 360, plant, -1)
    return image


def write_folder(root: Path, trays: int = 6, cells_per_tray: int = 12, seed: int = 0, size: int = 40,
                 look: str = "standard") -> Path:
    """ROOT/<class>/TRAY__rRcC.png, classes in turn so every tray has all three."""
    rng = np.random.default_rng(seed)
    for t in range(trays):
        for i in range(cells_per_tray):
            cls = CLASSES[i % 3]
            path = root / cls / f"s{seed}t{t}__r1c{i + 1:02d}.png"
            path.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(path), cell(rng, cls, size, look))
    return root


def arrays(n_per_class: int, seed: int, size: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """(N x 3 x size x size uint8, labels) without touching the disk."""
    rng = np.random.default_rng(seed)
    images, labels = [], []
    for i in range(3 * n_per_class):
        images.append(cell(rng, CLASSES[i % 3], size).transpose(2, 0, 1))
        labels.append(i % 3)
    return np.stack(images), np.array(labels, np.int64)
