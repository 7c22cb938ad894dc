"""The dashboard's review, correction and model routes through Flask's test client, against a real host on the
emulated PLC: who may do what, CSRF, one-line 400s naming the field, and what a correction and a switch record."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest
from bus_helpers import eventually
from test_web import login, post
from web_rig import OPERATOR_PASSWORD, VIEWER_PASSWORD, LiveHost, dashboard_app, line_config

from classifier.review import TrayReview
from host.analysis import Classified, analysis_dict

ROOT = Path(__file__).resolve().parents[1]
REASON = "class shares unusual for a tray: 80 % empty"


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    folder = tmp_path_factory.mktemp("web-review")
    models = folder / "models"
    models.mkdir()
    shutil.copy(ROOT / "classifier" / "models" / "default.pt", models / "tuned.pt")
    shutil.copy(ROOT / "classifier" / "models" / "heldout-eval" / "metrics.json", models / "tuned.eval.json")
    host = LiveHost(folder, config=line_config(host={"models_dir": str(models)}))
    yield host
    host.stop()


@pytest.fixture(scope="module")
def operator(live):
    return login(dashboard_app(live), OPERATOR_PASSWORD)


@pytest.fixture(scope="module")
def viewer(operator):
    return login(operator.application, VIEWER_PASSWORD)


@pytest.fixture(scope="module")
def tray(live, tmp_path_factory):
    """A tray pictured and kept as the line keeps it, its review needed (the verdict the classifier will give)."""
    from scene import SceneParams, random_truth, render_tray

    service = live.service
    config = live.config
    spec = config.tray.tray_spec("21")
    scene = render_tray(spec, random_truth(spec, np.random.default_rng(2)), SceneParams(tray_px=800), seed=2)
    classified = service.analyser.classify(scene.image, spec, config.cull)
    analysis = dataclasses.replace(classified.analysis, review=TrayReview(True, REASON, {"empty_share": 0.8}))
    classified = Classified(analysis, classified.decisions)
    tray_id = service.records.new_tray(spec_name=spec.name, rows=spec.rows, cols=spec.cols, capture_seq=None,
                                       captured_t_s=1.0, method=analysis.method, path_order="row-major")
    image_id, path = service.images.save(analysis.rectified, f"t{tray_id:06d}-r0-rectified")
    service.line.review.record(tray_id, classified, analysis_dict(classified, image_id=image_id, tray_id=tray_id), path)
    return tray_id, classified


def test_a_viewer_sees_the_review_and_cannot_correct_decide_or_switch(viewer, tray, live):
    tray_id, _ = tray
    view = viewer.get(f"/api/trays/{tray_id}/view")
    assert view.status_code == 200
    analysis = view.get_json()["analysis"]
    assert analysis["review"]["needed"] and analysis["review"]["reason"] == REASON and analysis["review"]["empty_share"] == 0.8
    assert analysis["review_record"]["decision"] is None and analysis["tray_status"] == "open"
    assert viewer.get("/api/models").status_code == 200
    for path, body in (("/api/corrections", {"tray_id": tray_id, "index": 0, "class": "weak"}),
                       ("/api/reviews/decide", {"tray_id": tray_id, "decision": "pass"}),
                       ("/api/models/switch", {"model": "tuned.pt"})):
        answer = post(viewer, path, body)
        assert answer.status_code == 403 and "operator" in answer.get_json()["error"], path
    assert live.service.review.tray_view(tray_id)["corrections"] == []
    assert live.service.review.models()["pending"] is None


def test_posts_without_the_csrf_token_or_from_another_site_are_refused(operator, tray, live):
    tray_id, _ = tray
    body = {"tray_id": tray_id, "index": 0, "class": "weak"}
    assert post(operator, "/api/corrections", body, csrf=False).status_code == 403
    foreign = post(operator, "/api/corrections", body, headers={"Origin": "http://evil.example"})
    assert foreign.status_code == 403 and "another site" in foreign.get_json()["error"]
    assert post(operator, "/api/reviews/decide", {"tray_id": tray_id, "decision": "pass"}, csrf=False).status_code == 403
    assert live.service.review.tray_view(tray_id)["corrections"] == []


@pytest.mark.parametrize(("path", "body", "error"), [
    ("/api/corrections", {"tray_id": 1, "index": 0, "class": "dead"}, "class must be one of empty, weak, healthy, got 'dead'"),
    ("/api/corrections", {"tray_id": 1, "index": 0}, "class must be one of empty, weak, healthy, got None"),
    ("/api/corrections", {"tray_id": "1", "index": 0, "class": "weak"}, "tray_id must be a whole number, got '1'"),
    ("/api/corrections", {"tray_id": 1, "index": 1.5, "class": "weak"}, "index must be a whole number, got 1.5"),
    ("/api/corrections", {"tray_id": 1, "index": 500, "class": "weak"}, "tray 1 has no cell 500 (cells 0..20)"),
    ("/api/corrections", {"tray_id": 999, "index": 0, "class": "weak"}, "no picture of tray 999 is kept"),
    ("/api/reviews/decide", {"tray_id": 1, "decision": "burn"}, "decision must be cull or pass, got 'burn'"),
    ("/api/models/switch", {"model": "../default.pt"}, "model must be the file name of a checkpoint"),
    ("/api/models/switch", {"model": "missing.pt"}, "model missing.pt: no such checkpoint in"),
    ("/api/models/switch", {"model": "previous"}, "there is no previous model to switch back to"),
    ("/api/models/switch", {}, "model must be a checkpoint file name"),
])
def test_bad_fields_are_a_one_line_400_naming_the_field(operator, tray, path, body, error):
    answer = post(operator, path, body)
    assert answer.status_code == 400, answer.get_json()
    message = answer.get_json()["error"]
    assert message.startswith(error) and "\n" not in message


def test_the_operator_corrects_a_cell_and_decides_the_held_tray(operator, tray, live):
    tray_id, classified = tray
    cell = classified.analysis.cells[5]
    new = "empty" if cell.cls != "empty" else "healthy"
    answer = post(operator, "/api/corrections", {"tray_id": tray_id, "index": 5, "class": new})
    assert answer.status_code == 200, answer.get_json()
    assert "reaches the work station" in answer.get_json()["used"]
    view = operator.get(f"/api/trays/{tray_id}/view").get_json()["analysis"]
    shown = view["cells"][5]
    assert shown["class"] == new and shown["classified_as"] == cell.cls and shown["corrected"]["by"].startswith("operator@")
    (row,) = view["corrections"]
    assert (row["index"], row["old_cls"], row["new_cls"]) == (5, cell.cls, new)
    # the snapshot is republished at 10 Hz or when poked: wait for the one after the correction
    assert eventually(lambda: tray_id in [w["tray_id"] for w in live.service.snapshot()["review"]["waiting"]])
    decided = post(operator, "/api/reviews/decide", {"tray_id": tray_id, "decision": "cull"})
    assert decided.status_code == 200 and decided.get_json()["review"]["decision"] == "cull"
    again = post(operator, "/api/reviews/decide", {"tray_id": tray_id, "decision": "pass"})
    assert again.status_code == 400 and "already decided: cull by operator@" in again.get_json()["error"]
    assert not [a for a in live.service.alarms(active_only=True) if a["name"] == "REVIEW_NEEDED"]


def test_models_are_listed_with_their_figures_and_a_switch_waits_for_the_next_tray(operator, live):
    listing = operator.get("/api/models").get_json()
    (tuned,) = listing["available"]
    assert tuned["name"] == "tuned.pt" and tuned["figures"]["eval"]["accuracy"] == pytest.approx(0.98475)
    assert listing["current"].startswith("CNN shipped.json") and listing["previous"] is None
    answer = post(operator, "/api/models/switch", {"model": "tuned.pt"})
    assert answer.status_code == 200 and answer.get_json()["models"]["pending"] == "tuned.pt"
    assert live.service.analyser.note.startswith("CNN shipped.json")  # not before the next capture
    (switch,) = live.service.review.models()["switches"]
    assert switch["new"] == "tuned.pt" and switch["user"].startswith("operator@") and switch["applied_t_s"] is None
    shelf = live.service.line.models
    shelf.apply_pending()  # what the line does before it classifies the next capture
    assert live.service.analyser.note.startswith("CNN tuned.pt") and shelf.state()["previous"].startswith("CNN shipped.json")
    back = post(operator, "/api/models/switch", {"model": "previous"})
    assert back.status_code == 200
    shelf.apply_pending()
    assert live.service.analyser.note.startswith("CNN shipped.json") and shelf.state()["previous"] == "tuned.pt"
    assert [s["new"] for s in live.service.review.models()["switches"]] == [listing["current"], "tuned.pt"]
