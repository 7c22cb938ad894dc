"""A labelled box round the cell grid drawn half a pitch off, as people draw them (`shared/data/real`'s labels are
"approximate axis-aligned boxes around the cell grid"): the cells must land on the tray's own, or the tray is held.

Rendered, near-upright trays (turned about 2 deg, tilted about 1 deg), classified on the box's rim-less spec as
`cullreplant eval` reads a labels file (classifier.photo_spec.spec_for_box). The grid is checked against the
renderer's cell centres, so the test does not depend on how well the classes come out."""

from __future__ import annotations

import numpy as np
import pytest

from bench.bench_boxed_recipe import box_round
from bench.bench_labelled_boxes import cells_off_pitch
from classifier.errors import RoiError
from classifier.grid import CellGrid
from classifier.photo_spec import spec_for_box
from classifier.pipeline import _integer_boxes, analyse_tray
from core.tray import parse_tray_spec


def _render(preset: str, params: dict, seed: int, truth_seed: int):
    from scene import SceneParams, random_truth, render_tray

    spec = parse_tray_spec(preset)
    return spec, render_tray(spec, random_truth(spec, np.random.default_rng(truth_seed)), SceneParams(**params), seed=seed)


# a 128-cell tray whose box is 0.45 pitch tight at the left: the box's turned fit put its cells 1.2 pitch along
# (clear walls, contrast >= 3), and for one seedling layout the CNN got a cell of no pixels and refused the whole
# set of photographs (CellImageError)
TIGHT_128 = dict(material="grey_plastic", tray_px=953.0, margin_frac=0.058, rotation_deg=-2.21, tilt_x_deg=1.13,
                 tilt_y_deg=1.10, background="bench_steel")
TIGHT_128_BOX = (101, 73, 1002, 557)
# a white foam 200-cell tray whose box is a quarter pitch off on each side: the tray finder inside the box finds a
# grid one pitch along (the foam rim taken for a column of cells), which must not replace the box's own fit
FOAM_200 = dict(material="white_foam", tray_px=1258.0, margin_frac=0.069, rotation_deg=-2.14, tilt_x_deg=-1.28,
                tilt_y_deg=-1.46, background="belt_green")
FOAM_200_BOX = (126, 128, 1325, 780)


@pytest.mark.parametrize("truth_seed", [0, 1])
def test_a_box_half_a_pitch_tight_takes_the_tray_found_in_it_where_the_box_fit_lies_a_pitch_along(truth_seed):
    spec, scene = _render("128", TIGHT_128, seed=2, truth_seed=truth_seed)
    analysis = analyse_tray(scene.image, spec_for_box(8, 16, TIGHT_128_BOX), roi=TIGHT_128_BOX, method="cnn")
    assert cells_off_pitch(analysis, scene.cell_centres_px, spec) < 0.25
    assert analysis.roi_refined.startswith("the tray found inside the box given")
    assert not analysis.review.needed, analysis.review.reason


def test_the_tray_found_in_a_box_a_pitch_along_does_not_replace_the_boxs_fit():
    spec, scene = _render("200", FOAM_200, seed=15, truth_seed=1)
    analysis = analyse_tray(scene.image, spec_for_box(10, 20, FOAM_200_BOX), roi=FOAM_200_BOX, method="threshold")
    assert cells_off_pitch(analysis, scene.cell_centres_px, spec) < 0.25
    assert "found inside the box" not in analysis.roi_refined
    # the fit moved the cells just over half a pitch from the box's grid: right here, and held all the same
    assert analysis.review.needed and analysis.review.figures["grid_moved_pitch"] > 0.5


def _recipe_tray_boxed_moved(index: int, seed: int, move: float):
    """The training recipe's rendered tray `index` of `seed`, and the upright box round its outline moved by `move` of
    its width and height (a box drawn a little to the side, as people draw them)."""
    from classifier.cnn.datasets import SceneRecipe, draw_scene
    from scene import render_tray

    plan, truth, params, render_seed = draw_scene(SceneRecipe(), index, seed)
    scene = render_tray(plan["spec"], truth, params, seed=render_seed)
    return plan["spec"], scene, box_round(scene.tray_corners_px, move=move)


def test_a_box_moved_most_of_a_pitch_takes_the_tray_found_in_it_where_the_box_fit_lies_a_pitch_along():
    """A stained white foam 200-cell tray turned 2 deg, its box moved 4 % (0.8 pitch along the rows): the turn in the
    box fits clearly (3.1) with every cell one pitch along, and under half a pitch from the box's grid, so nothing was
    said and 59 % of the cells were classified wrong. The tray found in the box fits as well, on the tray's cells."""
    spec, scene, box = _recipe_tray_boxed_moved(14, 5400, 0.04)
    analysis = analyse_tray(scene.image, spec, roi=box, method="threshold")
    assert cells_off_pitch(analysis, scene.cell_centres_px, spec) < 0.25
    assert analysis.roi_refined.startswith("the tray found inside the box given (the walls fitted to the box put its cells")
    assert not analysis.review.needed, analysis.review.reason


def test_a_box_fit_a_pitch_from_the_tray_found_in_it_is_held_where_the_tray_found_fits_less_well():
    """A grey plastic 105-cell tray turned about 7 deg, its box moved 4 %: the box's turn fits at 5.9 a pitch along,
    the tray found in the box at 5.8 on the tray's cells. Neither is proof; the tray is held and says why."""
    spec, scene, box = _recipe_tray_boxed_moved(20, 5400, 0.04)
    analysis = analyse_tray(scene.image, spec, roi=box, method="threshold")
    assert analysis.review.needed
    assert "the tray found inside the box given lies" in analysis.review.reason and "check the region" in analysis.review.reason


def test_a_cell_moved_past_the_views_edge_keeps_pixels_for_the_classifier():
    boxes = np.array([[-30.0, 10.0, -4.0, 40.0], [96.0, 10.0, 130.0, 40.0], [10.0, 55.0, 40.0, 90.0]])
    whole = _integer_boxes(CellGrid(boxes, boxes, 5.0), (60, 100, 3))
    widths, heights = whole[:, 2] - whole[:, 0], whole[:, 3] - whole[:, 1]
    assert (widths >= 2).all() and (heights >= 2).all()
    assert (whole[:, [0, 2]] >= 0).all() and (whole[:, [0, 2]] <= 100).all()
    assert (whole[:, [1, 3]] >= 0).all() and (whole[:, [1, 3]] <= 60).all()
    assert whole[1].tolist() == [96, 10, 100, 40]  # a cell partly inside keeps what is inside


# a white foam 72-cell tray turned 2.4 deg, its box half a pitch tight along the top: the fit finds the top row's
# cells half outside the box, and cut at the box's edge the CNN saw half of each seedling (healthy ones called weak,
# sure of it, on a tray not held: rendered, bench labelled_boxes at 0.5 pitch)
TIGHT_TOP_72 = dict(material="white_foam", tray_px=1256.0, margin_frac=0.096, rotation_deg=2.45, tilt_x_deg=0.10,
                    tilt_y_deg=-1.48, background="belt_black")
TIGHT_TOP_72_BOX = (193, 190, 1403, 809)


@pytest.mark.parametrize("truth_seed", [0, 1])
def test_cells_the_fit_finds_past_a_tight_box_are_seen_whole(truth_seed):
    spec, scene = _render("72", TIGHT_TOP_72, seed=9, truth_seed=truth_seed)
    box_spec = spec_for_box(6, 12, TIGHT_TOP_72_BOX)
    analysis = analyse_tray(scene.image, box_spec, roi=TIGHT_TOP_72_BOX, method="cnn")
    assert cells_off_pitch(analysis, scene.cell_centres_px, spec) < 0.25
    region_px = (round(box_spec.outer_y_mm / analysis.mm_per_px), round(box_spec.outer_x_mm / analysis.mm_per_px))
    assert analysis.rectified.shape[0] > region_px[0]  # the view reaches past the box
    sizes = np.array([cell.image.shape[:2] for cell in analysis.cells])
    assert (sizes >= np.median(sizes, axis=0) - 2).all(), sizes.min(axis=0)  # no cell cut at the region's edge
    top_row = [c for c in analysis.cells if c.row == 1]
    assert all(c.outside_share == 0.0 for c in top_row)  # inside the picture: nothing to doubt


def _paint_grey_plastic_green(monkeypatch) -> None:
    """The renderer's grey plastic trays drawn in green plastic (BGR 60 / 130 / 50) for the rest of the test."""
    import dataclasses

    import scene.materials

    green = dataclasses.replace(scene.materials.MATERIAL_TABLE["grey_plastic"], top_bgr=(60.0, 130.0, 50.0))
    monkeypatch.setitem(scene.materials.MATERIAL_TABLE, "grey_plastic", green)


@pytest.mark.parametrize("preset, seed, refused_without", [("128", 2, True), ("200", 3, False)])
def test_a_green_plastic_trays_walls_read_as_plant_yet_hold_the_grid(monkeypatch, preset, seed, refused_without):
    """Green plug trays are sold too: their walls pass the leaf level, and plant pixels carry no wall evidence, so the
    box round a turned green tray was refused (128 cells: contrast 0.15) or fitted a whole pitch off its cells and not
    held (200 cells: 0.87 pitch). Where the walls are hardly found and much of the view reads as plant, every pixel
    counts as evidence (classifier.grid)."""
    import classifier.grid

    _paint_grey_plastic_green(monkeypatch)
    spec, scene_ = _render(preset, dict(material="grey_plastic", tray_px=1000.0, rotation_deg=2.0), seed=seed, truth_seed=seed)
    corners = np.asarray(scene_.tray_corners_px)
    box = (*corners.min(axis=0), *corners.max(axis=0))
    analysis = analyse_tray(scene_.image, spec_for_box(spec.rows, spec.cols, box), roi=box, method="threshold")
    assert analysis.grid_mode == "fitted" and cells_off_pitch(analysis, scene_.cell_centres_px, spec) < 0.25
    monkeypatch.setattr(classifier.grid, "_PLANT_SHARE_MIN", 1.1)  # plant pixels never count
    if refused_without:
        with pytest.raises(RoiError, match="no 8x16 tray grid"):
            analyse_tray(scene_.image, spec_for_box(spec.rows, spec.cols, box), roi=box, method="threshold")
        return
    without = analyse_tray(scene_.image, spec_for_box(spec.rows, spec.cols, box), roi=box, method="threshold")
    assert cells_off_pitch(without, scene_.cell_centres_px, spec) > 0.5 and not without.review.needed


def test_green_walls_do_not_set_the_trays_leaf_level(monkeypatch):
    """Otsu over the grid falls between the substrate and green walls, above pale seedlings' green: where most wall
    pixels pass the level, it is taken over the cell openings alone. A grey tray's walls never pass it."""
    import classifier.features

    def levels(material: str) -> tuple[float, float]:
        spec, scene_ = _render("128", dict(material=material, tray_px=1000.0, rotation_deg=2.0), seed=2, truth_seed=2)
        corners = np.asarray(scene_.tray_corners_px)
        with_openings = analyse_tray(scene_.image, spec, roi=corners, method="threshold").leaf_threshold
        with monkeypatch.context() as patched:
            patched.setattr(classifier.features, "_walls_read_as_leaf", lambda *args: False)
            over_the_grid = analyse_tray(scene_.image, spec, roi=corners, method="threshold").leaf_threshold
        return with_openings, over_the_grid

    grey_openings, grey_grid = levels("grey_plastic")
    assert grey_openings == grey_grid
    _paint_grey_plastic_green(monkeypatch)
    green_openings, green_grid = levels("grey_plastic")
    assert green_openings < green_grid - 5
