"""A picture of a grid that is not the machine's tray is classified on the region's own aspect (classifier.photo_spec)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from classifier.photo_spec import picture_spec, spec_for_box
from core.config import TrayConfig
from core.typedconfig import build

CONFIGURED = TrayConfig()  # 50 holes, 540 x 280 mm, 10 mm rim


def aspect(spec) -> float:
    return spec.pitch_x_mm / spec.pitch_y_mm


def rim_mm(spec) -> float:
    return (spec.outer_x_mm - spec.cols * spec.pitch_x_mm) / 2


def test_another_grid_takes_the_region_s_aspect_and_no_rim():
    spec = picture_spec("1x5", CONFIGURED, "190,15,2425,425")
    assert (spec.rows, spec.cols, rim_mm(spec), spec.name) == (1, 5, 0.0, "1x5")
    assert aspect(spec) == pytest.approx((2235 / 5) / 410)  # square-ish pots, not 540 / 5 by 280
    turned = picture_spec("1x5", CONFIGURED, "190,15,2425,15,2425,425,190,425")  # the same region as four corners
    assert aspect(turned) == pytest.approx(aspect(spec))


def test_a_preset_or_the_configured_grid_keeps_the_configured_size_and_a_given_size_wins():
    for text in ("200", "10x20", "50", None):
        spec = picture_spec(text, CONFIGURED, "100,100,300,900")
        assert (spec.outer_x_mm, spec.outer_y_mm, rim_mm(spec)) == pytest.approx((540.0, 280.0, 10.0)), text
    own = build(TrayConfig, {"spec": "3x5", "outer_x_mm": 400.0, "outer_y_mm": 300.0, "rim_mm": 5.0})
    spec = picture_spec("3x5", own, "0,0,1000,100")  # the machine's own custom tray: its size, whatever the box
    assert (spec.outer_x_mm, spec.outer_y_mm, rim_mm(spec)) == pytest.approx((400.0, 300.0, 5.0))
    given = picture_spec("1x5", CONFIGURED, "0,0,1000,200", outer_mm=(250.0, 50.0), rim_mm=0.0)
    assert (given.outer_x_mm, given.outer_y_mm, rim_mm(given)) == pytest.approx((250.0, 50.0, 0.0))


def test_the_whole_picture_or_a_found_tray():
    full = picture_spec("2x3", CONFIGURED, "full", image_shape=(400, 900, 3))
    assert aspect(full) == pytest.approx((900 / 3) / (400 / 2))
    found = picture_spec("2x3", CONFIGURED, "auto")
    assert aspect(found) == pytest.approx(1.0) and aspect(found) == aspect(spec_for_box(2, 3, None))


def test_classify_rectifies_five_pots_in_a_row_as_they_are(cli, tmp_path):
    """Five square pots in a 1000 x 200 px region: the CNN's crops are 200 px squares, as in the photograph."""
    image = np.full((240, 1040, 3), 200, np.uint8)
    for col in range(5):
        x0 = 20 + 200 * col
        cv2.rectangle(image, (x0 + 8, 28), (x0 + 192, 212), (40, 50, 60), -1)  # dark substrate in a pot
        cv2.circle(image, (x0 + 100, 120), 35, (40, 170, 60), -1)  # a seedling
    path = tmp_path / "pots.png"
    cv2.imwrite(str(path), image)
    done = cli("classify", str(path), "--tray", "1x5", "--roi", "20,20,1020,220", "--json")
    assert done.returncode == 0, done.stderr
    analysis = json.loads(done.stdout)
    width_px, height_px = analysis["tray"]["rectified_px"]
    assert width_px / height_px == pytest.approx(5.0, rel=0.02)
    assert analysis["review"]["cell_px"] == pytest.approx(200.0, rel=0.05)


def test_a_box_in_numpy_floats_gives_the_same_spec():
    """A script's box straight from OpenCV (float32 corners' min and max) was refused: "outer_y_mm must be a positive
    number of millimetres, got np.float32(271.5)"."""
    box = np.float32([190.0, 15.0, 2425.0, 425.0])
    spec = spec_for_box(1, 5, tuple(box))
    assert type(spec.outer_y_mm) is float and aspect(spec) == pytest.approx(aspect(spec_for_box(1, 5, (190, 15, 2425, 425))))
