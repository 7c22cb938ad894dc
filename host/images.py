"""Tray pictures on disk (the records keep their paths) and the dashboard's test pictures in memory.

Files are written to a temporary name and renamed, so a host killed while saving leaves no
half picture behind a record. Image ids are the file's path under the image folder, checked
against a strict pattern before any file is opened, so an id from a browser cannot name any
other file.
"""

from __future__ import annotations

import os
import re
import threading
import time
from collections import OrderedDict
from pathlib import Path

import cv2
import numpy as np

from core.errors import UserError

_ID_RE = re.compile(r"^(?:\d{8}/[a-z0-9][a-z0-9-]{0,80}|test-\d{1,9})$")
JPEG_QUALITY = 90
TEST_IMAGES_KEPT = 16


class ImageNotFound(UserError):
    """An image id that names no picture."""


class ImageStore:
    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self._lock = threading.Lock()
        self._tests: OrderedDict[str, bytes] = OrderedDict()
        self._test_counter = 0

    def save(self, image_bgr: np.ndarray, name: str, *, t_s: float | None = None) -> tuple[str, Path]:
        """Keep a picture; returns (image id, file path). `name` is lower-case letters, digits and dashes."""
        if not re.fullmatch(r"[a-z0-9][a-z0-9-]{0,80}", name):
            raise ValueError(f"bad image name {name!r}")
        day = time.strftime("%Y%m%d", time.localtime(time.time() if t_s is None else t_s))
        image_id = f"{day}/{name}"
        path = self.folder / f"{image_id}.jpg"
        data = encode_jpeg(image_bgr)
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_suffix(f".tmp{os.getpid()}")
        temporary.write_bytes(data)
        os.replace(temporary, path)
        return image_id, path

    def keep_test(self, image_bgr: np.ndarray) -> str:
        """A picture of the dashboard's algorithm or picture test: kept in memory only, the last few."""
        data = encode_jpeg(image_bgr)
        with self._lock:
            self._test_counter += 1
            image_id = f"test-{self._test_counter}"
            self._tests[image_id] = data
            while len(self._tests) > TEST_IMAGES_KEPT:
                self._tests.popitem(last=False)
        return image_id

    def jpeg(self, image_id: str) -> bytes:
        if not isinstance(image_id, str) or not _ID_RE.match(image_id):
            raise ImageNotFound(f"no image {image_id!r}")
        if image_id.startswith("test-"):
            with self._lock:
                data = self._tests.get(image_id)
            if data is None:
                raise ImageNotFound(f"image {image_id} is no longer kept (only the last {TEST_IMAGES_KEPT} test pictures are)")
            return data
        path = self.folder / f"{image_id}.jpg"
        try:
            return path.read_bytes()
        except OSError:
            raise ImageNotFound(f"no image {image_id} under {self.folder}") from None


def encode_jpeg(image_bgr: np.ndarray) -> bytes:
    ok, buffer = cv2.imencode(".jpg", image_bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise ValueError("OpenCV could not encode the picture as JPEG")
    return buffer.tobytes()
