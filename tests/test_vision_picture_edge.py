"""A region that reaches past the photograph's edge (a tray cut by it, a box drawn beyond it): the cells outside the
picture are classified on what shows, unsure, and the tray is held for review, so no cell is culled or kept unseen.

RENDERED trays (scene.render_tray): the same tray whole and with its last two columns cut off the picture."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from classifier.pipeline import analyse_tray
from classifier.review import OUTSIDE_SHARE_MAX
from core.config import ClassifierConfig, CullConfig, TrayConfig


@pytest.fixture(scope="module")
def tray():
    from scene import SceneParams, random_truth, render_tray

    spec = TrayConfig().tray_spec("21")  # 3 x 7
    scene = render_tray(spec, random_truth(spec, np.random.default_rng(11)), SceneParams(tray_px=900), seed=11)
    corners = np.asarray(scene.tray_corners_px, dtype=np.float64)
    left, right = corners[:, 0].min(), corners[:, 0].max()
    cut_px = int(left + (right - left) * 5.2 / 7)  # a little into the sixth column: columns 6 and 7 mostly off the picture
    return spec, scene.image, corners, cut_px


def _roi(corners: np.ndarray) -> str:
    return ",".join(f"{v:.1f}" for v in corners.reshape(-1))


def test_cells_outside_the_picture_are_unsure_and_the_tray_is_held(tray):
    spec, image, corners, cut_px = tray
    whole = analyse_tray(image, spec, roi=_roi(corners))
    cut = analyse_tray(image[:, :cut_px], spec, roi=_roi(corners))
    confidence_min = CullConfig().confidence_min
    assert not any(c.outside_share for c in whole.cells)
    assert "outside the picture" not in whole.review.reason and whole.review.figures["cells_outside_picture"] == 0
    outside = [c for c in cut.cells if c.outside_share > OUTSIDE_SHARE_MAX]
    assert sorted({c.col for c in outside}) == [6, 7] and len(outside) == 6
    for cell in outside:
        assert cell.confidence < confidence_min and "outside the picture" in cell.doubt
    for cell in cut.cells:
        if cell.col <= 5:
            assert cell.outside_share == 0.0 and "outside the picture" not in cell.doubt
            assert cell.cls == whole.cell(cell.row, cell.col).cls
    assert cut.review.needed and "6 cells lie partly outside the picture" in cut.review.reason
    assert cut.review.figures["cells_outside_picture"] == 6


def test_classify_json_names_the_share_outside_the_picture(tray, cli, tmp_path):
    spec, image, corners, cut_px = tray
    path = tmp_path / "cut.png"
    cv2.imwrite(str(path), image[:, :cut_px])
    result = cli("classify", str(path), "--tray", "21", "--roi", _roi(corners), "--method", "threshold", "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    shares = {(c["row"], c["col"]): c["outside_picture_share"] for c in data["cells"]}
    assert all(shares[(r, 7)] > 0.9 for r in (1, 2, 3)) and all(shares[(r, 1)] == 0 for r in (1, 2, 3))
    assert data["review"]["needed"] and "outside the picture" in data["review"]["reason"]


def test_the_evidence_signals_leave_the_unseen_cells_out(tray):
    """A cut-off cell doubted for being outside is not also counted as the measured leaf disagreeing with its class."""
    spec, image, corners, cut_px = tray
    cut = analyse_tray(image[:, :cut_px], spec, roi=_roi(corners), config=ClassifierConfig())
    seen = [c for c in cut.cells if c.outside_share <= OUTSIDE_SHARE_MAX]
    doubted = sum(1 for c in seen if c.doubt or c.overruled)
    assert cut.review.figures["evidence_doubt_share"] == pytest.approx(doubted / len(cut.cells))
