"""`cullreplant eval MODEL PHOTOS`: labelled photographs scored through the whole pipeline, as the machine would decide.

The photographs here are RENDERED trays written as files with a labels.json (the `shared/data/real` format), so the
test runs in any checkout; the labels are the scene's truth with one cell labelled against it on purpose, one left
unnamed and one marked borderline. The figures are compared with the pipeline run in this process on the same trays.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from classifier.cnn.datasets import analyse_photo_tray, trays_from_labels
from classifier.pipeline import cnn_classifier
from core.config import ClassifierConfig, TrayConfig
from host.models import figures_of

SHIPPED = Path(__file__).resolve().parents[1] / "classifier" / "models" / "shipped.json"


def _photograph(folder: Path, seed: int) -> tuple[Path, dict]:
    """A rendered 21-cell tray as a PNG with its labels: the truth, but (1,1) unnamed, (1,2) borderline and the first
    healthy cell after them labelled empty (a label the pipeline will disagree with)."""
    from scene import SceneParams, random_truth, render_tray

    spec = TrayConfig().tray_spec("21")
    scene = render_tray(spec, random_truth(spec, np.random.default_rng(seed)), SceneParams(tray_px=900), seed=seed)
    folder.mkdir(parents=True)
    cv2.imwrite(str(folder / "tray.png"), scene.image)
    corners = np.asarray(scene.tray_corners_px)
    box = [float(v) for v in (*corners.min(axis=0), *corners.max(axis=0))]
    cells = []
    flipped = None
    for index, truth in enumerate(scene.truth):
        row, col = divmod(index, spec.cols)
        cell = {"row": row + 1, "col": col + 1, "class": truth.cls}
        if (row, col) == (0, 0):
            continue
        if (row, col) == (0, 1):
            cell["borderline"] = True
        elif flipped is None and truth.cls == "healthy":
            flipped, cell["class"] = (row + 1, col + 1), "empty"
        cells.append(cell)
    labels = {"image": "tray.png", "trays": [{"rows": spec.rows, "cols": spec.cols, "roi": box, "cells": cells}]}
    (folder / "labels.json").write_text(json.dumps(labels))
    return folder / "labels.json", {"flipped": flipped, "cells": cells}


@pytest.mark.slow
def test_eval_scores_labelled_photographs_through_the_whole_pipeline(cli, tmp_path):
    photos = tmp_path / "photos"
    first, made = _photograph(photos / "a", seed=3)
    second, _ = _photograph(photos / "b", seed=4)
    broken = photos / "c"
    broken.mkdir()
    (broken / "tray.jpg").write_bytes(b"\xff\xd8 not a picture \xff\xd9")
    (broken / "labels.json").write_text(json.dumps({"image": "tray.jpg", "trays": [
        {"rows": 1, "cols": 2, "roi": [0, 0, 10, 10], "cells": [{"row": 1, "col": 1, "class": "empty"},
                                                                {"row": 1, "col": 2, "class": "weak", "borderline": True}]}]}))
    mistaken = photos / "d"  # a person's mistake in one labels file: named, and the other files still scored
    mistaken.mkdir()
    (mistaken / "labels.json").write_text(json.dumps({"image": "tray.png", "trays": [
        {"rows": 1, "cols": 2, "roi": [0, 0, 10, 10], "cells": [{"row": 1, "col": 1, "class": "dead"}]}]}))
    out = tmp_path / "shipped-eval"  # where the dashboard's model list looks for a checkpoint's evaluation
    result = cli("eval", str(SHIPPED), str(photos), "--json", "--out", str(out))
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout)
    assert figures == json.loads((out / "metrics.json").read_text()) and (out / "confusion.png").is_file()

    # the same trays through the pipeline here: the command's figures are what the machine would decide
    cnn = cnn_classifier(None, ClassifierConfig())
    expected_wrong, clear = set(), 0
    for path in (first, second):
        (tray,) = trays_from_labels(path)
        analysis = analyse_photo_tray(tray, method="cnn", config=ClassifierConfig(), cnn=cnn)
        for cell in analysis.cells:
            label = tray.truth.get((cell.row, cell.col))
            if label is None or label.get("borderline"):
                continue
            clear += 1
            if cell.cls != label["class"]:
                expected_wrong.add((path.parent.name, cell.row, cell.col, label["class"], cell.cls))
    assert clear == 2 * (21 - 2)  # each tray: one cell unnamed, one borderline
    assert figures["clear_cells"] == clear and figures["borderline_cells"] == 2
    assert sum(map(sum, figures["confusion_matrix"]["counts"])) == clear
    wrong = {(w["tray"].split("/")[0], w["row"], w["col"], w["true"], w["predicted"]) for w in figures["misclassified"]}
    assert wrong == expected_wrong
    assert figures["accuracy"] == round((clear - len(expected_wrong)) / clear, 4)
    # the healthy seedling labelled empty: the pipeline keeps it, and that is a cull decision against the label
    row, col = made["flipped"]
    (against,) = [w for w in figures["misclassified"] if w["tray"].startswith("a/") and (w["row"], w["col"]) == (row, col)]
    assert against["true"] == "empty" and against["predicted"] == "healthy" and against["cull_decision_wrong"]
    # the unreadable picture is named, its clear cell not scored, and the other trays still are
    assert figures["trays"] == 2 and len(figures["refused"]) == 1 and figures["refused_clear_cells"] == 1
    assert "c/tray.jpg" in figures["refused"][0] and "not a readable image" in figures["refused"][0]
    (unusable,) = figures["unusable_labels_files"]
    assert "d/labels.json" in unusable and "class 'dead'" in unusable
    alone = cli("eval", str(SHIPPED), str(mistaken / "labels.json"))  # given alone, it is the error
    assert alone.returncode == 2 and "class 'dead'" in alone.stderr and "Traceback" not in alone.stderr

    # what the dashboard's model card shows for it: on which pictures, and the cull decision beside the 3-class figure
    shown = figures_of(tmp_path / "shipped.pt")["eval"]
    assert shown["kind"].startswith("labelled photographs, whole pipeline") and shown["images"] == clear
    assert shown["accuracy"] == figures["accuracy"] and shown["cull_decision_accuracy"] == figures["cull_decision_accuracy"]

    text = cli("eval", str(SHIPPED), str(first))
    assert text.returncode == 0, text.stderr
    assert "clear cells 19: 3-class" in text.stdout and f"({row},{col}) empty -> healthy" in text.stdout


@pytest.mark.slow
def test_eval_of_photographs_without_classes_says_so(cli, tmp_path):
    labels, _ = _photograph(tmp_path / "a", seed=5)
    data = json.loads(labels.read_text())
    data["trays"][0]["cells"] = []
    labels.write_text(json.dumps(data))
    result = cli("eval", str(SHIPPED), str(tmp_path))
    assert result.returncode == 2 and "names its cells' classes; nothing to score" in result.stderr
    assert "Traceback" not in result.stderr


def _turned_photograph(folder: Path, roi) -> Path:
    """A rendered 32-cell tray turned 7 degrees on the image, labelled by its truth; `roi(corners)` the labels' region."""
    from scene import SceneParams, random_truth, render_tray

    spec = TrayConfig().tray_spec("32")
    scene = render_tray(spec, random_truth(spec, np.random.default_rng(8)), SceneParams(tray_px=1000, rotation_deg=7.0), seed=8)
    folder.mkdir(parents=True)
    cv2.imwrite(str(folder / "tray.jpg"), scene.image)
    tray = {"rows": spec.rows, "cols": spec.cols,
            "cells": [{"row": i // spec.cols + 1, "col": i % spec.cols + 1, "class": t.cls} for i, t in enumerate(scene.truth)]}
    region = roi(np.asarray(scene.tray_corners_px))
    if region is not None:
        tray["roi"] = region
    (folder / "labels.json").write_text(json.dumps({"image": "tray.jpg", "trays": [tray]}))
    return folder / "labels.json"


@pytest.mark.parametrize("region", ["corners", "found"])
def test_a_turned_tray_is_labelled_by_its_corners_or_found_by_the_pipeline(tmp_path, region):
    """labels.json may give a tray's four corners (a tray turned on the picture) or no region at all (auto)."""
    from classifier.photo_score import score_photographs

    labels = _turned_photograph(tmp_path / "t", (lambda c: [float(v) for v in c.ravel()]) if region == "corners" else (lambda c: None))
    (tray,) = trays_from_labels(labels)
    assert tray.roi == "auto" if region == "found" else len(tray.roi) == 8
    assert tray.spec.rows * tray.spec.cols == 32 and 1.2 < tray.spec.outer_x_mm / tray.spec.outer_y_mm < 2.2
    score = score_photographs([tray], lambda t: analyse_photo_tray(t, method="cnn", config=ClassifierConfig(),
                                                                     cnn=cnn_classifier(None, ClassifierConfig())), 0.6, ())
    assert score.clear == 32 and score.right >= 29, score.wrong  # a cell grid cut wrong would miss most of them


def test_a_labels_file_with_a_region_the_pipeline_cannot_use_is_refused_naming_the_tray(tmp_path):
    from classifier.cnn.data import DatasetError

    path = tmp_path / "labels.json"
    for roi, words in (([10, 10, 5, 50], "x1 > x0"), ([1, 2, 3], "expected auto, full, 4 numbers"), ([0, 0, 9, 9], None)):
        path.write_text(json.dumps({"image": "x.jpg", "trays": [{"rows": 2, "cols": 3, "roi": roi}, {"rows": 0, "cols": 3}]}))
        with pytest.raises(DatasetError, match=words or r"tray 2: rows and cols must be at least 1, got 0 x 3"):
            trays_from_labels(path)


def test_a_persons_way_of_writing_a_class_is_read_and_a_wrong_cell_is_refused_naming_it(tmp_path):
    """Labels from another tool: "Healthy ", "WEAK" are healthy and weak (eval once scored them all wrong); a class the
    classifier does not know, a cell outside the grid or named twice, a borderline that is not true/false are refused."""
    from classifier.cnn.data import DatasetError

    path = tmp_path / "labels.json"

    def labels(*cells):
        path.write_text(json.dumps({"image": "x.jpg", "trays": [{"rows": 2, "cols": 3, "roi": [0, 0, 90, 60],
                                                                 "cells": list(cells)}]}))
        return path

    (tray,) = trays_from_labels(labels({"row": 1, "col": 1, "class": "Healthy "}, {"row": 2, "col": 3, "class": "WEAK"}))
    assert {key: cell["class"] for key, cell in tray.truth.items()} == {(1, 1): "healthy", (2, 3): "weak"}
    for cells, words in (([{"row": 1, "col": 2, "class": "dead"}], r"tray 1: cell \(1,2\) has class 'dead'; classes are"),
                         ([{"row": 3, "col": 1, "class": "empty"}], r"cell \(3,1\) lies outside its 2x3 grid"),
                         ([{"row": 1, "col": 1, "class": "empty"}, {"row": 1, "col": 1, "class": "weak"}], "labelled twice"),
                         ([{"row": 1, "col": 1, "class": "weak", "borderline": "yes"}], "borderline must be true or false")):
        with pytest.raises(DatasetError, match=words):
            trays_from_labels(labels(*cells))
