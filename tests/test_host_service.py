"""HostService without a PLC: what the dashboard gets while the bus is down, parameters, pictures, records."""

from __future__ import annotations

import socket
import time

import cv2
import numpy as np
import pytest

from core.config import load_config
from core.errors import UserError
from core.tray import parse_tray_spec
from core.typedconfig import ConfigError
from host.images import ImageNotFound
from host.service import HostService


def _dead_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed again: nothing listens there


@pytest.fixture
def service(tmp_path):
    config = load_config(overrides={"host": {"reconnect_max_s": 0.2}})
    svc = HostService(config, plc_url=f"modbus-tcp://127.0.0.1:{_dead_port()}", camera_source=str(tmp_path / "none.jpg"),
                      verify_camera_source="", db_path=str(tmp_path / "r.db"), image_dir=str(tmp_path / "img")).start()
    yield svc
    svc.stop()


def _wait(predicate, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(0.02)


def test_a_dead_plc_is_shown_and_alarmed_not_hidden(service):
    _wait(lambda: service.alarms(active_only=True))
    snapshot = service.snapshot()
    assert snapshot["links"]["plc"]["ok"] is False and snapshot["links"]["plc"]["last_error"]
    assert snapshot["machine"] is None
    (alarm,) = service.alarms(active_only=True)
    assert alarm["name"] == "PLC_LINK_LOST" and alarm["source"] == "host" and alarm["clear"]
    answer = service.command("home", user="ana")
    assert answer.to_dict() == {"ok": False, "result": "NOT_SENT", "message": answer.message} and "not connected" in answer.message
    assert service.command("launch", user="ana").result == "UNKNOWN_COMMAND"
    assert [c["name"] for c in service.records.commands()] == ["launch", "home"]
    service.acknowledge_alarm(alarm["id"], user="ana")
    assert service.alarms(active_only=True)[0]["acknowledged_by"] == "ana"


def test_changes_blocks_until_a_new_version(service):
    version, _ = service.changes(0, timeout_s=5)
    assert version >= 1
    started = time.monotonic()
    same, _ = service.changes(version + 1000, timeout_s=0.3)
    assert same == service.snapshot()["version"] and time.monotonic() - started >= 0.25


def test_parameters_follow_the_configurations_rules_and_are_recorded(service, tmp_path):
    params = service.parameters()
    depth = load_config().pick.picking_depth_mm
    assert params["desired"]["pick.picking_depth_mm"] == depth
    assert params["applied"]["pick.picking_depth_mm"] is None  # unknown while the PLC is down
    assert params["schema"]["pick.picking_depth_mm"]["unit"] == "mm" and params["schema"]["cull.path_order"]["choices"]
    assert params["desired"]["camera.source"] == str(tmp_path / "none.jpg")  # what the service was started with
    with pytest.raises(ConfigError, match=r"pick.picking_depth_mm = 400 is out of range: allowed 5 .. 100 mm"):
        service.set_parameters({"pick.picking_depth_mm": 400}, user="ana")
    with pytest.raises(UserError, match="unknown parameter 'axes.x.stroke_mm'"):
        service.set_parameters({"axes.x.stroke_mm": 10}, user="ana")
    changed = service.set_parameters({"pick.picking_depth_mm": 42.5, "cull.verify_rounds": 1}, user="ana")
    assert changed == {"pick.picking_depth_mm": {"old": depth, "new": 42.5}, "cull.verify_rounds": {"old": 2, "new": 1}}
    assert service.parameters()["desired"]["cull.verify_rounds"] == 1
    assert service.parameters()["applied"]["cull.verify_rounds"] == 1  # the host's own: in force at the next tray
    assert [(c["name"], c["user"]) for c in service.records.parameter_changes()] == [
        ("pick.picking_depth_mm", "ana"), ("cull.verify_rounds", "ana")]


def test_desired_parameters_survive_a_restart(tmp_path):
    config = load_config()
    kw = dict(plc_url=f"modbus-tcp://127.0.0.1:{_dead_port()}", verify_camera_source="", db_path=str(tmp_path / "r.db"),
              image_dir=str(tmp_path / "img"))
    with HostService(config, **kw) as first:
        first.set_parameters({"cull.confidence_min": 0.8}, user="ana")
    with HostService(config, **kw) as again:
        assert again.parameters()["desired"]["cull.confidence_min"] == 0.8


def test_algorithm_test_classifies_an_uploaded_photo(service):
    from scene import SceneParams, random_truth, render_tray

    spec = parse_tray_spec("21")
    truth = random_truth(spec, np.random.default_rng(2))
    scene = render_tray(spec, truth, SceneParams(tray_px=1000.0), seed=2)
    ok, jpeg = cv2.imencode(".jpg", scene.image)
    analysis = service.classify_image(jpeg.tobytes(), tray_spec="21")
    assert len(analysis["cells"]) == 21 and analysis["tray"]["rows"] == 3
    bad = {i for i, t in enumerate(truth) if t.cls != "healthy"}
    assert set(analysis["cull"]) == bad
    first = analysis["cells"][0]
    assert {"class", "confidence", "probabilities", "leaf_area_mm2", "box_px", "action", "flagged"} <= set(first)
    assert service.image_jpeg(analysis["image_id"])[:2] == b"\xff\xd8"
    with pytest.raises(UserError, match="truncated JPEG"):
        service.classify_image(jpeg.tobytes()[:500], tray_spec="21")
    assert service.records.tray_rows() == []  # a test records nothing


@pytest.mark.parametrize("image_id", ["../r.db", "20261213/../../etc/passwd", "", "test-x", 7])
def test_image_ids_cannot_name_other_files(service, image_id):
    with pytest.raises(ImageNotFound):
        service.image_jpeg(image_id)


def test_pick_prediction_and_history(service):
    prediction = service.predict_pick(230, 130, 40, 61)
    assert prediction["success_pct"] == pytest.approx(97.6, abs=0.1) and prediction["clamped"] == []
    assert service.predict_pick(1000, 130, 40, 61)["clamped"] == ["x_speed_mm_s"]
    with pytest.raises(UserError, match="depth_mm must be a finite number"):
        service.predict_pick(230, 130, "deep", 61)
    assert service.history()["t_s"] == [] and service.statistics()["totals"]["trays"] == 0
    with pytest.raises(UserError, match="unknown history key 'speed'"):
        service.history(keys=("speed",))
