"""Looks as data: named values per axis, held out of training sets and shown by held-out test sets."""

import csv

import cv2
import numpy as np
import pytest

from classifier.cnn.datasets import SceneRecipe, build_scene_dataset
from core.config import TrayConfig
from scene import CellTruth, SceneError, SceneParams, random_truth, render_tray
from scene.looks import AXES, LOOKS, STANDARD, all_but, draw_looks, parse_looks
from scene.truth import TruthOptions

HELD = ("leaf_colour=pale_yellow_green", "substrate=coco", "tray_material=grey_plastic", "leaf_shape=elongated")


def test_looks_parse_and_refuse_unknown_names_in_one_line():
    assert parse_looks("substrate=coco, leaf_shape=round,substrate=coco") == ("substrate=coco", "leaf_shape=round")
    with pytest.raises(SceneError, match="AXIS=VALUE with AXIS one of leaf_colour"):
        parse_looks("soil=coco")
    with pytest.raises(SceneError, match="substrate is one of peat, dark_peat, coco"):
        parse_looks("substrate=sand")


def test_draw_never_picks_a_held_out_look_and_show_fixes_one():
    rng = np.random.default_rng(0)
    draws = [draw_looks(rng, HELD) for _ in range(300)]
    for axis in AXES:
        seen = {d[axis] for d in draws}
        assert seen == {v for v in LOOKS[axis] if f"{axis}={v}" not in HELD}  # every other value is drawn
    shown = [draw_looks(rng, HELD, show="substrate=coco") for _ in range(50)]
    assert {d["substrate"] for d in shown} == {"coco"} and not any(d["tray_material"] == "grey_plastic" for d in shown)
    standard = [draw_looks(rng, STANDARD) for _ in range(40)]
    assert {d["substrate"] for d in standard} == {"peat"} and {d["leaf_colour"] for d in standard} == {"species"}
    assert {d["tray_material"] for d in standard} == {"white_foam", "black_plastic"}
    assert all_but("substrate=coco") == ("substrate=peat", "substrate=dark_peat", "substrate=perlite_rich")
    with pytest.raises(SceneError, match="every substrate look is held out"):
        draw_looks(rng, [f"substrate={v}" for v in LOOKS["substrate"]])


def test_truth_options_are_typed_and_checked_with_the_key_named():
    assert TruthOptions().unqualified_fraction == 0.15
    with pytest.raises(SceneError, match="crossing_rate = 2 is out of range"):
        random_truth(TrayConfig().tray_spec("21"), np.random.default_rng(0), crossing_rate=2.0)
    with pytest.raises(SceneError, match="unknown key 'moss_rat'"):
        random_truth(TrayConfig().tray_spec("21"), np.random.default_rng(0), moss_rat=0.1)
    with pytest.raises(SceneError, match="leaf_colour = 'purple' is not allowed"):
        random_truth(TrayConfig().tray_spec("21"), np.random.default_rng(0), leaf_colour="purple")
    cells = random_truth(TrayConfig().tray_spec("21"), np.random.default_rng(0), leaf_colour="dark_green", leaf_shape="linear")
    assert {(c.leaf_colour, c.leaf_shape) for c in cells} == {("dark_green", "linear")}


def _leaf_hsv(truth: CellTruth, params: SceneParams) -> np.ndarray:
    spec = TrayConfig().tray_spec("21")
    scene = render_tray(spec, [truth] * spec.cell_count, params, seed=1)
    empty = render_tray(spec, [CellTruth.empty()] * spec.cell_count, params, seed=1)
    changed = np.abs(scene.image.astype(int) - empty.image.astype(int)).sum(2) > 60
    return cv2.cvtColor(scene.image, cv2.COLOR_BGR2HSV)[changed].astype(float)


def test_pale_yellow_green_leaves_are_lighter_yellower_and_less_saturated_than_dark_green():
    params = SceneParams.clean(tray_px=900.0)
    pale = _leaf_hsv(CellTruth(size_frac=0.2, leaf_colour="pale_yellow_green", plant_seed=4), params)
    dark = _leaf_hsv(CellTruth(size_frac=0.2, leaf_colour="dark_green", plant_seed=4), params)
    assert np.median(pale[:, 0]) < np.median(dark[:, 0]) - 10  # hue: yellower
    assert np.median(pale[:, 1]) < np.median(dark[:, 1]) - 40  # saturation
    assert np.median(pale[:, 2]) > np.median(dark[:, 2]) + 50  # value: lighter


def test_new_tray_and_substrate_looks_change_the_picture_where_they_should():
    spec = TrayConfig().tray_spec("21")
    truth = [CellTruth.empty()] * spec.cell_count
    base = SceneParams.clean(tray_px=700.0, material="white_foam")
    plain = render_tray(spec, truth, base, seed=2)
    stained = render_tray(spec, truth, base.replace(stain=0.4), seed=2)
    grey = render_tray(spec, truth, base.replace(material="grey_plastic", background="belt_black"), seed=2)
    coco = render_tray(spec, truth, base.replace(substrate="coco"), seed=2)
    centre = plain.cell_centres_px[10].round().astype(int)
    # on the tray's rim by its corner, outside any opening
    top = (0.8 * plain.tray_corners_px[0] + 0.2 * plain.cell_centres_px[0]).round().astype(int)

    def at(image, xy, r=2):
        return image[xy[1] - r : xy[1] + r, xy[0] - r : xy[0] + r].reshape(-1, 3).mean(0)

    assert np.abs(stained.image.astype(int) - plain.image.astype(int)).mean() > 1.0  # smears on the foam ...
    assert np.allclose(at(stained.image, centre), at(plain.image, centre), atol=2)  # ... never in the cells
    assert 90 < at(grey.image, top).mean() < 160 and at(plain.image, top).mean() > 180
    b, g, r = at(coco.image, centre)
    pb, pg, pr = at(plain.image, centre)
    assert r - b > pr - pb + 15  # coir is redder than peat
    for bad in (dict(stain=0.9), dict(glare=-0.1), dict(substrate="sand"), dict(sharpen=5.0)):
        with pytest.raises(SceneError):
            base.replace(**bad)


def test_photo_effects_are_drawn_and_change_the_picture():
    spec = TrayConfig().tray_spec("21")
    truth = random_truth(spec, np.random.default_rng(3))
    base = SceneParams.clean(tray_px=700.0)
    plain = render_tray(spec, truth, base, seed=3).image.astype(int)
    for effect in (dict(shadow=0.5), dict(glare=0.3), dict(sharpen=1.0)):
        assert np.abs(render_tray(spec, truth, base.replace(**effect), seed=3).image.astype(int) - plain).mean() > 1.0


@pytest.mark.slow
def test_held_out_looks_are_absent_from_training_and_each_present_in_the_test_set(tmp_path):
    """The robustness set's promise on a tiny scale: no training tray shows a held-out look, the test set shows each."""
    small = dict(presets=(21, 32), cell_px=(48.0, 56.0))
    train = build_scene_dataset(tmp_path / "train", trays=6, seed=1, val_fraction=0.0, test_fraction=0.0, max_px=32,
                                recipe=SceneRecipe(**small, hold_out=HELD))
    test = build_scene_dataset(tmp_path / "test", trays=8, seed=2, val_fraction=0.0, test_fraction=1.0, max_px=32,
                               recipe=SceneRecipe(**small, hold_out=HELD, show=HELD))
    assert train["recipe"]["hold_out"] == list(HELD) and test["recipe"]["show"] == list(HELD)

    def looks(root):
        with (root / "manifest.csv").open() as handle:
            return [set(row["looks"].split(";")) for row in csv.DictReader(handle)]

    trained = looks(tmp_path / "train")
    assert len(trained) == 3 * (21 + 32) and not any(cell & set(HELD) for cell in trained)
    tested = looks(tmp_path / "test")
    for look in HELD:  # each held-out look in two of the eight trays, with both presets
        assert sum(look in cell for cell in tested) == 21 + 32
    assert all(len(cell & set(HELD)) == 1 for cell in tested)  # one held-out look per tray: scored one by one
