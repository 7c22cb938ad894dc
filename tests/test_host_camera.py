"""The host's camera link: triggered captures asked again after a failure, live cameras not; health as it happened."""

from __future__ import annotations

import threading

import cv2
import numpy as np
import pytest

from host.camera import CameraLink, CameraUnavailable
from host.intake import grab


def _write_later(path, delay_s):
    def write():
        cv2.imwrite(str(path), np.full((64, 96, 3), 120, np.uint8))

    timer = threading.Timer(delay_s, write)
    timer.start()
    return timer


def test_a_triggered_capture_is_asked_again_until_it_is_there(tmp_path):
    camera = CameraLink(str(tmp_path / "capture-{capture_seq}.jpg"), reconnect_max_s=0.5)
    timer = _write_later(tmp_path / "capture-7.jpg", 0.15)
    frame = grab(camera, 7, threading.Event())
    timer.join()
    assert frame.image_bgr.shape == (64, 96, 3)
    health = camera.health.to_dict()
    assert health["ok"] and health["failures"] == 0  # back up: the count restarts


def test_a_live_camera_is_not_asked_again_and_the_failure_is_kept(tmp_path):
    camera = CameraLink(str(tmp_path / "live.jpg"), reconnect_max_s=0.5)
    timer = _write_later(tmp_path / "live.jpg", 0.15)
    with pytest.raises(CameraUnavailable, match="no such file"):
        grab(camera, 7, threading.Event())
    timer.join()
    health = camera.health.to_dict()
    assert not health["ok"] and health["failures"] == 1 and "no such file" in health["last_error"]
    camera.retarget(str(tmp_path / "live.jpg"))  # same source: health kept
    assert camera.grab().image_bgr.shape == (64, 96, 3)
    assert camera.health.ok


def test_a_new_source_is_tried_at_once_not_after_the_old_ones_backoff(tmp_path):
    camera = CameraLink(str(tmp_path / "gone.jpg"), reconnect_max_s=30.0)
    for _ in range(4):  # each failure lengthens the wait before the next try
        with pytest.raises(CameraUnavailable):
            camera.grab(wait=False)
    with pytest.raises(CameraUnavailable, match="retrying"):
        camera.grab(wait=False)  # backing off
    cv2.imwrite(str(tmp_path / "new.jpg"), np.full((64, 96, 3), 120, np.uint8))
    camera.retarget(str(tmp_path / "new.jpg"))  # the operator gave another camera.source
    assert camera.grab(wait=False).image_bgr.shape == (64, 96, 3)
