"""Leaf area as the classical pipeline measures it (ExG = 2G - R - B, Otsu, opening) against the renderer's
truth, and moss that must not read as leaf."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from core.tray import parse_tray_spec
from scene import SPROUTS_PER_MM2, CellTruth, SceneParams, random_truth, render_tray
from scene.camera import apply_homography


def _exg_leaf_mask(image: np.ndarray, tray_corners: np.ndarray) -> np.ndarray:
    b, g, r = (image[..., i].astype(np.int16) for i in range(3))
    exg = np.clip(2 * g - r - b, 0, 255).astype(np.uint8)
    exg = cv2.GaussianBlur(exg, (3, 3), 0)
    inside = np.zeros(exg.shape, np.uint8)
    cv2.fillPoly(inside, [tray_corners.round().astype(np.int32)], 1)
    threshold, _ = cv2.threshold(exg[inside > 0].reshape(-1, 1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    mask = ((exg > threshold) & (inside > 0)).astype(np.uint8)
    return cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))


def _box_counts(scene, mask: np.ndarray) -> np.ndarray:
    """Mask pixels whose centres fall in each cell's pitch box (straight top view: boxes are axis-aligned)."""
    spec = scene.spec
    x0, y0 = spec.grid_origin_mm
    counts = []
    for cell in spec.cells():
        corners_mm = [
            (x0 + (cell.col - 1) * spec.pitch_x_mm, y0 + (cell.row - 1) * spec.pitch_y_mm),
            (x0 + cell.col * spec.pitch_x_mm, y0 + cell.row * spec.pitch_y_mm),
        ]
        (ax, ay), (bx, by) = apply_homography(scene.tray_to_image, corners_mm)
        counts.append(int(mask[int(np.ceil(ay)) : int(np.ceil(by)), int(np.ceil(ax)) : int(np.ceil(bx))].sum()))
    return np.array(counts)


@pytest.mark.parametrize("material", ["black_plastic", "white_foam"])
def test_exg_leaf_area_on_a_clean_top_view_agrees_with_the_truth(material):
    spec = parse_tray_spec("50")
    truth = random_truth(spec, np.random.default_rng(21), crossing_rate=0.1)
    scene = render_tray(spec, truth, SceneParams.clean(material=material, tray_px=1400.0), seed=21)
    measured = _box_counts(scene, _exg_leaf_mask(scene.image, scene.tray_corners_px))
    box_px = spec.pitch_x_mm * spec.pitch_y_mm * scene.px_per_mm**2
    for index, cell in enumerate(truth):
        expected = scene.green_in_box_px[index]
        if expected == 0:
            assert measured[index] < 0.001 * box_px, f"cell {index} ({cell.cls}) shows green where there is no leaf"
        else:
            # thin petioles and anti-aliased margins are what the opening and the threshold lose first:
            # the boundary grows as the square root of the area
            tolerance = 0.12 + 2.0 / np.sqrt(expected)
            assert measured[index] == pytest.approx(expected, rel=tolerance, abs=10), f"cell {index} ({cell.cls})"


def test_moss_and_plant_labels_are_visible_but_not_leaf():
    spec = parse_tray_spec("32")
    truth = random_truth(spec, np.random.default_rng(4), moss_rate=0.0, unqualified_fraction=0.0, crossing_rate=0.0)
    moss_cells = [spec.index(1, 1), spec.index(2, 4), spec.index(3, 7), spec.index(4, 2)]
    bare = spec.index(4, 8)
    for index in moss_cells:
        truth[index] = CellTruth.empty(moss=0.7)
    truth[bare] = CellTruth.empty()
    labelled = spec.index(3, 3)
    truth[labelled] = CellTruth.empty(label=True)
    truth[spec.index(1, 8)] = CellTruth(cls="weak", size_frac=0.008, stage_days=10, moss=0.5, plant_seed=3)
    scene = render_tray(spec, truth, SceneParams.clean(tray_px=1100.0), seed=4)
    assert scene.moss[moss_cells].all() and not scene.moss[bare]
    measured = _box_counts(scene, _exg_leaf_mask(scene.image, scene.tray_corners_px))
    box_px = spec.pitch_x_mm * spec.pitch_y_mm * scene.px_per_mm**2
    assert all(measured[i] < 0.002 * box_px for i in [*moss_cells, labelled])
    # a weak seedling on moss is still found, at about its area
    weak = spec.index(1, 8)
    assert measured[weak] == pytest.approx(scene.own_leaf_area_px[weak], rel=0.25)
    # the moss is there to see: greener than bare peat
    b, g, r = (scene.image[..., i].astype(int) for i in range(3))
    exg = 2 * g - r - b

    def mean_exg(index):
        x, y = scene.cell_centres_px[index].round().astype(int)
        half = int(0.3 * spec.pitch_x_mm * scene.px_per_mm)
        return exg[y - half : y + half, x - half : x + half].mean()

    assert min(mean_exg(i) for i in moss_cells) > mean_exg(bare) + 8
    grey = scene.image.mean(axis=2)
    x, y = scene.cell_centres_px[labelled].round().astype(int)
    half = int(0.45 * spec.pitch_x_mm * scene.px_per_mm)
    assert (grey[y - half : y + half, x - half : x + half] > 200).sum() > 0.03 * (2 * half) ** 2  # the white label


def test_the_photograph_warped_back_by_the_truth_puts_every_leaf_in_its_box():
    """Rotated and tilted, then rectified with the true homography: the ExG area per cell box is the truth's."""
    spec = parse_tray_spec("32")
    truth = random_truth(spec, np.random.default_rng(8), crossing_rate=0.2)
    params = SceneParams.clean(tray_px=1200.0, rotation_deg=6.0, tilt_x_deg=4.0, tilt_y_deg=-3.0)
    scene = render_tray(spec, truth, params, seed=8)
    top = scene.rectified()
    height, width = top.shape[:2]
    assert (width, height) == scene.rectified_size
    corners = np.array([[0, 0], [width - 1, 0], [width - 1, height - 1], [0, height - 1]], float)
    mask = _exg_leaf_mask(top, corners)
    for index in range(spec.cell_count):
        x0, y0, x1, y1 = scene.cell_box_px(index)
        measured, expected = mask[y0:y1, x0:x1].sum(), scene.green_in_box_px[index]
        assert measured == pytest.approx(expected, rel=0.15 + 2.5 / np.sqrt(max(expected, 1)), abs=12), f"cell {index}"


def test_algal_growth_shows_leaf_green_specks_each_too_small_for_a_leaf():
    """The speckle a tiny seedling is told apart from: many specks as green as a leaf, none the size of one."""
    spec = parse_tray_spec("21")
    truth = [CellTruth.empty() for _ in range(spec.cell_count)]
    algae, moss = spec.index(2, 3), spec.index(2, 5)
    truth[algae] = CellTruth.empty(moss=0.6, sprouts=SPROUTS_PER_MM2[1])
    truth[moss] = CellTruth.empty(moss=0.6)
    scene = render_tray(spec, truth, SceneParams.clean(tray_px=1400.0), seed=2)
    top = scene.rectified()
    b, g, r = (top[..., i].astype(int) for i in range(3))
    leaf_green = ((2 * g - r - b) > 110).astype(np.uint8)

    def specks_mm2(index):
        x0, y0, x1, y1 = scene.cell_box_px(index)
        count, _, stats, _ = cv2.connectedComponentsWithStats(leaf_green[y0:y1, x0:x1], connectivity=8)
        return stats[1:, cv2.CC_STAT_AREA] / scene.px_per_mm**2

    specks = specks_mm2(algae)
    box_mm2 = spec.pitch_x_mm * spec.pitch_y_mm
    # each speck (its anti-aliased rim included) smaller than the smallest weak seedling (0.15 % of the box)
    assert len(specks) >= 30 and np.median(specks) < 2.0 and specks.max() < 0.0015 * box_mm2
    assert len(specks_mm2(moss)) == 0  # plain moss: a dull film and dots, nowhere as green as a leaf
