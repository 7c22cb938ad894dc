"""The bench camera's routes (a Flask blueprint): what the host reads, exactly as it would read an IP camera.

/snapshot.jpg is the latest triggered capture, /stream.mjpg the same as a multipart stream,
/captures/N.jpg one capture, /station.jpg the tray at the work station as it is now; the
X-Capture-Seq and X-Tray-Id headers tie a frame to the PLC's capture_seq.
"""

from __future__ import annotations

from flask import Blueprint, Response, jsonify, request

from conveyor.lab_context import lab

camera_routes = Blueprint("camera", __name__)
INDEX = {"/snapshot.jpg": "latest triggered capture (?capture=N: that one)",
         "/station.jpg": "the tray at the work station as it is now (?capture=N: that tray)",
         "/stream.mjpg": "MJPEG stream of the captures",
         "/captures": "capture numbers with their tray ids", "/captures/<n>.jpg": "one capture"}


@camera_routes.get("/snapshot.jpg")
def snapshot():
    number = request.args.get("capture", default=0, type=int)  # the host's {capture_seq}; 0 = latest
    return jpeg_response(number or None)


@camera_routes.get("/station.jpg")
def station():
    number = request.args.get("capture", default=0, type=int)
    try:
        data, view = lab().camera.station_jpeg(number)
    except KeyError:
        what = f"the tray of capture {number}" if number else "a tray"
        return Response(f'{{"error": "{what} is not under the work-station camera"}}', status=404,
                        mimetype="application/json")
    headers = view.header()
    headers.update({"X-View": "work-station", "Cache-Control": "no-store"})
    return Response(data, mimetype="image/jpeg", headers=headers)


@camera_routes.get("/captures/<int:number>.jpg")
def capture_jpeg(number: int):
    return jpeg_response(number)


@camera_routes.get("/captures")
def captures():
    return jsonify([{"number": c.number, "tray_id": c.tray_id, "t_s": round(c.t_s, 3)} for c in list(lab().world.captures)])


@camera_routes.get("/stream.mjpg")
def stream():
    return Response(lab().mjpeg(), mimetype=f"multipart/x-mixed-replace; boundary={lab().BOUNDARY}")


def jpeg_response(number: int | None) -> Response:
    try:
        data, capture = lab().camera.jpeg(number)
    except KeyError:
        return Response(f'{{"error": "no capture {number} kept"}}', status=404, mimetype="application/json")
    headers = capture.header() if capture else {"X-Capture-Seq": "0", "X-Tray-Id": "0"}
    headers["Cache-Control"] = "no-store"
    return Response(data, mimetype="image/jpeg", headers=headers)
