"""A colour cast over the whole photograph (a camera's white balance off towards green, fluorescent tubes, green shade
cloth) lifts the excess green of walls and substrate alike. At a fixed plant level every pixel read as plant, so no
pixel was wall evidence and a region the user gave was refused ("wall contrast 0.00"): every cell of the tray lost.
The plant level of the wall fit now rises with the view's own low green (classifier.grid)."""

from __future__ import annotations

import numpy as np
import pytest
from vision_rig import synthetic_tray

from classifier.pipeline import analyse_tray
from core.tray import parse_tray_spec


def _green_cast(image: np.ndarray, gain: float) -> np.ndarray:
    return np.clip(image * np.float32([1 / gain, gain, 1 / gain]), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("wall", [(235, 235, 235), (120, 120, 120), (40, 40, 40)], ids=["white", "grey", "black"])
@pytest.mark.parametrize("gain", [1.15, 1.3])
def test_a_green_cast_leaves_the_walls_found_and_the_cells_right(wall, gain):
    spec = parse_tray_spec("50")
    plants = {index: 0.15 for index in range(spec.cell_count) if index % 3}
    image = _green_cast(synthetic_tray(spec, 8.0, plants, wall=wall), gain)
    height, width = image.shape[:2]
    analysis = analyse_tray(image, spec, roi=(0, 0, width - 1, height - 1), method="threshold")
    assert analysis.grid_mode == "fitted" and analysis.grid_contrast >= 0.8
    assert [cell.cls == "healthy" for cell in analysis.cells] == [index in plants for index in range(spec.cell_count)]


def test_a_rendered_black_tray_under_a_blue_white_balance_turned_towards_green_is_fitted():
    """A recipe tray (rendered: black plastic, the camera's white balance far to blue) with every hue turned 8 towards
    green-yellow, as bench_real_shifts turns the real photographs: 99 % of its pixels passed the fixed plant level."""
    import cv2

    from scene import SceneParams, random_truth, render_tray

    spec = parse_tray_spec("4x8")
    truth = random_truth(spec, np.random.default_rng(9))
    params = SceneParams(material="black_plastic", tray_px=442.0, rotation_deg=-7.4, background="bench_steel",
                         white_balance=(1.41, 1.04, 0.59), exposure=0.81, blur_px=2.0, haze=0.26)
    scene = render_tray(spec, truth, params, seed=9)
    hsv = cv2.cvtColor(scene.image, cv2.COLOR_BGR2HSV).astype(np.int32)
    hsv[..., 0] = (hsv[..., 0] - 8) % 180
    turned = cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2BGR)
    analysis = analyse_tray(turned, spec, roi=np.asarray(scene.tray_corners_px), method="threshold")
    assert analysis.grid_mode == "fitted" and analysis.grid_contrast >= 0.8
