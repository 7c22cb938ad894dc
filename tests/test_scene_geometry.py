"""The renderer's ground-truth geometry against what it drew: outer corners from the tray's edges, cell
centres from the openings, on calibration scenes (empty cells, no blur or noise) under rotation and
perspective."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from core.tray import parse_tray_spec
from scene import CellTruth, SceneParams, render_tray

VIEWS = [
    dict(rotation_deg=0.0, tilt_x_deg=0.0, tilt_y_deg=0.0),
    dict(rotation_deg=6.5, tilt_x_deg=4.0, tilt_y_deg=-3.0),
    dict(rotation_deg=-8.0, tilt_x_deg=-5.0, tilt_y_deg=5.0, fov_deg=70.0),
]


def _calibration(spec, material, background, **view):
    truth = [CellTruth.empty() for _ in range(spec.cell_count)]
    params = SceneParams.clean(material=material, background=background, tray_px=900.0, **view)
    return render_tray(spec, truth, params, seed=2)


def _opening_centroids(scene, spec) -> np.ndarray:
    grey = cv2.cvtColor(scene.image, cv2.COLOR_BGR2GRAY)
    count, _labels, stats, centroids = cv2.connectedComponentsWithStats((grey < 150).astype(np.uint8))
    opening_px = spec.cell_top_x_mm * spec.cell_top_y_mm * scene.px_per_mm**2
    blobs = np.array([centroids[i] for i in range(1, count) if 0.4 * opening_px < stats[i, cv2.CC_STAT_AREA] < 1.2 * opening_px])
    assert len(blobs) == spec.cell_count
    # match to the nominal centres (row-major)
    order = [int(np.argmin(np.linalg.norm(blobs - c, axis=1))) for c in scene.cell_centres_px]
    assert len(set(order)) == spec.cell_count
    return blobs[order]


def _edge_corners(mask: np.ndarray, truth_corners: np.ndarray) -> np.ndarray:
    """Fit a line to the outline's points along each side (away from the rounded corners); intersect."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    outline = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
    lines = []
    for k in range(4):
        a, b = truth_corners[k], truth_corners[(k + 1) % 4]
        direction = (b - a) / np.linalg.norm(b - a)
        normal = np.array([-direction[1], direction[0]])
        t = (outline - a) @ direction / np.linalg.norm(b - a)
        near = np.abs((outline - a) @ normal) < 8
        points = outline[near & (t > 0.1) & (t < 0.9)]
        assert len(points) > 50
        vx, vy, x0, y0 = cv2.fitLine(points.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
        lines.append((np.array([x0, y0]), np.array([vx, vy])))
    corners = []
    for k in range(4):
        (p1, d1), (p2, d2) = lines[k - 1], lines[k]
        s = np.linalg.solve(np.column_stack([d1, -d2]), p2 - p1)
        corners.append(p1 + s[0] * d1)
    return np.array(corners)


@pytest.mark.parametrize("view", VIEWS)
@pytest.mark.parametrize("material,background", [("white_foam", "belt_black"), ("black_plastic", "belt_green")])
def test_outer_corners_are_where_the_tray_edges_meet(view, material, background):
    spec = parse_tray_spec("50")
    scene = _calibration(spec, material, background, **view)
    if material == "white_foam":
        mask = (cv2.cvtColor(scene.image, cv2.COLOR_BGR2GRAY) > 128).astype(np.uint8)
    else:  # the green belt, shadowed or not, against the grey tray and its brown substrate
        b, g, r = (scene.image[..., i].astype(int) for i in range(3))
        mask = (2 * g - r - b < 25).astype(np.uint8)
    # close the cell openings so the tray is one blob
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((15, 15), np.uint8))
    found = _edge_corners(mask, scene.tray_corners_px)
    # a 0.5 px allowance on top of the binarisation's half pixel
    assert np.abs(found - scene.tray_corners_px).max() < 1.5


@pytest.mark.parametrize("view", VIEWS)
def test_cell_centres_are_the_centres_of_the_drawn_openings(view):
    """Lit from two opposite sides in turn (the wall shadows fall one way, then the other), the mean
    centroid of each dark opening is its centre."""
    spec = parse_tray_spec("50")
    scenes = [_calibration(spec, "white_foam", "belt_white", light_dir_deg=a, **view) for a in (135.0, 315.0)]
    assert np.array_equal(scenes[0].cell_centres_px, scenes[1].cell_centres_px)
    found = (_opening_centroids(scenes[0], spec) + _opening_centroids(scenes[1], spec)) / 2
    assert np.abs(found - scenes[0].cell_centres_px).max() < 0.6


def test_a_tray_cut_by_the_border_has_its_corners_outside_the_image():
    spec = parse_tray_spec("72")
    truth = [CellTruth.empty() for _ in range(spec.cell_count)]
    params = SceneParams.clean(material="white_foam", background="belt_green", tray_px=600.0, cut_fraction=0.03, cut_side="left")
    scene = render_tray(spec, truth, params, seed=0)
    left = scene.tray_corners_px[[0, 3], 0]
    extent = np.ptp(scene.tray_corners_px[:, 0])
    assert left == pytest.approx(-0.03 * extent, abs=0.5)
    # the image's first column is tray, not green belt, over the tray's height (away from its rounded corners)
    y0, y1 = int(scene.tray_corners_px[0, 1]) + 12, int(scene.tray_corners_px[3, 1]) - 12
    b, g, r = (scene.image[:, 0, i].astype(int) for i in range(3))
    belt = 2 * g - r - b > 25
    assert not belt[y0:y1].any() and belt[: y0 - 20].all() and belt[y1 + 20 :].all()
    # the cell centres still map exactly: the first column's centres sit one half pitch plus the rim in
    first = scene.cell_centres_px[0]
    expected_x = left[0] + (spec.grid_origin_mm[0] + spec.pitch_x_mm / 2) * scene.px_per_mm
    assert first[0] == pytest.approx(expected_x, abs=0.01)


def test_a_fixed_camera_frame_places_the_tray_by_its_offset():
    """The bench camera: a fixed image size, the tray wherever the belt has carried it."""
    spec = parse_tray_spec("32")
    truth = [CellTruth.empty() for _ in range(spec.cell_count)]
    base = SceneParams.clean(tray_px=400.0, image_size=(640, 480))
    centred = render_tray(spec, truth, base, seed=0)
    moved = render_tray(spec, truth, base.replace(offset_px=(150.0, -40.0)), seed=0)
    assert centred.image.shape == moved.image.shape == (480, 640, 3)
    assert np.allclose(moved.tray_corners_px - centred.tray_corners_px, [150.0, -40.0])
    assert np.allclose(moved.cell_centres_px - centred.cell_centres_px, [150.0, -40.0])
    assert np.allclose(centred.tray_corners_px.mean(axis=0), [319.5, 239.5])
