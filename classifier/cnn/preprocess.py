"""Cell image -> network input, the same for training data and for inference.

Cells arrive as BGR crops of any size (60 px in a 200-cell tray photographed whole, 416 px in the
paper); each is resized to the model's square input with area interpolation, so a data set built
from one camera and a tray from another are seen the same way.
"""

from __future__ import annotations

import cv2
import numpy as np

from core.errors import UserError

# Normalisation of BGR inputs in [0, 1]; stored in every checkpoint, so a retrained model may change it.
DEFAULT_MEAN_BGR = (0.30, 0.38, 0.40)
DEFAULT_STD_BGR = (0.22, 0.22, 0.22)


class CellImageError(UserError):
    """A cell image that cannot be classified (empty, wrong shape or type)."""


def resize_cell(image: np.ndarray, size: int) -> np.ndarray:
    """A BGR uint8 crop as a size x size BGR uint8 image."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise CellImageError(f"cell image must be a uint8 numpy array, got {type(image).__name__} {getattr(image, 'dtype', '')}")
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.ndim != 3 or image.shape[2] not in (3, 4) or image.shape[0] < 2 or image.shape[1] < 2:
        raise CellImageError(f"cell image must be H x W x 3 (BGR) with H, W >= 2, got shape {image.shape}")
    if image.shape[2] == 4:
        image = image[:, :, :3]
    h, w = image.shape[:2]
    interpolation = cv2.INTER_AREA if min(h, w) >= size else cv2.INTER_LINEAR
    return cv2.resize(np.ascontiguousarray(image), (size, size), interpolation=interpolation)


def stack_cells(images: list[np.ndarray], size: int) -> np.ndarray:
    """N x 3 x size x size uint8 (channels first, BGR)."""
    if not images:
        return np.zeros((0, 3, size, size), np.uint8)
    return np.stack([resize_cell(im, size) for im in images]).transpose(0, 3, 1, 2).copy()
