"""Trays side by side under `--roi auto` (bench/bench_side_by_side.py, rendered and composed): where the finder takes
part of a neighbour for the tray, the review must hold it rather than let the machine act on the wrong cells."""

from __future__ import annotations

import numpy as np
import pytest

from bench.bench_side_by_side import side_by_side_scene
from classifier.errors import RoiError
from classifier.pipeline import analyse_tray
from core.tray import parse_tray_spec


@pytest.mark.parametrize("gap_px", [20, 60])
def test_half_a_neighbour_taken_for_the_tray_is_held_for_its_proportions(gap_px):
    """The 10 x 20 grid fitted into the ten columns of the half tray beside the one under the camera: half the cells
    wrong. The region is half as wide for its height as a 200-cell tray: held, and the reason says so."""
    spec = parse_tray_spec("200")
    canvas, truth = side_by_side_scene(spec, "grey_plastic", 2, gap_px, across=True)
    try:
        analysis = analyse_tray(canvas, spec, roi="auto", method="threshold")
    except RoiError:
        pytest.fail("the finder refuses this picture now: the test no longer shows the proportion check")
    right = np.mean([c.cls == t for c, t in zip(analysis.cells, truth, strict=True)])
    assert right < 0.9  # the case the check is for: the wrong tray found
    assert analysis.review.figures["region_proportion"] < 0.8
    assert analysis.review.needed and "proportions are" in analysis.review.reason


def test_a_tray_found_alone_keeps_its_proportions():
    from scene import SceneParams, random_truth, render_tray

    spec = parse_tray_spec("200")
    scene = render_tray(spec, random_truth(spec, np.random.default_rng(4)),
                        SceneParams(material="grey_plastic", tray_px=1000.0, rotation_deg=4.0, tilt_x_deg=5.0), seed=4)
    analysis = analyse_tray(scene.image, spec, roi="auto", method="threshold")
    assert abs(analysis.review.figures["region_proportion"] - 1.0) < 0.05
    assert "proportions" not in analysis.review.reason
