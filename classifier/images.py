"""Decoding image bytes with the checks OpenCV leaves out.

`cv2.imdecode` returns None for garbage but happily decodes a truncated JPEG or PNG into a
picture whose lower part is grey, and such a picture would be classified as a tray full of
empty cells. So truncation is checked from the container itself (JPEG end-of-image marker,
PNG IEND chunk) before decoding.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from classifier.errors import ImageError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm")
MIN_SIDE_PX = 16

_JPEG_SOI = b"\xff\xd8"
_JPEG_EOI = b"\xff\xd9"
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"IEND\xaeB`\x82"


def decode_image(data: bytes, name: str) -> np.ndarray:
    """BGR uint8 image from encoded bytes; `name` (path or URL) is used in every error."""
    if len(data) == 0:
        raise ImageError(f"{name}: empty file (0 bytes)")
    problem = _container_problem(data)
    if problem:
        raise ImageError(f"{name}: {problem}")
    buffer = np.frombuffer(data, dtype=np.uint8)
    try:
        with quiet_opencv():
            image = cv2.imdecode(buffer, cv2.IMREAD_COLOR)
    except cv2.error:
        image = None
    if image is None or image.size == 0:
        raise ImageError(f"{name}: not a readable image ({len(data)} bytes; expected JPEG, PNG, BMP, TIFF or WebP)")
    return check_image(image, name)


@contextlib.contextmanager
def quiet_opencv() -> Iterator[None]:
    """Keep OpenCV's own warnings off stderr: our error says the same in one line, naming the source."""
    previous = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        cv2.utils.logging.setLogLevel(previous)


def check_image(image: np.ndarray, name: str) -> np.ndarray:
    """The same image as BGR uint8, refused if it cannot hold a tray (tiny, wrong type)."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise ImageError(f"{name}: expected an 8-bit image array, got {type(image).__name__}")
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    elif image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    elif image.shape[2] != 3:
        raise ImageError(f"{name}: expected 1, 3 or 4 colour channels, got {image.shape[2]}")
    height, width = image.shape[:2]
    if min(height, width) < MIN_SIDE_PX:
        raise ImageError(f"{name}: image is {width}x{height} px, too small to show a tray (at least {MIN_SIDE_PX} px a side)")
    return image


# A picture with no colour (a monochrome camera, a grey image): the leaf mask and the CNN tell leaf from substrate by
# colour, so every cell would come out empty, and the walls (found by colour too) are not found. The figure is the
# 99th percentile of how far a pixel's three channels lie apart (0..255), over every 4th pixel each way: 0 for a grey
# picture, JPEG or not; 123-149 on the real photographs of shared/data/real, 25-30 with their saturation cut to a
# fifth; 34-165 on 21 rendered trays of every look and beyond it (chlorotic, teal) (2026-12-24).
COLOUR_SPREAD_MIN = 6.0
_COLOUR_SAMPLE_STEP = 4


def colour_spread(image_bgr: np.ndarray) -> float:
    blue, green, red = cv2.split(np.ascontiguousarray(image_bgr[::_COLOUR_SAMPLE_STEP, ::_COLOUR_SAMPLE_STEP]))
    spread = cv2.subtract(cv2.max(cv2.max(blue, green), red), cv2.min(cv2.min(blue, green), red))
    counts = np.cumsum(np.bincount(spread.ravel(), minlength=256))
    return float(np.searchsorted(counts, 0.99 * counts[-1]))  # the 99th percentile, to the unit


def check_colour(image_bgr: np.ndarray, name: str) -> None:
    """Refuse a picture with no colour, saying so (the pipeline would otherwise say it found no tray, or call every
    cell empty)."""
    spread = colour_spread(image_bgr)
    if spread < COLOUR_SPREAD_MIN:
        raise ImageError(f"{name}: the picture has no colour (its three channels lie {spread:.0f} apart at most): leaves "
                         "cannot be told from the substrate; use a colour camera")


def read_image(path: str | Path) -> np.ndarray:
    """BGR image from a file, with an error naming the file for every way it can be unusable."""
    path = Path(path)
    if not path.exists():
        raise ImageError(f"{path}: no such file")
    if path.is_dir():
        raise ImageError(f"{path}: is a folder, not an image file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ImageError(f"{path}: cannot read: {exc.strerror or exc}") from None
    return decode_image(data, str(path))


def _container_problem(data: bytes) -> str | None:
    if data.startswith(_JPEG_SOI):
        # EOI appears only at the end of a JPEG (0xFF in entropy-coded data is stuffed as FF 00)
        if _JPEG_EOI not in data[-1024:]:
            return f"truncated JPEG ({len(data)} bytes, no end-of-image marker)"
    elif data.startswith(_PNG_SIGNATURE):
        if _PNG_IEND not in data[-64:]:
            return f"truncated PNG ({len(data)} bytes, no IEND chunk)"
    return None
