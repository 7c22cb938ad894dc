"""`cullreplant dataset`: rendered scenes labelled by truth, photographs by the leaf-area rule, split by tray."""

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from classifier.cnn.datasets import (
    SceneRecipe,
    assign_splits,
    build_photo_dataset,
    build_scene_dataset,
    render_scene_cells,
    trays_from_labels,
)
from core.config import ClassifierConfig, TrayConfig
from scene import random_truth

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
SMALL = SceneRecipe(presets=(21, 32), cell_px=(60.0, 70.0))


def _manifest(root: Path) -> list[dict]:
    with (root / "manifest.csv").open() as handle:
        return list(csv.DictReader(handle))


def test_splits_take_whole_trays_in_the_asked_shares():
    splits = assign_splits(50, 0.2, 0.1, seed=3)
    assert splits.count("test") == 5 and splits.count("val") == 10 and splits.count("train") == 35
    assert splits == assign_splits(50, 0.2, 0.1, seed=3) and splits != assign_splits(50, 0.2, 0.1, seed=4)
    assert assign_splits(4, 0.0, 1.0, seed=0) == ["test"] * 4


def test_recipe_covers_presets_materials_and_cell_sizes():
    recipe = SceneRecipe()
    plans = [recipe.tray(i, seed=0) for i in range(4 * len(recipe.presets))]
    assert {p["spec"].rows * p["spec"].cols for p in plans} == set(recipe.presets)
    assert {p["material"] for p in plans} == {"white_foam", "black_plastic", "grey_plastic"}
    cells_px = []
    for plan in plans:
        cells_px.append(plan["tray_px"] * max(plan["spec"].pitch_x_mm, plan["spec"].pitch_y_mm) / plan["spec"].outer_x_mm)
    assert 48 - 1e-6 <= min(cells_px) < 60 and max(cells_px) <= 420 + 1e-6


def test_recipe_draws_no_weak_seedling_smaller_than_the_camera_resolves():
    """Weak seedlings keep weak_min_px2 of own leaf in the photograph; in large cells the fraction's floor rules."""
    for cell_px in (60.0, 400.0):
        plan = SceneRecipe(presets=(200,), cell_px=(cell_px, cell_px), weak_size_frac=(0.0015, 0.02)).tray(0, seed=1)
        spec = plan["spec"]
        box_px2 = spec.pitch_x_mm * spec.pitch_y_mm * (cell_px / max(spec.pitch_x_mm, spec.pitch_y_mm)) ** 2
        floor_px2 = max(25.0, 0.0015 * box_px2)
        truth = random_truth(spec, plan["rng"], unqualified_fraction=1.0, weak_share=1.0, weak_size_frac=plan["weak_size_frac"])
        areas_px2 = np.array([c.size_frac for c in truth]) * box_px2
        assert len(truth) == 200 and areas_px2.min() >= floor_px2 * (1 - 1e-9)
        assert areas_px2.min() < 1.5 * floor_px2 and plan["weak_size_frac"][1] == 0.02  # only the low end moves


@pytest.mark.slow
def test_scene_dataset_is_labelled_by_truth_and_split_by_tray(tmp_path):
    out = tmp_path / "ds"
    summary = build_scene_dataset(out, trays=4, seed=5, val_fraction=0.25, test_fraction=0.25, recipe=SMALL, max_px=48)
    rows = _manifest(out)
    assert summary["images"] == len(rows) == 21 + 32 + 21 + 32
    by_tray = {}
    for row in rows:
        by_tray.setdefault(row["tray_id"], set()).add(row["split"])
        image = cv2.imread(str(out / row["path"]))
        assert image is not None and max(image.shape[:2]) <= 48
        assert Path(row["path"]).parts[:2] == (row["split"], row["class"])
    assert all(len(s) == 1 for s in by_tray.values()) and len(by_tray) == 4
    # the labels are the renderer's truth for the same tray, re-rendered from the same seed
    again = [info["label"] for _, info in render_scene_cells(0, 5, SMALL, ClassifierConfig())]
    first_tray = sorted((r for r in rows if r["tray_id"] == "scene5-00000"), key=lambda r: (int(r["row"]), int(r["col"])))
    assert [r["class"] for r in first_tray] == again
    assert json.loads((out / "dataset.json").read_text())["trays_per_split"] == {"train": 2, "val": 1, "test": 1}


@pytest.mark.slow
def test_photo_dataset_keeps_each_auto_label_with_its_leaf_area(tmp_path):
    from classifier.pipeline import analyse_tray
    from scene import SceneParams, random_truth, render_tray

    spec = TrayConfig().tray_spec("21")
    photos = tmp_path / "photos"
    photos.mkdir()
    expected = {}
    for seed in (1, 2):
        scene = render_tray(spec, random_truth(spec, np.random.default_rng(seed), unqualified_fraction=0.4),
                            SceneParams(tray_px=700), seed=seed)
        cv2.imwrite(str(photos / f"tray{seed}.png"), scene.image)
        analysis = analyse_tray(scene.image, spec, method="threshold")
        expected[f"tray{seed}-t1"] = {(c.row, c.col): (c.cls, int(c.features["leaf_area_px"])) for c in analysis.cells}
    out = tmp_path / "ds"
    build_photo_dataset(photos, out, spec=spec, roi="auto", val_fraction=0.5, max_px=64)
    rows = _manifest(out)
    assert len(rows) == 42 and {r["label_source"] for r in rows} == {"leaf-area rule"}
    for row in rows:
        assert expected[row["tray_id"]][(int(row["row"]), int(row["col"]))] == (row["class"], int(row["leaf_area_px"]))
    assert {r["split"] for r in rows} == {"train", "val"}


def test_labels_files_of_the_real_photographs_name_their_trays():
    if not REAL.is_dir():
        pytest.skip("shared/data/real is not beside this checkout")
    trays = [t for labels in sorted(REAL.glob("*/labels.json")) for t in trays_from_labels(labels)]
    # four Arabidopsis photographs of a 1x5 and a 3x5 strip each, and the 18-pot flat
    assert len(trays) == 9
    assert sorted((t.spec.rows, t.spec.cols) for t in trays) == [(1, 5)] * 4 + [(3, 5)] * 4 + [(3, 6)]
    assert all(t.image_path.is_file() and len(t.truth) == t.spec.rows * t.spec.cols for t in trays)


@pytest.mark.slow
def test_dataset_command_refuses_bad_input_in_one_line(cli, tmp_path):
    (tmp_path / "used").mkdir()
    (tmp_path / "used" / "x.txt").write_text("x")
    busy = cli("dataset", "scenes", str(tmp_path / "used"), "--trays", "1")
    assert busy.returncode == 2 and "not empty" in busy.stderr and "Traceback" not in busy.stderr
    preset = cli("dataset", "scenes", str(tmp_path / "new"), "--presets", "21,51")
    assert preset.returncode == 2 and "no preset with 51 holes" in preset.stderr
    (tmp_path / "photos").mkdir()
    cv2.imwrite(str(tmp_path / "photos" / "a.png"), np.zeros((50, 50, 3), np.uint8))
    no_tray = cli("dataset", "photos", str(tmp_path / "photos"), str(tmp_path / "out"))
    assert no_tray.returncode == 2 and "give --tray SPEC" in no_tray.stderr
