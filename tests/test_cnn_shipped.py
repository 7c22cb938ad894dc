"""The shipped default classifier (classifier.model_path: the ensemble manifest classifier/models/shipped.json, looks.pt
with default.pt's second opinion; loaded once): the real photographs, fresh rendered trays, crossing leaves.

The real photographs (shared/data/real, PlantCV, Donald Danforth Plant Science Center; CC BY 4.0,
MIT and MPL-2.0, attribution in each folder) are the judge: the model never saw them. Rendered trays here use seeds far from the
training set's (seed 0) and held-out set's (seed 7001).
"""

import json
from pathlib import Path

import numpy as np
import pytest

from classifier.cnn.datasets import SceneRecipe, analyse_photo_tray, render_scene_cells, trays_from_labels
from classifier.cnn.inference import CellClassifier
from classifier.errors import RoiError
from core.config import ClassifierConfig
from scene.looks import STANDARD

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / ClassifierConfig().model_path
REAL = ROOT.parent / "shared" / "data" / "real"


@pytest.fixture(scope="module")
def shipped() -> CellClassifier:
    return CellClassifier.load(SHIPPED)


def test_shipped_model_is_small_and_complete(shipped):
    assert [m.name for m in shipped.members] == ["looks.pt", "default.pt"]
    for member in shipped.members:
        assert (SHIPPED.parent / member.name).stat().st_size <= 10 * 2**20
        model = member.classifier
        assert model.class_names == ("empty", "weak", "healthy")
        assert len(model.checkpoint.dataset_sha256) == 64
        assert model.input_size == model.checkpoint.model_config.resolution


@pytest.mark.slow
def test_every_clear_cell_of_the_real_photographs_is_right(shipped):
    """Every photograph with its labelled regions, through the whole pipeline (the evidence rule on, the 18 separate
    pots on the region's nominal grid); borderline cells (small plants a stricter standard could call weak) are left out.
    Every clear labelled cell must be classified: a tray the pipeline refuses fails the count."""
    if not REAL.is_dir():
        pytest.skip("shared/data/real is not beside this checkout")
    clear, wrong = 0, []
    for labels in sorted(REAL.glob("*/labels.json")):
        for tray in trays_from_labels(labels):
            try:
                analysis = analyse_photo_tray(tray, method="cnn", config=ClassifierConfig(), cnn=shipped)
            except RoiError:
                continue
            for cell in analysis.cells:
                truth = (tray.truth or {}).get((cell.row, cell.col))
                if truth is None or truth.get("borderline"):  # a cell its labels file does not name is not scored
                    continue
                clear += 1
                if cell.cls != truth["class"]:
                    wrong.append((labels.parent.name, tray.spec.rows, cell.row, cell.col, truth["class"], cell.probabilities))
    labelled = [c for labels in REAL.glob("*/labels.json") for t in json.loads(labels.read_text())["trays"] for c in t.get("cells", [])]
    assert clear == sum(1 for c in labelled if not c.get("borderline")) >= 35
    assert not wrong, wrong


@pytest.mark.slow
def test_classify_command_uses_the_shipped_cnn_by_default(cli):
    """No --method, no configuration: the product's default classifier is the shipped CNN."""
    if not REAL.is_dir():
        pytest.skip("shared/data/real is not beside this checkout")
    (tray,) = [t for t in trays_from_labels(REAL / "plantcv-arabidopsis-tray" / "labels.json") if t.spec.rows == 3]
    result = cli("classify", str(tray.image_path), "--tray", "3x5", "--tray-mm", f"{tray.spec.outer_x_mm}x{tray.spec.outer_y_mm}",
                 "--rim-mm", "0", "--roi", ",".join(f"{v:g}" for v in tray.roi), "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["tray"]["method"] == "cnn"
    classes = {(c["row"], c["col"]): c["class"] for c in data["cells"]}
    assert all(classes[key] == truth["class"] for key, truth in tray.truth.items() if not truth.get("borderline"))


@pytest.mark.slow
def test_fresh_rendered_trays_and_crossing_leaves(shipped):
    # the standard look (scene.looks.STANDARD), which both members were trained on; MODEL_CARD.md gives the wider looks'
    recipe = SceneRecipe(presets=(21, 50, 200), crossing_rate=(0.4, 0.4), cell_px=(60.0, 416.0), stage_days=(8.0, 35.0),
                         hold_out=STANDARD, photo_extras=False)
    truth, cnn, threshold, crossing = [], [], [], []
    for index in range(6):
        cells = list(render_scene_cells(index, 424242, recipe, ClassifierConfig()))
        predictions = shipped.predict([c.image for c, _ in cells])
        truth += [info["label"] for _, info in cells]
        cnn += [p[0] for p in predictions]
        threshold += [c.cls for c, _ in cells]
        crossing += [bool(info["crossing_in"]) for _, info in cells]
    truth, cnn, threshold, crossing = map(np.array, (truth, cnn, threshold, crossing))
    assert np.mean(cnn == truth) >= 0.97
    assert crossing.sum() >= 10
    assert np.mean((cnn == truth)[crossing]) > np.mean((threshold == truth)[crossing])


@pytest.mark.slow
def test_classify_command_takes_another_model(cli, tmp_path):
    if not REAL.is_dir():
        pytest.skip("shared/data/real is not beside this checkout")
    (tray,) = [t for t in trays_from_labels(REAL / "plantcv-arabidopsis-tray" / "labels.json") if t.spec.rows == 3]
    args = ("classify", str(tray.image_path), "--tray", "3x5", "--tray-mm", f"{tray.spec.outer_x_mm}x{tray.spec.outer_y_mm}",
            "--rim-mm", "0", "--roi", ",".join(f"{v:g}" for v in tray.roi), "--json")
    previous_model = str(ROOT / "classifier" / "models" / "default.pt")
    shipped, previous = (json.loads(cli(*args, *extra).stdout)["cells"] for extra in ((), ("--model", previous_model)))
    # default.pt alone answers every cell itself: its probabilities are not the shipped ensemble's
    assert [c["probabilities"] for c in shipped] != [c["probabilities"] for c in previous]
    missing = cli(*args, "--model", str(tmp_path / "none.pt"))
    assert missing.returncode == 2 and "--model" in missing.stderr and "none.pt" in missing.stderr
