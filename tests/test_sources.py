"""Image sources against real files, folders and HTTP servers (snapshot and MJPEG stream)."""

from __future__ import annotations

import http.server
import socket
import threading
import time

import cv2
import numpy as np
import pytest

from classifier.errors import EndOfSource, ImageError, SourceError, SourceTimeout
from classifier.sources import CameraSource, FileSource, FolderSource, SnapshotSource, open_source
from core.errors import UserError


def picture(value: int, size=(48, 64)) -> np.ndarray:
    image = np.zeros((*size, 3), dtype=np.uint8)
    image[:, :, 1] = value
    cv2.putText(image, str(value), (4, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2)
    return image


def jpeg(image: np.ndarray) -> bytes:
    return cv2.imencode(".jpg", image)[1].tobytes()


class _Handler(http.server.BaseHTTPRequestHandler):
    release: threading.Event
    stream_frames = 3

    def log_message(self, *args):  # quiet
        pass

    def do_GET(self):
        if self.path == "/snap.jpg":
            self._send(200, "image/jpeg", jpeg(picture(120)))
        elif self.path == "/text":
            self._send(200, "text/plain", b"hello, not an image")
        elif self.path == "/stall":
            self.release.wait(30)
        elif self.path == "/stream.mjpg":
            self.send_response(200)
            self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
            self.end_headers()
            try:
                for i in range(self.stream_frames):
                    body = jpeg(picture(40 * (i + 1), (120, 160)))
                    self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n" % len(body))
                    self.wfile.write(body + b"\r\n")
                    self.wfile.flush()
                    time.sleep(0.05)
                self.release.wait(30)  # the camera stops answering, the connection stays open
            except (BrokenPipeError, ConnectionResetError):
                pass
        else:
            self._send(404, "text/plain", b"no such thing")

    def _send(self, code: int, kind: str, body: bytes) -> None:
        self.send_response(code)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)


@pytest.fixture
def server():
    release = threading.Event()
    handler = type("Handler", (_Handler,), {"release": release})
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    httpd.daemon_threads = True
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    release.set()
    httpd.shutdown()
    httpd.server_close()


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_file_source_reads_the_file_each_time(tmp_path):
    path = tmp_path / "tray.png"
    cv2.imwrite(str(path), picture(10))
    source = open_source(str(path))
    assert isinstance(source, FileSource)
    first = source.read()
    cv2.imwrite(str(path), picture(200))  # a camera rewrote it
    second = source.read()
    assert first.image_bgr[0, 0, 1] == 10 and second.image_bgr[0, 0, 1] == 200
    assert second.t_s >= first.t_s and first.source == str(path) and first.name == "tray.png"
    assert open_source(path.as_uri()).read().image_bgr.shape == (48, 64, 3)


def test_folder_source_sorted_one_per_read_then_end(tmp_path):
    for name, value in (("b.png", 2), ("a.jpg", 1), ("c.png", 3)):
        cv2.imwrite(str(tmp_path / name), picture(value * 50))
    (tmp_path / "notes.txt").write_text("not an image")
    source = open_source(str(tmp_path))
    assert isinstance(source, FolderSource)
    assert [source.read().name for _ in range(3)] == ["a.jpg", "b.png", "c.png"]
    with pytest.raises(EndOfSource, match="all 3 read"):
        source.read()
    looping = open_source(str(tmp_path), loop=True)
    assert [looping.read().name for _ in range(4)] == ["a.jpg", "b.png", "c.png", "a.jpg"]


def test_folder_with_a_bad_image_names_that_image(tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), picture(1))
    (tmp_path / "b.jpg").write_bytes(b"")
    source = open_source(str(tmp_path))
    source.read()
    with pytest.raises(ImageError, match=r"b\.jpg: empty file"):
        source.read()


@pytest.mark.parametrize(
    "text, error, message",
    [
        ("", SourceError, "empty image source"),
        ("/no/such/tray.jpg", SourceError, "/no/such/tray.jpg: no such file or folder"),
        ("ftp://example/tray.jpg", SourceError, "unknown source scheme 'ftp'"),
    ],
)
def test_bad_source_text(text, error, message):
    with pytest.raises(error, match=message):
        open_source(text)


def test_empty_folder_and_bad_file_refused_at_open(tmp_path):
    with pytest.raises(SourceError, match="folder holds no images"):
        open_source(str(tmp_path))
    bad = tmp_path / "x.jpg"
    bad.write_bytes(b"\xff\xd8\xff\xe0garbage")
    with pytest.raises(ImageError, match="truncated JPEG"):
        open_source(str(bad))


def test_snapshot_url(server):
    source = open_source(f"{server}/snap.jpg")
    assert isinstance(source, SnapshotSource)
    frames = [source.read(), source.read()]
    assert frames[0].image_bgr.shape == (48, 64, 3) and frames[1].name == "2"
    assert abs(int(frames[0].image_bgr[20, 50, 1]) - 120) < 10


def test_snapshot_errors_name_the_url(server):
    with pytest.raises(SourceError, match=r"/missing: HTTP 404"):
        open_source(f"{server}/missing")
    with pytest.raises(ImageError, match=r"/text: not a readable image"):
        open_source(f"snapshot+{server}/text").read()
    port = free_port()
    with pytest.raises(SourceError, match=f"127.0.0.1:{port}/snap.jpg: cannot connect"):
        open_source(f"http://127.0.0.1:{port}/snap.jpg")


def test_snapshot_that_stops_answering_times_out(server):
    source = open_source(f"snapshot+{server}/stall", timeout_s=0.5)
    started = time.monotonic()
    with pytest.raises(SourceTimeout, match=r"/stall: timed out after 0.5 s"):
        source.read()
    assert time.monotonic() - started < 5


def test_mjpeg_stream_through_opencv_then_the_camera_stops(server):
    source = open_source(f"{server}/stream.mjpg", timeout_s=1.5)
    assert isinstance(source, CameraSource)
    first = source.read()
    assert first.image_bgr.shape == (120, 160, 3)
    for _ in range(2):
        source.read()
    started = time.monotonic()
    with pytest.raises(SourceError, match="stream.mjpg: "):
        source.read()  # the server keeps the connection open but sends nothing
    assert time.monotonic() - started < 1.5 + 3
    with pytest.raises(SourceError):
        source.read()  # and stays failed
    source.close()


def test_camera_index_that_is_not_there():
    with pytest.raises(SourceError, match="^57: cannot open camera"):
        open_source("57", timeout_s=2)


def test_source_errors_are_user_errors():
    for error in (SourceError, SourceTimeout, EndOfSource, ImageError):
        assert issubclass(error, UserError)
