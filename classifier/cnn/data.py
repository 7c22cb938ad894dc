"""Image-folder data sets (`ROOT/{empty,weak,healthy}/*.png`), their hash, and the split by tray.

A cell image's file name starts with its tray's id (`TRAY__r03c07.png`), so a split keeps all
cells of one tray together: cells of one tray share lighting, camera and neighbours, and letting
them leak across splits would flatter the validation figures. A file without `__` is its own tray.
A data set built by `cullreplant dataset` has `train/`, `val/` and `test/` roots side by side.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.config import CLASSES
from core.errors import UserError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
SPLITS = ("train", "val", "test")
TRAY_SEPARATOR = "__"


class DatasetError(UserError):
    """A data-set folder that cannot be used; the message names the folder and what is expected."""


@dataclass(frozen=True)
class Sample:
    path: Path
    label: int
    tray_id: str


def tray_id_of(path: Path) -> str:
    stem = path.stem
    return stem.split(TRAY_SEPARATOR, 1)[0] if TRAY_SEPARATOR in stem else stem


def scan_image_folder(root: str | Path, class_names: tuple[str, ...] = CLASSES) -> list[Sample]:
    """Every image under ROOT/<class>/, sorted, labelled by its folder."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"data set {root}: not a folder")
    present = [c for c in class_names if (root / c).is_dir()]
    if not present:
        raise DatasetError(f"data set {root}: expected class folders {', '.join(class_names)} (ROOT/<class>/*.png)")
    samples = []
    for label, name in enumerate(class_names):
        folder = root / name
        if folder.is_dir():
            files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            samples.extend(Sample(p, label, tray_id_of(p)) for p in files)
    if not samples:
        raise DatasetError(f"data set {root}: the class folders hold no images ({', '.join(IMAGE_SUFFIXES)})")
    return samples


def split_roots(root: str | Path) -> dict[str, Path] | None:
    """The train/val/test roots of a built data set (those present), or None for a plain image folder."""
    root = Path(root)
    found = {s: root / s for s in SPLITS if (root / s).is_dir()}
    return found or None


def split_by_tray(samples: list[Sample], val_fraction: float, seed: int) -> tuple[list[Sample], list[Sample]]:
    """Train / validation by whole trays, chosen by a seeded shuffle of the tray ids."""
    trays = sorted({s.tray_id for s in samples})
    if len(trays) < 2:
        raise DatasetError("cannot split by tray: all images belong to one tray (name files TRAY__CELL.png)")
    order = np.random.default_rng(seed).permutation(len(trays))
    n_val = min(len(trays) - 1, max(1, round(len(trays) * val_fraction)))
    val_trays = {trays[i] for i in order[:n_val]}
    return [s for s in samples if s.tray_id not in val_trays], [s for s in samples if s.tray_id in val_trays]


def dataset_hash(samples: list[Sample], root: str | Path) -> str:
    """SHA-256 over every image's class, relative path and bytes: names the exact data a model saw."""
    digest = hashlib.sha256()
    root = Path(root)
    for sample in sorted(samples, key=lambda s: str(s.path)):
        digest.update(f"{sample.label}:{sample.path.relative_to(root).as_posix()}\n".encode())
        digest.update(sample.path.read_bytes())
    return digest.hexdigest()


def load_images(samples: list[Sample], size: int) -> tuple[np.ndarray, np.ndarray]:
    """(N x 3 x size x size uint8 BGR, N int64 labels), every image resized as at inference."""
    import cv2

    from classifier.cnn.preprocess import resize_cell

    images = np.zeros((len(samples), 3, size, size), np.uint8)
    for i, sample in enumerate(samples):
        image = cv2.imread(str(sample.path), cv2.IMREAD_COLOR)
        if image is None:
            raise DatasetError(f"{sample.path}: not a readable image")
        images[i] = resize_cell(image, size).transpose(2, 0, 1)
    return images, np.array([s.label for s in samples], np.int64)


def read_manifest(root: str | Path) -> dict[Path, dict]:
    """The rows of the manifest.csv that `cullreplant dataset` wrote beside ROOT (or in it), by resolved image path."""
    import csv

    root = Path(root)
    for folder in (root, root.parent):
        path = folder / "manifest.csv"
        if path.is_file():
            with path.open(newline="") as handle:
                return {(folder / row["path"]).resolve(): row for row in csv.DictReader(handle)}
    return {}
