"""The bench camera: the tray under the camera station at each PLC-triggered capture, as a JPEG.

A hardware-triggered industrial camera holds the frame it took at the trigger; this one holds
the world's capture (the tray, its pose on the belt and its truth at that moment) and renders
it with the scene renderer, from the camera's configured pose, lighting and noise. Rendering a
full-size tray takes about a second, so each capture is rendered once, in a worker thread, as
soon as the PLC triggers it; the HTTP server (conveyor.lab_server) serves the JPEGs. A frame
carries its capture number and tray id, never the truth.

A second view looks at the work station (station_jpeg): the tray standing there as it is now,
for the host's re-image after a job; it is rendered on request, from the same camera settings.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor

import cv2
import numpy as np

from conveyor.world import BenchWorld, Capture
from core.config import BenchCameraConfig
from scene import SceneParams, render_tray


class BenchCamera:
    def __init__(self, world: BenchWorld, cfg: BenchCameraConfig | None = None, *, eager: bool = True) -> None:
        self.world = world
        self.cfg = cfg or world.config.conveyor.camera
        self._frames: OrderedDict[int, Future] = OrderedDict()
        self._station: OrderedDict[tuple, bytes] = OrderedDict()
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="bench-camera")
        self.new_frame = threading.Condition()
        self.latest_number = 0
        self._closed = False
        self._blank: bytes | None = None
        if eager:
            world.capture_listeners.append(self._on_capture)

    def close(self) -> None:
        self._closed = True
        if self._on_capture in self.world.capture_listeners:
            self.world.capture_listeners.remove(self._on_capture)
        self._pool.shutdown(wait=False, cancel_futures=True)

    # --- rendering ------------------------------------------------------------------------
    def _on_capture(self, capture: Capture) -> None:
        if not self._closed:
            self._future(capture)

    def _future(self, capture: Capture) -> Future:
        with self._lock:
            future = self._frames.get(capture.number)
            if future is None:
                future = self._pool.submit(self._render, capture)
                self._frames[capture.number] = future
                while len(self._frames) > self.cfg.keep_captures:
                    self._frames.popitem(last=False)
                future.add_done_callback(lambda f, n=capture.number: self._announce(n))
            return future

    def _announce(self, number: int) -> None:
        with self.new_frame:
            self.latest_number = max(self.latest_number, number)
            self.new_frame.notify_all()

    def params(self, capture: Capture) -> SceneParams:
        cfg, spec = self.cfg, capture.spec
        px_per_mm = cfg.tray_px / spec.outer_x_mm
        size = (int(round((spec.outer_x_mm + 2 * cfg.margin_mm) * px_per_mm)),
                int(round((spec.outer_y_mm + 2 * cfg.margin_mm) * px_per_mm)))
        return SceneParams(
            material=capture.material,
            tray_px=cfg.tray_px,
            image_size=size,
            offset_px=(capture.offset_tray_mm[0] * px_per_mm, capture.offset_tray_mm[1] * px_per_mm),
            rotation_deg=cfg.rotation_deg + capture.skew_deg,
            tilt_x_deg=cfg.tilt_x_deg,
            tilt_y_deg=cfg.tilt_y_deg,
            background=cfg.background,
            light_gradient=cfg.light_gradient,
            vignetting=cfg.vignetting,
            exposure=cfg.exposure,
            substrate_moisture_pct=capture.moisture_pct or 55.0,
            blur_px=cfg.blur_px,
            noise_sigma=cfg.noise_sigma,
            jpeg_quality=cfg.jpeg_quality,
            frame=capture.number,
        )

    def _render(self, capture: Capture) -> bytes:
        if capture.tray_id == 0:
            return self.blank_jpeg()
        scene = render_tray(capture.spec, capture.truth, self.params(capture), seed=self.world.seed * 100003 + capture.tray_id)
        return scene.jpeg

    def blank_jpeg(self) -> bytes:
        """The empty belt (before the first capture, or a trigger with no tray under the camera)."""
        if self._blank is None:
            spec = self.world.spec
            px_per_mm = self.cfg.tray_px / spec.outer_x_mm
            w = int(round((spec.outer_x_mm + 2 * self.cfg.margin_mm) * px_per_mm))
            h = int(round((spec.outer_y_mm + 2 * self.cfg.margin_mm) * px_per_mm))
            rng = np.random.default_rng(0)
            belt = np.clip(rng.normal(92, self.cfg.noise_sigma + 1, (h, w, 3)), 0, 255).astype(np.uint8)
            ok, data = cv2.imencode(".jpg", belt, [cv2.IMWRITE_JPEG_QUALITY, self.cfg.jpeg_quality])
            self._blank = data.tobytes()
        return self._blank

    # --- serving --------------------------------------------------------------------------
    def jpeg(self, number: int | None = None, timeout_s: float = 60.0) -> tuple[bytes, Capture | None]:
        """The JPEG of capture `number` (default: the latest), rendered if need be; blank before any capture."""
        capture = self.world.capture(number)
        if capture is None:
            if number is not None:
                raise KeyError(number)
            return self.blank_jpeg(), None
        return self._future(capture).result(timeout=timeout_s), capture

    def station_jpeg(self, capture_no: int = 0) -> tuple[bytes, Capture]:
        """The work-station view of a tray as it stands now (the host's re-image after a job), rendered on request.

        KeyError when no such tray is under the work-station camera."""
        view = self.world.station_view(capture_no)
        if view is None:
            raise KeyError(capture_no)
        key = (view.tray_id, view.truth, view.offset_tray_mm, view.skew_deg)
        with self._lock:
            cached = self._station.get(key)
        if cached is None:
            cached = self._render(view)
            with self._lock:
                self._station[key] = cached
                while len(self._station) > 4:
                    self._station.popitem(last=False)
        return cached, view
