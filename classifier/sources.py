"""Where frames come from: one interface for files, folders, cameras, streams and snapshot URLs.

The host's camera loop, the dashboard's picture test and `cullreplant classify` all open a
source from one line of text (the `camera.source` option), so the rules live here once:

| text | source |
|---|---|
| `3`, `/dev/video0` | OpenCV camera (device index or V4L2 device) |
| `rtsp://...`, `rtsps://...` | OpenCV stream (FFmpeg) |
| `http(s)://...` | probed once: `multipart/x-mixed-replace` is an MJPEG stream read through OpenCV, an image is a snapshot URL fetched per frame |
| `mjpeg+http://...`, `snapshot+http://...` | the same without the probe |
| a folder | its images in sorted name order, one per read, then `EndOfSource` |
| a file (or `file://...`) | the image, read again on every call (a camera may rewrite it) |

Every error is a `SourceError`/`ImageError` (both `UserError`) that names the source; a source
that stops answering raises `SourceTimeout` after `timeout_s` instead of blocking the caller.
"""

from __future__ import annotations

import dataclasses
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from classifier.errors import EndOfSource, ImageError, SourceError, SourceTimeout
from classifier.images import IMAGE_SUFFIXES, check_image, decode_image, folder_images, quiet_opencv, read_image

DEFAULT_TIMEOUT_S = 5.0
_MAX_SNAPSHOT_BYTES = 64 * 1024 * 1024


@dataclass(frozen=True)
class Frame:
    image_bgr: np.ndarray = field(repr=False)
    t_s: float  # wall-clock time (time.time()) when the frame was taken
    source: str  # the source text, for records and messages
    name: str = ""  # what this frame is within its source: a file name, a frame number


class ImageSource(Protocol):
    text: str

    def read(self) -> Frame: ...

    def close(self) -> None: ...


class FileSource:
    """One image file, read again on every call."""

    def __init__(self, path: Path, text: str):
        self.path = path
        self.text = text
        read_image(path)  # refuse a bad file at open, not at the first frame

    def read(self) -> Frame:
        return Frame(read_image(self.path), time.time(), self.text, self.path.name)

    def close(self) -> None:
        pass


class FolderSource:
    """The images of a folder in sorted name order, one per read."""

    def __init__(self, path: Path, text: str, *, loop: bool = False):
        self.text = text
        self.loop = loop
        self.paths = folder_images(path)
        if not self.paths:
            raise SourceError(f"{text}: folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
        self.position = 0

    def read(self) -> Frame:
        if self.position >= len(self.paths):
            if not self.loop:
                raise EndOfSource(f"{self.text}: no more images (all {len(self.paths)} read)")
            self.position = 0
        path = self.paths[self.position]
        self.position += 1
        return Frame(read_image(path), time.time(), self.text, path.name)

    def close(self) -> None:
        pass


class SnapshotSource:
    """An HTTP URL that returns one encoded image per request (e.g. the bench camera's snapshot.jpg)."""

    def __init__(self, url: str, text: str, *, timeout_s: float):
        self.url = url
        self.text = text
        self.timeout_s = timeout_s
        self.count = 0

    def read(self) -> Frame:
        data = _http_get(self.url, self.text, self.timeout_s)
        self.count += 1
        return Frame(decode_image(data, self.text), time.time(), self.text, str(self.count))

    def close(self) -> None:
        pass


class CameraSource:
    """A device or stream read through cv2.VideoCapture, with a hard timeout on every read.

    FFmpeg honours the open/read timeouts for network streams, but a V4L2 device or a stalled
    decoder may still block, so each read also runs in a worker thread that is abandoned after
    `timeout_s`; the source is then closed and later reads fail at once."""

    def __init__(self, target: int | str, text: str, *, timeout_s: float):
        self.text = text
        self.timeout_s = timeout_s
        self.count = 0
        self.capture = None
        self._broken: str | None = None
        self._hung = False
        timeout_ms = int(timeout_s * 1000)
        params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, timeout_ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, timeout_ms]
        self.capture = self._call(lambda: _open_capture(target, params), "opening")
        if self.capture is None or not self.capture.isOpened():
            self.close()
            raise SourceError(f"{text}: cannot open camera or stream")

    def read(self) -> Frame:
        if self._broken:
            raise SourceError(f"{self.text}: {self._broken}")
        ok, image = self._call(self._read, "reading a frame")
        if not ok or image is None:
            self.close()
            self._broken = "stream ended or the camera stopped sending frames"
            raise SourceError(f"{self.text}: {self._broken}")
        self.count += 1
        return Frame(check_image(image, self.text), time.time(), self.text, str(self.count))

    def _read(self):
        with quiet_opencv():
            return self.capture.read()

    def close(self) -> None:
        """Release the device; a capture still blocked in a worker thread is left to that thread."""
        if self.capture is not None and not self._hung:
            self.capture.release()
        self.capture = None
        self._broken = self._broken or "closed"

    def _call(self, function, what: str):
        result: list = []
        errors: list[BaseException] = []

        def work() -> None:
            try:
                result.append(function())
            except BaseException as exc:  # noqa: BLE001 - handed over to the caller's thread
                errors.append(exc)

        worker = threading.Thread(target=work, name=f"camera {self.text}", daemon=True)
        worker.start()
        worker.join(self.timeout_s + 1.0)
        if worker.is_alive():
            self._hung = True
            self._broken = f"timed out after {self.timeout_s:g} s {what}"
            raise SourceTimeout(f"{self.text}: {self._broken}")
        if errors:
            if isinstance(errors[0], cv2.error):
                raise SourceError(f"{self.text}: OpenCV failed {what}: {str(errors[0]).strip().splitlines()[-1]}")
            raise errors[0]
        return result[0]


class CorrectedSource:
    """Another source's frames, each passed through `correct` (the lens correction, classifier.lens) as it is read."""

    def __init__(self, source: ImageSource, correct: Callable[[np.ndarray], np.ndarray]):
        self.source = source
        self.text = source.text
        self._correct = correct

    def read(self) -> Frame:
        frame = self.source.read()
        try:
            image = self._correct(frame.image_bgr)
        except ImageError as exc:
            raise ImageError(f"{self.text}: {exc}") from None
        return dataclasses.replace(frame, image_bgr=image)

    def close(self) -> None:
        self.source.close()


def open_source(text: str, *, timeout_s: float = DEFAULT_TIMEOUT_S, loop: bool = False,
                correct: Callable[[np.ndarray], np.ndarray] | None = None) -> ImageSource:
    """The source that `text` names (see the module table); `loop` restarts a folder at its end; `correct` (the lens
    correction) is applied to every frame it gives."""
    source = _open(text, timeout_s, loop)
    return CorrectedSource(source, correct) if correct is not None else source


def _open(text: str, timeout_s: float, loop: bool) -> ImageSource:
    raw = str(text).strip()
    if not raw:
        raise SourceError("empty image source: give a file, folder, camera index or URL")
    if timeout_s <= 0:
        raise SourceError(f"{raw}: timeout_s must be positive, got {timeout_s!r}")
    scheme = raw.split("://", 1)[0].lower() if "://" in raw else ""
    if scheme in ("mjpeg+http", "mjpeg+https"):
        return CameraSource(raw.split("+", 1)[1], raw, timeout_s=timeout_s)
    if scheme in ("snapshot+http", "snapshot+https"):
        return SnapshotSource(raw.split("+", 1)[1], raw, timeout_s=timeout_s)
    if scheme in ("rtsp", "rtsps", "rtmp", "udp", "tcp"):
        return CameraSource(raw, raw, timeout_s=timeout_s)
    if scheme in ("http", "https"):
        if _is_stream(raw, timeout_s):
            return CameraSource(raw, raw, timeout_s=timeout_s)
        return SnapshotSource(raw, raw, timeout_s=timeout_s)
    if scheme == "file":
        return _path_source(Path(urllib.parse.unquote(urllib.parse.urlparse(raw).path)), raw, loop)
    if scheme:
        raise SourceError(f"{raw}: unknown source scheme {scheme!r} (file, folder, camera index, rtsp://, http(s)://)")
    if raw.isdigit():
        return CameraSource(int(raw), raw, timeout_s=timeout_s)
    if raw.startswith("/dev/video"):
        return CameraSource(raw, raw, timeout_s=timeout_s)
    return _path_source(Path(raw), raw, loop)


def _path_source(path: Path, text: str, loop: bool) -> ImageSource:
    if path.is_dir():
        return FolderSource(path, text, loop=loop)
    if path.exists():
        return FileSource(path, text)
    raise SourceError(f"{text}: no such file or folder (nor a camera index or URL)")


def _open_capture(target: int | str, params: list[int]):
    backend = cv2.CAP_FFMPEG if isinstance(target, str) and "://" in target else cv2.CAP_ANY
    with quiet_opencv():
        return cv2.VideoCapture(target, backend, params)


def _is_stream(url: str, timeout_s: float) -> bool:
    """True for an MJPEG stream (multipart/x-mixed-replace), False for a snapshot URL."""
    try:
        with urllib.request.urlopen(urllib.request.Request(url, method="GET"), timeout=timeout_s) as response:
            kind = response.headers.get_content_type()
    except urllib.error.HTTPError as exc:
        raise SourceError(f"{url}: HTTP {exc.code} {exc.reason}") from None
    except (urllib.error.URLError, OSError) as exc:
        raise SourceError(f"{url}: {_reason(exc, timeout_s)}") from None
    return kind.startswith("multipart/")


def _http_get(url: str, text: str, timeout_s: float) -> bytes:
    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as response:
            kind = response.headers.get_content_type()
            if kind.startswith("multipart/"):
                raise SourceError(f"{text}: is an MJPEG stream ({kind}), not a snapshot URL; use mjpeg+{url}")
            data = response.read(_MAX_SNAPSHOT_BYTES + 1)
    except urllib.error.HTTPError as exc:
        raise SourceError(f"{text}: HTTP {exc.code} {exc.reason}") from None
    except (urllib.error.URLError, OSError) as exc:
        error = SourceTimeout if _is_timeout(exc) else SourceError
        raise error(f"{text}: {_reason(exc, timeout_s)}") from None
    if len(data) > _MAX_SNAPSHOT_BYTES:
        raise ImageError(f"{text}: snapshot larger than {_MAX_SNAPSHOT_BYTES // (1024 * 1024)} MiB")
    return data


def _is_timeout(exc: BaseException) -> bool:
    reason = getattr(exc, "reason", exc)
    return isinstance(reason, TimeoutError) or isinstance(exc, TimeoutError) or "timed out" in str(reason)


def _reason(exc: BaseException, timeout_s: float) -> str:
    if _is_timeout(exc):
        return f"timed out after {timeout_s:g} s"
    reason = getattr(exc, "reason", exc)
    text = getattr(reason, "strerror", None) or str(reason)
    return f"cannot connect: {text}"
