"""`--roi auto` on a photograph framed on the tray: no background round it to find it by, so the whole frame is taken,
only where its walls fit clearly and near the frame's even grid (classifier.pipeline._framed_tray)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from vision_rig import PHOTOS, ROSETTE_STANDARD, labelled_class, needs_photos, photo_trays, real_spec

from classifier.errors import RoiError
from classifier.images import read_image
from classifier.pipeline import analyse_tray
from core.tray import parse_tray_spec


def _framed(preset: str, material: str, inset: float):
    """A rendered tray's photograph cut to its outline, `inset` of its size further in on every side."""
    from scene import SceneParams, random_truth, render_tray

    spec = parse_tray_spec(preset)
    scene = render_tray(spec, random_truth(spec, np.random.default_rng(5)),
                        SceneParams(material=material, background="belt_grey", tray_px=1400.0), seed=1)
    (x0, y0), (x1, y1) = np.floor(scene.tray_corners_px.min(0)).astype(int), np.ceil(scene.tray_corners_px.max(0)).astype(int)
    dx, dy = int((x1 - x0) * inset), int((y1 - y0) * inset)
    return spec, scene, scene.image[y0 + dy : y1 - dy, x0 + dx : x1 - dx]


def test_a_tray_that_fills_the_picture_is_taken_whole_when_auto_finds_none_inside():
    spec, scene, photo = _framed("72", "white_foam", 0.03)
    analysis = analyse_tray(photo, spec, roi="auto", method="threshold")
    assert analysis.roi_mode == "full" and analysis.grid_mode == "fitted"
    assert analysis.roi_refined.startswith("auto found no tray inside the picture (no 6x12 tray found")
    assert [c.cls for c in analysis.cells] == [t.cls for t in scene.truth]  # every cell right (rendered)
    assert not analysis.review.needed and analysis.review.figures["grid_moved_pitch"] < 0.5
    given = analyse_tray(photo, spec, roi="full", method="threshold")
    assert [c.cls for c in given.cells] == [c.cls for c in analysis.cells] and not given.roi_refined


def test_a_frame_cut_inside_the_tray_is_still_refused_where_its_walls_lie_a_cell_off():
    """Cut 3 % in on every side, a 200-cell tray's frame fits walls up to 1.7 pitch off (30 % of the cells wrong
    with --roi full, given by hand): auto does not take it on its own."""
    spec, _, photo = _framed("200", "white_foam", 0.03)
    with pytest.raises(RoiError, match="no 10x20 tray found"):
        analyse_tray(photo, spec, roi="auto", method="threshold")


def test_a_region_whose_walls_lie_a_cell_off_holds_the_tray_for_review_however_clear_the_fit():
    """The same frame given by hand (`--roi full`): its walls fit clearly (contrast over 3) a cell along, so the
    cells may be their neighbours; the review holds the tray and says why."""
    spec, scene, photo = _framed("200", "white_foam", 0.03)
    analysis = analyse_tray(photo, spec, roi="full", method="threshold")
    assert analysis.grid_mode == "fitted" and analysis.grid_contrast > 3
    assert np.mean([c.cls == t.cls for c, t in zip(analysis.cells, scene.truth, strict=True)]) < 0.9  # why it matters
    assert analysis.review.needed and analysis.review.figures["grid_moved_pitch"] > 1.0
    assert "pitch from the region's even grid" in analysis.review.reason


@needs_photos
@pytest.mark.parametrize("path, tray", [p for p in photo_trays() if len(p.values[1].get("roi") or ()) == 4])
def test_real_trays_cut_to_their_box_have_every_clear_cell_right_under_auto(path, tray):
    """Real photographs cut to each labelled tray's box, classified with `auto`. Inside such a close crop the tray
    finder took a wrong object for the tray (the arabidopsis 3x5 tray one pitch to the right, past the picture's edge:
    4 cells wrong, held for review); where the found tray reaches the edge the whole frame is tried too and taken
    where its walls fit better. Only the 18 pots without shared walls are refused (auto may refuse)."""
    x0, y0, x1, y1 = tray["roi"]
    photo = read_image(path)[y0:y1, x0:x1]
    try:
        analysis = analyse_tray(photo, real_spec(tray), roi="auto", config=ROSETTE_STANDARD)
    except RoiError:
        assert path.parent.name == "plantcv-tutorial-roi-brassica-18pot"
        return
    wrong = [(c["row"], c["col"]) for c in tray["cells"]
             if not c.get("borderline") and analysis.cell(c["row"], c["col"]).cls != labelled_class(c)]
    assert not wrong, (wrong, analysis.roi_refined)


@needs_photos
def test_the_real_flat_framed_on_its_outline_is_classified_whole_by_the_shipped_classifier():
    labels_path = next(p for p in PHOTOS if p.parent.name == "plantcv-workshop-multiplant")
    labels = json.loads(labels_path.read_text())
    tray = labels["trays"][1]
    x0, y0, x1, y1 = tray["roi"]
    photo = read_image(labels_path.parent / labels["image"])[y0:y1, x0:x1]
    analysis = analyse_tray(photo, real_spec(tray), roi="auto", method="cnn")  # before: "no 3x5 tray grid"
    assert analysis.roi_mode == "full" and not analysis.review.needed
    assert all(analysis.cell(c["row"], c["col"]).cls == labelled_class(c) for c in tray["cells"] if not c.get("borderline"))


@needs_photos
@pytest.mark.parametrize("path, tray", list(photo_trays()))
def test_auto_on_a_whole_real_photograph_of_two_flats_never_acts_on_a_wrong_cell_unseen(path, tray):
    """Each whole photograph shows a 1x5 strip beside a 3x5 flat: `auto`, asked for one, finds the object both make and
    may fit the wrong rows in it (1-5 clear cells wrong on 4 trays, and nothing said, before `found_outside_share`).
    The tray is then held for review; `auto` may also refuse (the 18 pots)."""
    try:
        analysis = analyse_tray(read_image(path), parse_tray_spec(f"{tray['rows']}x{tray['cols']}"), roi="auto", method="cnn")
    except RoiError:
        return
    wrong = [(c["row"], c["col"]) for c in tray["cells"]
             if not c.get("borderline") and analysis.cell(c["row"], c["col"]).cls != labelled_class(c)]
    assert not wrong or analysis.review.needed, (wrong, analysis.review.figures)
