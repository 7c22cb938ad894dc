"""A strong magenta cast (grow lights) taken out before the tray is analysed (classifier.white_balance).

Drawn pictures for the correction itself; a RENDERED 200-cell tray (tests/unseen_looks.py, the standard look, seed
9100) under a grow-light cast for what it does to the classes. The cast is a per-channel gain, which a per-channel gain
undoes: a real LED spectrum is more than that, so these tests show the mechanism, not a real-light figure.
"""

import json

import cv2
import numpy as np
import pytest

import classifier.white_balance
from classifier.features import excess_green
from classifier.white_balance import GREEN_MIN, light_bgr, remove_strong_cast

GROW_LIGHT_BGR = (1.4, 0.55, 1.1)  # red and blue LEDs: green falls


def cast(image: np.ndarray, gains_bgr) -> np.ndarray:
    return np.clip(image.astype(np.float32) * np.asarray(gains_bgr, np.float32), 0, 255).astype(np.uint8)


def foam_tray() -> np.ndarray:
    """White foam walls round brown cells, a green seedling in each."""
    image = np.full((240, 400, 3), (225, 230, 232), np.uint8)
    for x in range(20, 380, 90):
        cv2.rectangle(image, (x, 40), (x + 70, 200), (40, 60, 90), -1)
        cv2.circle(image, (x + 35, 120), 14, (60, 170, 90), -1)
    return image


def test_a_grow_light_cast_is_taken_out_and_the_seedlings_are_green_again():
    tray = foam_tray()
    magenta = cast(tray, GROW_LIGHT_BGR)
    assert excess_green(magenta)[120, 55] <= 5  # under the cast the leaf has next to no excess green
    corrected, correction = remove_strong_cast(magenta)
    assert correction.applied and correction.light_bgr[1] < GREEN_MIN
    assert "magenta cast" in correction.words()
    wall = corrected[10, 10].astype(int)
    assert wall.max() - wall.min() <= 8  # the foam is grey again
    assert excess_green(corrected)[120, 55] > 60
    assert correction.to_dict()["corrected"] is True


def test_a_picture_in_the_trained_range_is_left_exactly_as_it_was():
    tray = foam_tray()
    warm = cast(tray, (0.8, 1.0, 1.2))  # a warm white balance, as the renderer draws them
    for picture in (tray, warm):
        same, correction = remove_strong_cast(picture)
        assert same is picture and not correction.applied and correction.words() == ""
    assert light_bgr(warm)[1] >= GREEN_MIN


def test_a_green_picture_is_never_corrected():
    """A tray covered by large leaves is green for a good reason."""
    leaves = np.full((200, 200, 3), (60, 200, 70), np.uint8)
    assert light_bgr(leaves)[1] > 1.2
    same, correction = remove_strong_cast(leaves)
    assert same is leaves and not correction.applied


@pytest.mark.slow
def test_a_rendered_tray_under_grow_lights_is_classified_as_without_them_and_held(cli, tmp_path, monkeypatch):
    from unseen_looks import NURSERY_200, render_look, truth_classes

    from classifier.pipeline import analyse_tray, cnn_classifier
    from core.config import ClassifierConfig

    shipped = cnn_classifier(None, ClassifierConfig())
    tray = render_look(0, 9100, None, NURSERY_200)
    truth = truth_classes(tray)
    magenta = cast(tray.image, GROW_LIGHT_BGR)

    def cull_right(analysis) -> float:
        classes = np.array(analysis.classes())
        return float(np.mean((classes == "healthy") == (truth == "healthy")))

    plain = analyse_tray(tray.image, tray.spec, roi=tray.corners_px, method="cnn", cnn=shipped)
    corrected = analyse_tray(magenta, tray.spec, roi=tray.corners_px, method="cnn", cnn=shipped)
    assert not plain.colour_cast.applied and not plain.review.needed
    assert corrected.colour_cast.applied and corrected.review.needed and "magenta cast" in corrected.review.reason
    assert cull_right(corrected) >= cull_right(plain) - 0.01
    monkeypatch.setattr(classifier.white_balance, "GREEN_MIN", 0.0)  # never corrected
    uncorrected = analyse_tray(magenta, tray.spec, roi=tray.corners_px, method="cnn", cnn=shipped)
    assert not uncorrected.colour_cast.applied and cull_right(uncorrected) < 0.9
    monkeypatch.undo()

    path = tmp_path / "magenta.png"
    cv2.imwrite(str(path), magenta)
    roi = ",".join(f"{v:.1f}" for v in np.asarray(tray.corners_px).reshape(-1))
    result = cli("classify", str(path), "--tray", "200", "--roi", roi, "--json")
    assert result.returncode == 0, result.stderr
    shown = json.loads(result.stdout)
    assert shown["tray"]["colour_cast"]["corrected"] is True and shown["review"]["light_green"] < GREEN_MIN
