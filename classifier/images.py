"""Decoding image bytes with the checks OpenCV leaves out.

`cv2.imdecode` returns None for garbage but happily decodes a truncated JPEG or PNG into a
picture whose lower part is grey, and such a picture would be classified as a tray full of
empty cells. So truncation is checked from the container itself (JPEG end-of-image marker,
PNG IEND chunk) before decoding.

Phones write more after the picture's end: a motion photo (Google, Samsung) carries a whole MP4 behind the JPEG, some
cameras a maker's trailer. So when the end marker is not at the file's end, the container is walked, segment by
segment (chunk by chunk for PNG), to find where the picture itself ends: a photograph is refused as truncated only
when its own data stops short, and what follows its end is left out of the decoding.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Iterator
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
_HEIF_BRANDS = {b"heic", b"heix", b"hevc", b"hevx", b"heim", b"heis", b"mif1", b"msf1", b"avif", b"avis"}


def decode_image(data: bytes, name: str) -> np.ndarray:
    """BGR uint8 image from encoded bytes; `name` (path or URL) is used in every error."""
    if len(data) == 0:
        raise ImageError(f"{name}: empty file (0 bytes)")
    data, problem = _picture_data(data)
    if problem:
        raise ImageError(f"{name}: {problem}")
    buffer = np.frombuffer(data, dtype=np.uint8)
    try:
        with quiet_opencv():
            image = cv2.imdecode(buffer, cv2.IMREAD_COLOR | cv2.IMREAD_ANYDEPTH)
            if image is not None and image.dtype == np.uint16:
                image = to_8_bit(image)
            elif image is not None and image.dtype != np.uint8:  # floating-point TIFF: OpenCV's own 8-bit reading
                image = cv2.imdecode(buffer, cv2.IMREAD_COLOR)
    except cv2.error:
        image = None
    if image is None or image.size == 0:
        if data[4:8] == b"ftyp" and data[8:12] in _HEIF_BRANDS:
            raise ImageError(f"{name}: a HEIF/AVIF picture (brand {data[8:12].decode('ascii')}, as iPhones save by "
                             "default), which OpenCV cannot read: save or export it as JPEG or PNG")
        raise ImageError(f"{name}: not a readable image ({len(data)} bytes; expected JPEG, PNG, BMP, TIFF or WebP)")
    return check_image(image, name)


# Machine-vision cameras write 10-, 12- or 14-bit data into 16-bit PNG and TIFF files. Read as 16 bits (what OpenCV's
# 8-bit decoding does, dividing by 256) a 12-bit picture comes out with values 0..15: nearly black, and still "in
# colour", so every cell would be classified on it. A 16-bit picture is scaled by the smallest of these depths that
# holds its values instead (a 16-bit picture whose brightest pixel is under 4096 reads as 12-bit: brightened, never
# clipped).
_CAMERA_BIT_DEPTHS = (10, 12, 14, 16)


def to_8_bit(image: np.ndarray) -> np.ndarray:
    """A 16-bit picture as 8 bits, scaled by the bit depth its values use."""
    brightest = int(image.max())
    bits = next(depth for depth in _CAMERA_BIT_DEPTHS if brightest < 1 << depth)
    return cv2.convertScaleAbs(image, alpha=255.0 / ((1 << bits) - 1))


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


def folder_images(folder: Path) -> list[Path]:
    """The image files of a folder (not its sub-folders), in sorted name order."""
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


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


def _picture_data(data: bytes) -> tuple[bytes, str | None]:
    """The bytes of the picture itself (without what a phone wrote after it), or why it is cut short."""
    for container in _CONTAINERS:
        if data.startswith(container.signature):
            if container.end_mark in data[-container.tail_bytes:]:
                return data, None
            end = container.walk(data)
            if end is None:
                return data, f"truncated {container.name} ({len(data)} bytes, no {container.end_name})"
            return data[:end], None
    return data, None


_JPEG_STANDALONE = {0x01, *range(0xD0, 0xD8)}  # TEM and the restart markers: no length field
_JPEG_SOS, _JPEG_EOI_CODE = 0xDA, 0xD9


def _jpeg_end(data: bytes) -> int | None:
    """Offset just past the primary picture's end-of-image marker, walking its segments (an Exif thumbnail's own
    marker lies inside a segment and is skipped with it); None if the data stops before it."""
    at, size = 2, len(data)
    while at + 1 < size:
        if data[at] != 0xFF:
            return None  # not a marker where one must be: the structure is broken
        code = data[at + 1]
        if code == 0xFF:  # fill byte before a marker
            at += 1
        elif code == _JPEG_EOI_CODE:
            return at + 2
        elif code in _JPEG_STANDALONE:
            at += 2
        elif at + 4 > size:
            return None
        else:
            at += 2 + int.from_bytes(data[at + 2:at + 4], "big")
            if code == _JPEG_SOS:
                at = _jpeg_scan_end(data, at)
                if at is None:
                    return None
    return None


def _jpeg_scan_end(data: bytes, at: int) -> int | None:
    """Offset of the first marker after entropy-coded scan data (stuffed FF 00 and restart markers belong to it)."""
    while True:
        at = data.find(b"\xff", at)
        if at < 0 or at + 1 >= len(data):
            return None
        following = data[at + 1]
        if following == 0x00 or 0xD0 <= following <= 0xD7:
            at += 2
        elif following == 0xFF:
            at += 1
        else:
            return at


def _png_end(data: bytes) -> int | None:
    """Offset just past the IEND chunk, walking the chunks (length, type, data, CRC); None if it is not reached."""
    at, size = len(_PNG_SIGNATURE), len(data)
    while at + 8 <= size:
        length = int.from_bytes(data[at:at + 4], "big")
        kind = data[at + 4:at + 8]
        at += 12 + length
        if at > size:
            return None
        if kind == b"IEND":
            return at
    return None


@dataclasses.dataclass(frozen=True)
class _Container:
    name: str
    signature: bytes
    end_mark: bytes
    end_name: str
    tail_bytes: int  # where the end mark lies in a file with nothing after the picture
    walk: Callable[[bytes], int | None]


# EOI appears only at the end of a JPEG's scan data (0xFF in entropy-coded data is stuffed as FF 00)
_CONTAINERS = (_Container("JPEG", _JPEG_SOI, _JPEG_EOI, "end-of-image marker", 1024, _jpeg_end),
               _Container("PNG", _PNG_SIGNATURE, _PNG_IEND, "IEND chunk", 64, _png_end))
