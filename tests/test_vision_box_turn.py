"""A tray turned inside the upright box given as its region (classifier/box_turn.py), on RENDERED trays."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from bench.bench_boxed_recipe import box_round
from classifier.box_turn import fit_in_box, inscribed, outline_turn_deg
from classifier.errors import RoiError
from classifier.pipeline import analyse_tray, cnn_classifier
from classifier.roi import SourceImage, parse_roi
from core.config import ClassifierConfig, TrayConfig


@pytest.mark.parametrize("turned_deg", [-9.0, -2.5, 0.0, 4.0])
def test_the_inscribed_rectangle_is_turned_as_asked_and_touches_every_side_of_the_box(turned_deg):
    box = np.array([[100.0, 50.0], [1500.0, 50.0], [1500.0, 800.0], [100.0, 800.0]])
    corners = inscribed(box, turned_deg)
    assert np.allclose(corners.min(axis=0), [100, 50]) and np.allclose(corners.max(axis=0), [1500, 800])
    top, left = corners[1] - corners[0], corners[3] - corners[0]
    assert math.degrees(math.atan2(top[1], top[0])) == pytest.approx(turned_deg)
    assert float(np.dot(top, left)) == pytest.approx(0.0, abs=1e-6)  # a rectangle
    assert inscribed(np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 10.0], [0.0, 10.0]]), 12.0) is None  # too flat for that turn


@pytest.fixture(scope="module")
def turned_200():
    from scene import SceneParams, random_truth, render_tray

    spec = TrayConfig().tray_spec("200")
    scene = render_tray(spec, random_truth(spec, np.random.default_rng(8)), SceneParams(tray_px=1400, rotation_deg=4.0), seed=8)
    corners = np.asarray(scene.tray_corners_px)
    box = ",".join(f"{v:.1f}" for v in (*corners.min(axis=0), *corners.max(axis=0)))
    return scene, spec, box


@pytest.mark.slow
def test_a_200_cell_tray_turned_4_degrees_in_its_upright_box_is_cut_on_its_own_walls(turned_200):
    scene, spec, box = turned_200
    config = ClassifierConfig()
    analysis = analyse_tray(scene.image, spec, roi=box, method="cnn", cnn=cnn_classifier(None, config), config=config)
    assert analysis.roi_turned_deg == pytest.approx(4.0, abs=0.75) and analysis.grid_mode == "fitted"
    assert analysis.to_dict()["tray"]["roi_turned_deg"] == round(analysis.roi_turned_deg, 2)
    right = sum(cls == truth.cls for cls, truth in zip(analysis.classes(), scene.truth, strict=True))
    assert right >= 190, right  # cut on the box's own grid the cells are a third of a pitch out at the tray's ends
    assert not analysis.review.needed
    # without the turn search and the lock the same box is refused (what the pipeline did before)
    with pytest.raises(RoiError, match="no 10x20 tray grid in the region"):
        analyse_tray(scene.image, spec, roi=box, method="threshold",
                     config=dataclasses.replace(config, box_turn_max_deg=0.0, region_lock=False))


@pytest.mark.parametrize("turned_deg", [-6.5, 0.0, 3.25])
def test_an_outlines_turn_is_read_in_the_sense_the_box_search_turns_rectangles(turned_deg):
    box = np.array([[0.0, 0.0], [900.0, 0.0], [900.0, 500.0], [0.0, 500.0]])
    assert outline_turn_deg(inscribed(box, turned_deg)) == pytest.approx(turned_deg)
    # a tray seen at a slant: its top and bottom sides converge by 2 deg either way, the mean stays the turn
    slanted = inscribed(box, turned_deg) + np.array([[8.0, 0.0], [-8.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    assert outline_turn_deg(slanted) == pytest.approx(turned_deg, abs=0.1)


def _box_fits(scene, spec, box, turn_hint, monkeypatch):
    """The box search's result and how many grid fits it took."""
    import classifier.box_turn as box_turn

    calls = []
    real_fit = box_turn.fit_grid
    monkeypatch.setattr(box_turn, "fit_grid", lambda *a, **k: calls.append(1) or real_fit(*a, **k))
    config = ClassifierConfig()
    found = fit_in_box(SourceImage(scene.image), spec, parse_roi(box).corners, max_deg=config.box_turn_max_deg,
                       refine_pitch=config.grid_refine_pitch, min_contrast=config.min_grid_contrast, turn_hint=turn_hint)
    return found, len(calls)


def test_the_turn_of_the_tray_found_in_a_box_starts_the_search_and_a_wrong_one_costs_only_time(turned_200, monkeypatch):
    scene, spec, box = turned_200
    outline_deg = outline_turn_deg(np.asarray(scene.tray_corners_px))
    searched, searched_fits = _box_fits(scene, spec, box, None, monkeypatch)
    hinted, hinted_fits = _box_fits(scene, spec, box, lambda: outline_deg, monkeypatch)
    assert searched.turned_deg == pytest.approx(4.0, abs=0.75) and searched_fits >= 20  # every coarse turn, both ways
    assert hinted.turned_deg == pytest.approx(4.0, abs=0.75) and hinted.grid.contrast >= 3.0
    assert hinted_fits <= 9  # the box, three coarse turns (one more uphill at most), four fine ones
    # a hint far off (the tray finder fooled by something else in the box) fits nothing clearly there: the whole search
    wrong, wrong_fits = _box_fits(scene, spec, box, lambda: -8.0, monkeypatch)
    assert wrong.turned_deg == pytest.approx(searched.turned_deg, abs=0.25) and wrong_fits > searched_fits
    nowhere, _ = _box_fits(scene, spec, box, lambda: None, monkeypatch)
    assert nowhere.turned_deg == searched.turned_deg


def test_a_tray_square_in_its_box_or_given_by_corners_is_not_turned(turned_200):
    from scene import SceneParams, random_truth, render_tray

    scene, spec, _ = turned_200
    analysis = analyse_tray(scene.image, spec, roi=np.asarray(scene.tray_corners_px), method="threshold")
    assert analysis.roi_turned_deg == 0.0 and analysis.grid_contrast >= 3.0
    square = render_tray(spec, random_truth(spec, np.random.default_rng(9)), SceneParams(tray_px=1400), seed=9)
    corners = np.asarray(square.tray_corners_px)
    upright = analyse_tray(square.image, spec, roi=",".join(f"{v:.1f}" for v in (*corners.min(axis=0), *corners.max(axis=0))),
                           method="threshold")
    assert upright.roi_turned_deg == 0.0 and upright.grid_contrast >= 3.0


def _loose_box(scene, grow: float, move: float) -> str:
    return ",".join(f"{v:.1f}" for v in box_round(scene.tray_corners_px, grow, move))


@pytest.mark.slow
def test_a_region_drawn_off_the_tray_is_fitted_to_its_walls_or_the_tray_is_held_for_review():
    """Rendered: a 72-cell tray's box moved 4 % is mended by the grid lock from the region; a 200-cell tray's box 8 %
    too large or moved 4 % is most of a pitch out at its ends, where a grid one pitch over fits the inner walls nearly
    as well, and is found by the tray finder inside the box; with neither, the cells are not trusted: the tray is held
    for review and says why."""
    from scene import SceneParams, random_truth, render_tray

    config = ClassifierConfig()
    cnn = cnn_classifier(None, config)
    spec = TrayConfig().tray_spec("72")
    scene = render_tray(spec, random_truth(spec, np.random.default_rng(8)), SceneParams(tray_px=1200), seed=8)
    mended = analyse_tray(scene.image, spec, roi=_loose_box(scene, 0.0, 0.04), method="cnn", cnn=cnn, config=config)
    assert mended.roi_refined.startswith("the region given fitted to the tray's walls") and not mended.review.needed
    assert sum(c == t.cls for c, t in zip(mended.classes(), scene.truth, strict=True)) >= 70
    unlocked = analyse_tray(scene.image, spec, roi=_loose_box(scene, 0.0, 0.04), method="cnn", cnn=cnn,
                            config=dataclasses.replace(config, region_lock=False))
    assert unlocked.roi_refined == "" and unlocked.review.needed and "check the region" in unlocked.review.reason

    spec = TrayConfig().tray_spec("200")
    scene = render_tray(spec, random_truth(spec, np.random.default_rng(8)), SceneParams(tray_px=1400), seed=8)
    for grow, move in ((0.08, 0.0), (0.0, 0.04)):
        found = analyse_tray(scene.image, spec, roi=_loose_box(scene, grow, move), method="cnn", cnn=cnn, config=config)
        assert found.roi_refined.startswith("the tray found inside the box given") and not found.review.needed
        assert sum(c == t.cls for c, t in zip(found.classes(), scene.truth, strict=True)) >= 190
        held = analyse_tray(scene.image, spec, roi=_loose_box(scene, grow, move), method="cnn", cnn=cnn,
                            config=dataclasses.replace(config, region_lock=False))
        assert held.review.needed and "check the region" in held.review.reason, (grow, move, held.review.reason)
        assert held.review.figures["grid_pushed_share"] > 0.25
    exact = analyse_tray(scene.image, spec, roi=_loose_box(scene, 0.0, 0.0), method="cnn", cnn=cnn, config=config)
    assert not exact.review.needed and exact.review.figures["grid_pushed_share"] < 0.1


def test_a_strip_of_one_row_is_not_turned_in_its_box():
    """REAL (plantcv-workshop-multiplant, MIT, Donald Danforth Plant Science Center): its 1x5 strip with the box drawn
    3 % tight fitted a rectangle turned 8.75 deg better than the upright one by chance, and its fifth cell went wrong."""
    from pathlib import Path

    import cv2

    from classifier.cnn.datasets import trays_from_labels

    labels = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "plantcv-workshop-multiplant" / "labels.json"
    if not labels.is_file():
        pytest.skip("shared/data/real is not beside this checkout")
    (strip,) = [t for t in trays_from_labels(labels) if t.spec.rows == 1]
    x0, y0, x1, y1 = strip.roi
    dx, dy = 0.015 * (x1 - x0), 0.015 * (y1 - y0)
    config = ClassifierConfig()
    analysis = analyse_tray(cv2.imread(str(strip.image_path)), strip.spec, roi=(x0 + dx, y0 + dy, x1 - dx, y1 - dy), method="cnn",
                            cnn=cnn_classifier(None, config), config=config)
    assert analysis.roi_turned_deg == 0.0
    wrong = [(c.row, c.col) for c in analysis.cells
             if not strip.truth[(c.row, c.col)].get("borderline") and c.cls != strip.truth[(c.row, c.col)]["class"]]
    assert not wrong


@pytest.mark.slow
def test_a_turned_tray_boxed_round_its_rim_is_locked_from_its_best_turn():
    """Rendered: a 200-cell tray turned 3 deg, labelled as photographs are (a grid with no rim, classifier.photo_spec.
    spec_for_box) but boxed round its outer outline: neither the box nor any turn of it fits (the rim puts every
    cell out), and the region was refused; locked from the best turn, it is cut on its walls."""
    from classifier.photo_spec import spec_for_box
    from scene import SceneParams, random_truth, render_tray

    tray = TrayConfig().tray_spec("200")
    scene = render_tray(tray, random_truth(tray, np.random.default_rng(8)), SceneParams(tray_px=1400, rotation_deg=3.0), seed=8)
    corners = np.asarray(scene.tray_corners_px)
    box = (*corners.min(axis=0), *corners.max(axis=0))
    config = ClassifierConfig()
    analysis = analyse_tray(scene.image, spec_for_box(10, 20, box), roi=",".join(f"{v:.1f}" for v in box), method="cnn",
                            cnn=cnn_classifier(None, config), config=config)
    assert analysis.roi_turned_deg == pytest.approx(3.0, abs=0.75) and "inside the box given" in analysis.roi_refined
    assert sum(c == t.cls for c, t in zip(analysis.classes(), scene.truth, strict=True)) >= 190


@pytest.mark.slow
@pytest.mark.parametrize("tilt", [{"tilt_x_deg": 8.0}, {"tilt_y_deg": 8.0}])
def test_a_tray_seen_at_a_slant_in_its_box_is_found_inside_it(tilt):
    """Rendered: a 200-cell tray seen at a slant is a trapezoid; no turn or lock of its bounding box fits it (155 of 200
    right with the box alone, held for review); the tray finder inside the box cuts it as its corners would."""
    from scene import SceneParams, random_truth, render_tray

    spec = TrayConfig().tray_spec("200")
    scene = render_tray(spec, random_truth(spec, np.random.default_rng(8)), SceneParams(tray_px=1400, **tilt), seed=8)
    config = ClassifierConfig()
    analysis = analyse_tray(scene.image, spec, roi=_loose_box(scene, 0.0, 0.0), method="cnn", cnn=cnn_classifier(None, config),
                            config=config)
    assert analysis.roi_refined.startswith("the tray found inside the box given") and not analysis.review.needed
    assert sum(c == t.cls for c, t in zip(analysis.classes(), scene.truth, strict=True)) >= 190


@pytest.fixture(scope="module")
def stained_turned_200():
    """A soil-stained white foam 200-cell tray turned -5.4 deg and tilted, tray 22 of the training recipe's seed 5400
    (rendered): its walls fit only fairly even on its true outline."""
    from classifier.cnn.datasets import SceneRecipe, draw_scene
    from scene import render_tray

    plan, truth, params, render_seed = draw_scene(SceneRecipe(), 22, 5400)
    scene = render_tray(plan["spec"], truth, params, seed=render_seed)
    return scene, plan["spec"], _loose_box(scene, 0.0, 0.0)


def test_a_stained_tray_turned_in_its_box_is_cut_on_its_own_walls_though_they_fit_only_fairly(stained_turned_200):
    """A turn whose walls fit fairly (2-3) and far better than the upright box's is the tray's region: before, every
    turn needed a clear fit (3), which such a tray never gives, and the box was refused (wall contrast 0.1)."""
    scene, spec, box = stained_turned_200
    given = analyse_tray(scene.image, spec, roi=box, method="threshold")
    outline = analyse_tray(scene.image, spec, roi=np.asarray(scene.tray_corners_px), method="threshold")
    assert outline.grid_contrast < 3.0  # the walls fit only fairly wherever the region is
    assert given.grid_mode == "fitted" and given.roi_turned_deg == pytest.approx(-5.4, abs=0.75)
    assert given.grid_contrast > 2.0
    same = sum(a == b for a, b in zip(given.classes(), outline.classes(), strict=True))
    assert same >= 195, same  # cut as on the tray's true outline
