"""A tray whose review is needed is held (or let pass) and the operator's corrections decide its job.

Against the real PLC runtime over Modbus TCP (tests/test_host_line.py's bench). The classifier is the real
one on a rendered picture; what the evidence rule will flag once it is merged is stood in for by replacing the
real analysis's verdict (and one cell's doubt) with `dataclasses.replace`, the seam the classifier fills.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest
from test_host_line import Bench, _start_line

from classifier.review import TrayReview
from core.config import load_config
from core.contract.vocabulary import State
from host.analysis import Classified
from host.policy import decide
from host.records import Records
from host.service import HostService

REASON = "CNN and evidence disagree on 30 % of the cells"
ROOT = Path(__file__).resolve().parents[1]


def flag_every_tray(service: HostService, doubtful_cell: int) -> None:
    """Each analysis says review needed, and one cell carries a doubt (decisions taken again by the real policy)."""
    real = service.analyser.classify

    def classify(image, spec, policy, **kw):
        analysis = real(image, spec, policy, **kw).analysis
        cells = [dataclasses.replace(c, doubt="a seedling-sized green blob") if c.index == doubtful_cell else c
                 for c in analysis.cells]
        analysis = dataclasses.replace(analysis, cells=cells, review=TrayReview(True, REASON, {"disagreement": 0.3}))
        return Classified(analysis, decide(analysis.cells, policy))

    service.analyser.classify = classify


def _service(b: Bench, tmp_path, **host) -> HostService:
    from core.config import MachineConfig
    from core.typedconfig import build

    config = build(MachineConfig, {"host": host}, base=b.config) if host else b.config
    return HostService(config, plc_url=b.url, camera_source=str(b.image), verify_camera_source="",
                       db_path=str(tmp_path / "r.db"), image_dir=str(tmp_path / "img"))


@pytest.mark.slow
def test_a_tray_for_review_is_held_then_culled_as_corrected(tmp_path):
    b = Bench(tmp_path, seed=5)
    service = _service(b, tmp_path)
    try:
        service.start()
        healthy = next(i for i in range(b.spec.rows * b.spec.cols) if i not in b.bad)
        flag_every_tray(service, doubtful_cell=healthy)
        _start_line(service, b)
        b.wait(lambda: (service.line.tray_in_hand() or {}).get("phase") == "held", what="tray held")
        tray = service.line.tray_in_hand()
        tray_id = tray["tray_id"]
        assert service.records.jobs(tray_id) == [] and b.status().state == State.AUTO_WAIT_JOB  # no job staged
        (alarm,) = [a for a in service.alarms(active_only=True) if a["name"] == "REVIEW_NEEDED"]
        view = service.review.tray_view(tray_id)
        assert view["image_id"] in alarm["text"] and REASON in alarm["text"]
        assert view["review"]["needed"] and view["review"]["reason"] == REASON
        # the snapshot is republished at 10 Hz or when poked
        b.wait(lambda: [w["tray_id"] for w in service.snapshot()["review"]["waiting"]][:1] == [tray_id],
               what="the snapshot shows the held tray")
        # the doubtful cell counts as unsure: culled by the default unsure_action, and flagged
        doubtful = view["cells"][healthy]
        assert doubtful["doubt"] and doubtful["unsure"] and doubtful["action"] == "cull"
        # a host restarted meanwhile finds the tray waiting (no job, its verdict in the records) and holds it again
        service.stop()
        service = _service(b, tmp_path).start()
        b.wait(lambda: (service.line.tray_in_hand() or {}).get("phase") == "held", what="tray held after the restart")
        assert service.line.tray_in_hand()["tray_id"] == tray_id and service.records.jobs(tray_id) == []
        # the operator: the doubtful cell is healthy after all, and a bad cell is empty
        kept_bad = b.bad[0]
        answer = service.review.correct_cell(tray_id, healthy, "healthy", user="operator@test")
        assert answer["used"].startswith("held tray")
        service.review.correct_cell(tray_id, kept_bad, "empty", user="operator@test")
        with pytest.raises(Exception, match="class must be one of empty, weak, healthy"):
            service.review.correct_cell(tray_id, 0, "dead", user="operator@test")
        assert service.records.jobs(tray_id) == []  # a correction alone starts nothing
        service.review.decide_review(tray_id, "cull", user="operator@test")
        b.wait(lambda: service.line.trays_done >= 1, what="tray done")
        with pytest.raises(Exception, match="not waiting for a review"):
            service.review.decide_review(tray_id, "pass", user="operator@test")
        assert not [a for a in service.alarms(active_only=True) if a["name"] == "REVIEW_NEEDED"]
    finally:
        service.stop()
        b.stop()
    records = Records(tmp_path / "r.db")
    (job,) = records.jobs(tray_id)
    assert healthy not in job.cells and kept_bad in job.cells
    assert records.tray(tray_id).status == "done"
    rows = records.query("SELECT * FROM corrections WHERE tray_id = ? ORDER BY id", (tray_id,))
    assert [(r["idx"], r["new_cls"], r["user"], r["used"]) for r in rows] == [
        (healthy, "healthy", "operator@test", "the tray's first job"), (kept_bad, "empty", "operator@test", "the tray's first job")]
    assert rows[0]["old_cls"] == view["cells"][healthy]["class"] and rows[0]["image_path"].endswith(".jpg")
    (review,) = records.query("SELECT * FROM reviews WHERE tray_id = ?", (tray_id,))
    assert review["decision"] == "cull" and review["decided_by"] == "operator@test"
    (model,) = records.query("SELECT model FROM tray_models WHERE tray_id = ?", (tray_id,))
    assert model["model"] == "CNN shipped.json"  # which model classified the tray
    records.close()


@pytest.mark.slow
def test_with_review_action_pass_the_tray_passes_uncut_and_says_why(tmp_path):
    b = Bench(tmp_path, seed=5, cull={"verify_rounds": 0, "review_action": "pass"})
    models = tmp_path / "models"
    models.mkdir()
    shutil.copy(ROOT / "classifier" / "models" / "default.pt", models / "tuned.pt")
    service = _service(b, tmp_path, models_dir=str(models))
    try:
        service.start()
        service.review.switch_model("tuned.pt", user="operator@test")  # from the next capture on: this tray's
        flag_every_tray(service, doubtful_cell=0)
        _start_line(service, b)
        b.wait(lambda: service.line.trays_done >= 1, what="tray passed")
        alarms = [a for a in service.alarms() if a["name"] == "REVIEW_NEEDED"]
        assert not [a for a in service.alarms(active_only=True) if a["name"] == "REVIEW_NEEDED"]  # it passed: cleared
    finally:
        service.stop()
        b.stop()
    records = Records(tmp_path / "r.db")
    (tray,) = records.tray_rows()
    assert tray["status"] == "passed" and REASON in tray["close_reason"] and "cull.review_action = pass" in tray["close_reason"]
    (job,) = records.jobs(tray["tray_id"])
    assert job.cells == () and tray["culled"] == 0  # released with an empty job: nothing culled
    assert len(alarms) == 1 and f"tray {tray['tray_id']}" in alarms[0]["text"]
    (model,) = records.query("SELECT model FROM tray_models WHERE tray_id = ?", (tray["tray_id"],))
    (switch,) = records.query("SELECT * FROM model_switches")
    assert model["model"] == "tuned.pt" and switch["applied_t_s"] is not None and switch["user"] == "operator@test"
    records.close()


def test_a_doubtful_cell_is_unsure_whatever_its_confidence():
    policy = load_config().cull
    cell = type("Cell", (), {"index": 3, "cls": "empty", "confidence": 0.99, "doubt": ""})
    (sure,) = decide([cell], policy)
    cell.doubt = "a seedling-sized green blob"
    (doubted,) = decide([cell], policy)
    assert not sure.unsure and doubted.unsure and doubted.action == policy.unsure_action
    assert "seedling-sized" in doubted.reason
    keep = dataclasses.replace(policy, unsure_action="keep")
    assert decide([cell], keep)[0].action == "keep"
