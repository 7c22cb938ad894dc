"""The host's cameras: open by the configured source text, reopen after a failure, report health.

A source text may name the capture it wants with `{capture_seq}` (e.g. the bench camera's
`http://127.0.0.1:8081/snapshot.jpg?capture={capture_seq}`): then the frame is the one
taken when that tray passed sensor 1, however late the host asks, as with a camera that is
hardware-triggered by the sensor. Without it the source is read live.
"""

from __future__ import annotations

import threading
import time

from classifier.lens import undistorter
from classifier.sources import Frame, ImageSource, open_source
from core.config import LensConfig
from core.errors import UserError
from host.links import Backoff, LinkHealth


class CameraUnavailable(UserError):
    """No frame: the camera is down (or backing off after a failure); the message says why."""


class CameraLink:
    def __init__(self, source: str, *, name: str = "camera", timeout_s: float = 5.0, reconnect_max_s: float = 10.0,
                 lens: LensConfig | None = None):
        self.text = source
        self.timeout_s = timeout_s
        self.lens = lens if lens is not None else LensConfig()  # camera.lens: its frames are undistorted where they enter
        self._correct = undistorter(self.lens)
        self.health = LinkHealth(name, source)
        self._backoff = Backoff(first_s=0.2, max_s=reconnect_max_s)
        self._lock = threading.Lock()
        self._source: ImageSource | None = None
        self._source_text = ""
        self._retry_at = 0.0

    def retarget(self, source: str, lens: LensConfig | None = None) -> None:
        """Use another source from the next grab on (the operator changed camera.source), or another lens correction
        (`lens`: the configuration's camera.lens, where it differs)."""
        with self._lock:
            if source != self.text:
                self._close()
                self.text = source
                self.health = LinkHealth(self.health.name, source)
                self._retry_at = 0.0
                self._backoff.reset()
            if lens is not None and lens != self.lens:
                self._close()
                self.lens, self._correct = lens, undistorter(lens)

    @property
    def per_capture(self) -> bool:
        return "{capture_seq}" in self.text

    def grab(self, capture_seq: int | None = None, *, wait: bool = True) -> Frame:
        """One frame (of `capture_seq` where the source can give it). With `wait`, a camera that is
        backing off is tried again once its delay is over rather than refused at once."""
        text = self.text.replace("{capture_seq}", str(capture_seq if capture_seq is not None else 0))
        with self._lock:
            delay = self._retry_at - time.monotonic()
            if delay > 0:
                if not wait:
                    raise CameraUnavailable(f"{self.text}: down ({self.health.to_dict()['last_error']}); retrying")
                time.sleep(delay)
            try:
                if self._source is None or self._source_text != text:
                    self._close()
                    self._source = open_source(text, timeout_s=self.timeout_s, correct=self._correct)
                    self._source_text = text
                frame = self._source.read()
            except UserError as exc:
                self._close()
                self._retry_at = time.monotonic() + self._backoff.next_delay_s()
                self.health.down(str(exc))
                raise CameraUnavailable(str(exc)) from None
            self._backoff.reset()
            self._retry_at = 0.0
            self.health.up()
            return frame

    def close(self) -> None:
        with self._lock:
            self._close()

    def _close(self) -> None:
        if self._source is not None:
            try:
                self._source.close()
            finally:
                self._source = None
