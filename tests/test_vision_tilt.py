"""A camera tilted away from square-on (a keystone), as bench_real_shifts tilts the real photographs; the tray
tests are on RENDERED trays."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bench.bench_real_shifts import _tilted, tilted_picture
from classifier.pipeline import analyse_tray, cnn_classifier
from core.config import ClassifierConfig, TrayConfig


@pytest.mark.parametrize("edge", ["top", "left"])
def test_the_tilt_shortens_the_far_edge_and_takes_the_region_along(edge):
    image = np.zeros((300, 400, 3), np.uint8)
    cv2.rectangle(image, (40, 30), (360, 270), (255, 255, 255), -1)
    tilted, roi = _tilted(0.1, edge)(image, (40.0, 30.0, 360.0, 270.0))
    ys, xs = np.nonzero(tilted[..., 0] > 127)
    assert roi == pytest.approx((xs.min(), ys.min(), xs.max(), ys.max()), abs=2.0)
    _, matrix = tilted_picture(image, 0.1, edge)
    far = cv2.perspectiveTransform(np.float32([[[40, 30], [360, 30] if edge == "top" else [40, 270]]]), matrix)[0]
    far_px = float(np.linalg.norm(far[1] - far[0]))
    if edge == "top":  # the far edge of the rectangle shorter, the near one (by the picture's bottom) near as it was
        measured = (np.ptp(xs[ys == ys.min()]), np.ptp(xs[ys == ys.max()]))
    else:
        measured = (np.ptp(ys[xs == xs.min()]), np.ptp(ys[xs == xs.max()]))
    assert measured[0] == pytest.approx(far_px, abs=3) and far_px < 0.85 * measured[1]
    with pytest.raises(ValueError, match="tilt edge 'bottom'"):
        tilted_picture(image, 0.1, "bottom")


@pytest.fixture(scope="module")
def square_on_200():
    from scene import SceneParams, random_truth, render_tray

    spec = TrayConfig().tray_spec("200")
    scene = render_tray(spec, random_truth(spec, np.random.default_rng(8)), SceneParams(tray_px=1400), seed=8)
    corners = np.asarray(scene.tray_corners_px)
    return scene, spec, (*corners.min(axis=0), *corners.max(axis=0))


@pytest.mark.slow
@pytest.mark.parametrize("edge", ["top", "left"])
def test_a_200_cell_tray_from_a_tilted_camera_is_cut_on_its_walls_in_the_box_drawn_round_it(square_on_200, edge):
    """The far rows 20 % narrower than the near ones: a grid of equal cells in the upright box would be a pitch out at
    the far corners. The walls are fitted and the cells come out as square-on (199 of 200 on this tray)."""
    scene, spec, roi = square_on_200
    tilted, box = _tilted(0.1, edge)(scene.image, roi)
    config = ClassifierConfig()
    analysis = analyse_tray(tilted, spec, roi=",".join(f"{v:.1f}" for v in box), method="cnn",
                            cnn=cnn_classifier(None, config), config=config)
    right = sum(cls == truth.cls for cls, truth in zip(analysis.classes(), scene.truth, strict=True))
    assert analysis.grid_mode == "fitted" and right >= 197, (analysis.grid_mode, right)
    assert not analysis.review.needed, analysis.review.reason
