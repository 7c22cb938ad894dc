"""A person's labels become training data: labels.json classes (`dataset photos`) and the operator's corrections
in the host's records (`dataset records`), each cell cut as the host cut it."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from classifier.cnn.data import DatasetError
from classifier.cnn.datasets import build_photo_dataset, build_records_dataset
from core.config import ClassifierConfig, TrayConfig, load_config
from host.analysis import Analyser, analysis_dict
from host.corrections import CorrectionError, Corrections
from host.images import ImageStore
from host.records import Records

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"


def _manifest(root: Path) -> list[dict]:
    with (root / "manifest.csv").open() as handle:
        return list(csv.DictReader(handle))


def test_photo_labels_are_a_persons_and_unnamed_cells_are_left_out(tmp_path):
    source = REAL / "plantcv-arabidopsis-tray"
    if not source.is_dir():
        pytest.skip("shared/data/real is not beside this checkout")
    photos = tmp_path / "photos"
    shutil.copytree(source, photos / "arabidopsis")
    labels_path = photos / "arabidopsis" / "labels.json"
    labels = json.loads(labels_path.read_text())
    first, second = labels["trays"]
    dropped = first["cells"].pop(2)  # a cell the person did not label
    second["cells"] = []  # a tray without classes: the leaf-area rule labels it
    labels_path.write_text(json.dumps(labels))
    out = tmp_path / "ds"
    summary = build_photo_dataset(photos, out, spec=None, val_fraction=0.0)
    rows = _manifest(out)
    person = [r for r in rows if r["label_source"] == "person"]
    assert len(person) == len(first["cells"]) == 4 and summary["unlabelled_cells_left_out"] == 1
    assert (int(dropped["row"]), int(dropped["col"])) not in {(int(r["row"]), int(r["col"])) for r in person}
    named = {(c["row"], c["col"]): c["class"] for c in first["cells"]}
    assert all(named[(int(r["row"]), int(r["col"]))] == r["class"] for r in person)
    assert all((out / r["path"]).is_file() for r in rows)
    assert len([r for r in rows if r["label_source"] == "leaf-area rule"]) == second["rows"] * second["cols"]
    second["cells"] = [{"row": 1, "col": 1, "class": "dead"}]
    labels_path.write_text(json.dumps(labels))
    with pytest.raises(DatasetError, match=r"tray 2: cell \(1,1\) has class 'dead'; classes are empty, weak, healthy"):
        build_photo_dataset(photos, tmp_path / "ds2", spec=None, val_fraction=0.0)


def _pictured_tray(tmp_path):
    """A rendered tray classified as the host does, its pictures stored and its view kept, as the line's intake (host/intake.py) keeps them."""
    from scene import SceneParams, random_truth, render_tray

    config = load_config()
    spec = TrayConfig().tray_spec("21")
    scene = render_tray(spec, random_truth(spec, np.random.default_rng(3)), SceneParams(tray_px=800), seed=3)
    classified = Analyser(config.classifier, roi="auto").classify(scene.image, spec, config.cull)
    records = Records(tmp_path / "r.db")
    tray_id = records.new_tray(spec_name=spec.name, rows=spec.rows, cols=spec.cols, capture_seq=1, captured_t_s=1.0,
                               method=classified.analysis.method, path_order="row-major")
    image_id, path = ImageStore(tmp_path / "img").save(classified.analysis.rectified, f"t{tray_id:06d}-r0-rectified")
    corrections = Corrections(records)
    corrections.keep_view(tray_id, analysis_dict(classified, image_id=image_id, tray_id=tray_id), path)
    return records, corrections, tray_id, classified


def test_records_export_holds_every_corrected_cell_cut_from_the_stored_picture(tmp_path, cli):
    records, corrections, tray_id, classified = _pictured_tray(tmp_path)
    cell = classified.analysis.cells[4]
    other = "empty" if cell.cls != "empty" else "healthy"
    corrections.add(tray_id, 4, "weak", user="operator@a")
    corrections.add(tray_id, 4, other, user="operator@b")  # the later correction of the same cell wins
    corrections.add(tray_id, 7, "healthy", user="operator@a")
    with pytest.raises(CorrectionError, match="class must be one of empty, weak, healthy, got 'Healthy'"):
        corrections.add(tray_id, 7, "Healthy", user="operator@a")
    with pytest.raises(CorrectionError, match="has no cell 99"):
        corrections.add(tray_id, 99, "weak", user="operator@a")
    records.close()
    out = tmp_path / "export"
    answer = cli("dataset", "records", "--db", str(tmp_path / "r.db"), str(out), "--no-progress")
    assert answer.returncode == 0, answer.stderr
    rows = {(int(r["row"]), int(r["col"])): r for r in _manifest(out)}
    assert set(rows) == {(cell.row, cell.col), (classified.analysis.cells[7].row, classified.analysis.cells[7].col)}
    mine = rows[(cell.row, cell.col)]
    assert mine["class"] == other and mine["label_source"] == "person" and "operator@b" in mine["source"]
    assert mine["split"] == "train" and mine["path"].startswith(f"train/{other}/")
    crop = cv2.imread(str(out / mine["path"]))
    assert crop.shape[:2] == cell.image.shape[:2] or max(crop.shape[:2]) == 128
    stored = cv2.resize(cell.image, (crop.shape[1], crop.shape[0]), interpolation=cv2.INTER_AREA)
    assert np.abs(crop.astype(int) - stored.astype(int)).mean() < 8  # the same cell (a JPEG of it)


def test_records_export_refuses_what_it_cannot_use_in_one_line(tmp_path):
    with pytest.raises(DatasetError, match="no such file"):
        build_records_dataset(tmp_path / "none.db", tmp_path / "out")
    records = Records(tmp_path / "r.db")
    Corrections(records)
    records.close()
    with pytest.raises(DatasetError, match="no corrected cells yet"):
        build_records_dataset(tmp_path / "r.db", tmp_path / "out", config=ClassifierConfig())
