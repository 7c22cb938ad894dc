"""The bench's HTTP server: the camera (snapshot JPEG, MJPEG stream) and the lab interface (JSON).

The camera half is what the host reads, exactly as it would read an IP camera: /snapshot.jpg
is the latest triggered capture, /stream.mjpg the same as a multipart stream, /captures/N.jpg
one capture; the X-Capture-Seq and X-Tray-Id headers tie a frame to the PLC's capture_seq.
The /lab half is for people and tests on the bench, never for the host's control logic: the
world's truth per tray, scores, fault injection, scenario loading, the supply tray, the
emulator's speed factor. Given a fault board (the emulator hands in
plc_emulator.bench_faults.BenchFaults), /lab/faults and scenario files reach the PLC's faults too.

    server = LabServer(world, host="127.0.0.1", port=8081, speed=runtime).start()
    ...
    server.stop()
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any, Protocol

from flask import Flask, jsonify, request

from conveyor.camera import BenchCamera
from conveyor.lab_camera import INDEX as CAMERA_INDEX
from conveyor.lab_camera import camera_routes
from conveyor.lab_context import EXTENSION
from conveyor.lab_routes import INDEX as LAB_INDEX
from conveyor.lab_routes import lab_routes
from conveyor.scenario import FAULTS
from conveyor.world import BenchWorld
from core.errors import UserError
from core.http_thread import HttpBindError, ThreadedHttpServer

log = logging.getLogger(__name__)
BOUNDARY = "frame"


class SpeedControl(Protocol):
    """What the lab's speed endpoint drives (the PLC runtime's clock)."""

    @property
    def speed_factor(self) -> float: ...

    def set_speed_factor(self, factor: float) -> None: ...


class FaultBoard(Protocol):
    """Every fault of the bench by name, the world's among them (plc_emulator.bench_faults.BenchFaults)."""

    def describe(self) -> dict: ...  # the GET /lab/faults body

    def set_many(self, changes: dict[str, Any]) -> None: ...  # all checked before any is set; UserError names the allowed

    def extra_checkers(self) -> dict[str, Any]: ...  # faults besides the world's, for scenario files

    def schedule(self, entries: Any) -> None: ...  # a scenario's extra_faults, from now on


LabServerError = HttpBindError  # the server cannot start; the message names the address


class LabServer:
    BOUNDARY = BOUNDARY

    def __init__(self, world: BenchWorld, *, host: str = "127.0.0.1", port: int = 8081, speed: SpeedControl | None = None,
                 camera: BenchCamera | None = None, faults: FaultBoard | None = None) -> None:
        self.world, self.host, self.requested_port = world, host, port
        self.speed = speed
        self.fault_board = faults
        self.camera = camera or BenchCamera(world)
        self._own_camera = camera is None
        self._stopping = threading.Event()
        self.app = self._make_app()
        self._server = ThreadedHttpServer(self.app, host, port, name="lab-http", what="lab HTTP",
                                          hint='set plc.lab_http or --lab-http to another, or "" for none')

    @property
    def port(self) -> int:
        return self._server.port

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def start(self) -> LabServer:
        self._server.start()
        return self

    def stop(self) -> None:
        self._stopping.set()
        with self.camera.new_frame:
            self.camera.new_frame.notify_all()
        self._server.stop()
        if self._own_camera:
            self.camera.close()

    def __enter__(self) -> LabServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # --- the app ---------------------------------------------------------------------------
    def _make_app(self) -> Flask:
        """The camera's and the lab's blueprints (conveyor/lab_camera.py, conveyor/lab_routes.py) around this server."""
        app = Flask("cullreplant-lab")
        app.extensions[EXTENSION] = self
        app.register_blueprint(camera_routes)
        app.register_blueprint(lab_routes)
        app.register_error_handler(UserError, lambda exc: (jsonify(error=str(exc)), 400))
        app.register_error_handler(404, lambda exc: (jsonify(error=f"no such resource: {request.path}", see="/"), 404))
        app.add_url_rule("/", "index", self._index)
        return app

    def _index(self):
        faults = FAULTS if self.fault_board is None else {
            name: entry["doc"] for name, entry in self.fault_board.describe()["catalogue"].items()}
        return jsonify(camera=CAMERA_INDEX, lab=LAB_INDEX, faults=faults)

    def mjpeg(self):
        """The MJPEG stream's parts: the latest capture, again at the stream rate or at once for a new one."""
        period = 1.0 / self.camera.cfg.stream_fps
        while not self._stopping.is_set():
            data, capture = self.camera.jpeg(None)
            number = capture.number if capture else 0
            yield (f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(data)}\r\n"
                   f"X-Capture-Seq: {number}\r\nX-Tray-Id: {capture.tray_id if capture else 0}\r\n\r\n").encode() + data + b"\r\n"
            deadline = time.monotonic() + period
            with self.camera.new_frame:  # wake early for a new capture
                while not self._stopping.is_set() and self.camera.latest_number <= number and time.monotonic() < deadline:
                    self.camera.new_frame.wait(max(0.0, deadline - time.monotonic()))


