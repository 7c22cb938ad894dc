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

from flask import Flask, Response, jsonify, request

from conveyor.camera import BenchCamera
from conveyor.scenario import FAULTS, fault_catalogue, load_scenario
from conveyor.world import BenchWorld
from core.errors import UserError
from core.http_thread import HttpBindError, ThreadedHttpServer

log = logging.getLogger(__name__)
BOUNDARY = "frame"


class SpeedControl(Protocol):
    """What the lab's speed endpoint drives (the PLC runtime's clock)."""

    def set_speed_factor(self, factor: float) -> None: ...


class FaultBoard(Protocol):
    """Every fault of the bench by name, the world's among them (plc_emulator.bench_faults.BenchFaults)."""

    def describe(self) -> dict: ...  # the GET /lab/faults body

    def set_many(self, changes: dict[str, Any]) -> None: ...  # all checked before any is set; UserError names the allowed

    def extra_checkers(self) -> dict[str, Any]: ...  # faults besides the world's, for scenario files

    def schedule(self, entries: Any) -> None: ...  # a scenario's extra_faults, from now on


LabServerError = HttpBindError  # the server cannot start; the message names the address


class LabServer:
    def __init__(self, world: BenchWorld, *, host: str = "127.0.0.1", port: int = 8081, speed: Any = None,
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

    # --- routes ---------------------------------------------------------------------------
    def _make_app(self) -> Flask:
        app = Flask("cullreplant-lab")
        world = self.world

        @app.errorhandler(UserError)
        def user_error(exc):
            return jsonify(error=str(exc)), 400

        @app.errorhandler(404)
        def not_found(exc):
            return jsonify(error=f"no such resource: {request.path}", see="/"), 404

        @app.get("/")
        def index():
            return jsonify(
                camera={"/snapshot.jpg": "latest triggered capture (?capture=N: that one)",
                        "/station.jpg": "the tray at the work station as it is now (?capture=N: that tray)",
                        "/stream.mjpg": "MJPEG stream of the captures",
                        "/captures": "capture numbers with their tray ids", "/captures/<n>.jpg": "one capture"},
                lab={"/lab/state": "GET", "/lab/trays": "GET", "/lab/trays/<id>": "GET truth",
                     "/lab/trays/<id>/remove": "POST: lift a tray off the belt", "/lab/score": "GET, or POST {predictions}",
                     "/lab/faults": "GET, POST {name: value}", "/lab/scenario": "POST TOML text, or JSON {path}",
                     "/lab/supply/replace": "POST", "/lab/speed": "GET, POST {speed_factor}"},
                faults=FAULTS if self.fault_board is None else
                {name: entry["doc"] for name, entry in self.fault_board.describe()["catalogue"].items()},
            )

        @app.get("/snapshot.jpg")
        def snapshot():
            number = request.args.get("capture", default=0, type=int)  # the host's {capture_seq}; 0 = latest
            return self._jpeg_response(number or None)

        @app.get("/station.jpg")
        def station():
            number = request.args.get("capture", default=0, type=int)
            try:
                data, view = self.camera.station_jpeg(number)
            except KeyError:
                what = f"the tray of capture {number}" if number else "a tray"
                return Response(f'{{"error": "{what} is not under the work-station camera"}}', status=404,
                                mimetype="application/json")
            headers = view.header()
            headers.update({"X-View": "work-station", "Cache-Control": "no-store"})
            return Response(data, mimetype="image/jpeg", headers=headers)

        @app.get("/captures/<int:number>.jpg")
        def capture_jpeg(number: int):
            return self._jpeg_response(number)

        @app.get("/captures")
        def captures():
            return jsonify([{"number": c.number, "tray_id": c.tray_id, "t_s": round(c.t_s, 3)} for c in list(world.captures)])

        @app.get("/stream.mjpg")
        def stream():
            return Response(self._mjpeg(), mimetype=f"multipart/x-mixed-replace; boundary={BOUNDARY}")

        @app.get("/lab/state")
        def state():
            return jsonify(world.state())

        @app.get("/lab/trays")
        def trays():
            return jsonify(world.tray_summaries())

        @app.get("/lab/trays/<int:tray_id>")
        def tray(tray_id: int):
            return jsonify(world.truth(tray_id))

        @app.post("/lab/trays/<int:tray_id>/remove")
        def remove(tray_id: int):
            world.remove_tray(tray_id)
            return jsonify(ok=True)

        @app.route("/lab/score", methods=["GET", "POST"])
        def score():
            predictions = None
            if request.method == "POST":
                body = _json()
                raw = body.get("predictions", {})
                if not isinstance(raw, dict):
                    raise UserError("predictions must be an object {tray_id: [class per cell]}")
                try:
                    predictions = {int(k): list(v) for k, v in raw.items()}
                except (TypeError, ValueError):
                    raise UserError("predictions must map tray ids to lists of classes") from None
            try:
                return jsonify(world.score_summary(predictions))
            except ValueError as exc:
                raise UserError(str(exc)) from None

        @app.route("/lab/faults", methods=["GET", "POST"])
        def faults():
            board = self.fault_board
            if request.method == "POST":
                if board is not None:
                    board.set_many(_json())
                else:
                    for name, value in _json().items():
                        world.set_fault(name, value)
            if board is not None:
                return jsonify(board.describe())
            body = world.faults()
            return jsonify({**body, "catalogue": fault_catalogue(body)})

        @app.post("/lab/scenario")
        def scenario():
            board = self.fault_board
            extra = board.extra_checkers() if board is not None else None
            if request.is_json:
                path = _json().get("path")
                if not isinstance(path, str):
                    raise UserError("give the scenario as TOML text, or JSON {\"path\": FILE}")
                loaded = load_scenario(path, bench=world.config.conveyor.bench, extra_faults=extra)
            else:
                loaded = load_scenario("posted scenario", text=request.get_data(as_text=True), bench=world.config.conveyor.bench,
                                       extra_faults=extra)
            world.load_scenario(loaded)
            if board is not None:
                board.schedule(loaded.extra_faults)
            if loaded.speed_factor is not None and self.speed is not None:
                self.speed.set_speed_factor(loaded.speed_factor)
            return jsonify(loaded=loaded.name, trays=len(loaded.trays), faults=len(loaded.faults) + len(loaded.extra_faults))

        @app.post("/lab/supply/replace")
        def supply():
            return jsonify(world.replace_supply())

        @app.route("/lab/speed", methods=["GET", "POST"])
        def speed():
            if self.speed is None:
                raise UserError("this server was started without a speed control (no PLC runtime attached)")
            if request.method == "POST":
                factor = _json().get("speed_factor")
                if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not 0 <= factor <= 1000:
                    raise UserError(f"speed_factor must be a number 0 .. 1000 (0 = as fast as possible), got {factor!r}")
                self.speed.set_speed_factor(float(factor))
            current = getattr(getattr(self.speed, "clock", None), "speed_factor", None)
            return jsonify(speed_factor=current)

        return app

    def _jpeg_response(self, number: int | None) -> Response:
        try:
            data, capture = self.camera.jpeg(number)
        except KeyError:
            return Response(f'{{"error": "no capture {number} kept"}}', status=404, mimetype="application/json")
        headers = capture.header() if capture else {"X-Capture-Seq": "0", "X-Tray-Id": "0"}
        headers["Cache-Control"] = "no-store"
        return Response(data, mimetype="image/jpeg", headers=headers)

    def _mjpeg(self):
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


def _json() -> dict:
    body = request.get_json(silent=True)
    if not isinstance(body, dict):
        raise UserError("expected a JSON object in the request body")
    return body
