"""The vision pipeline's fast paths give what the plain computations give.

Each of these replaces a slower but obvious computation (issue 3's speed target): the lattice
search's batched sampling and its pruned penalty, the banded filters, numpy's random pairs
replayed, the top view's homography without the warp. Each is checked here against the
obvious computation, on data that exercises its edge cases (NaN, the ends of a profile, bands
that do not divide the image, kernels of even size).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from classifier import grid
from classifier.features import excess_green, in_bands, moss_fractions
from classifier.roi import SourceImage, rectify, view_homography
from classifier.tray_finder import _distinct_pairs
from core.tray import parse_tray_spec


def _interpolated(table: np.ndarray, position: float) -> float:
    """Linear interpolation at a pixel-centre position; NaN outside or next to a NaN."""
    index = position - 0.5
    if index < 0 or index > len(table) - 1:
        return np.nan
    lower = int(np.floor(index))
    upper = min(lower + 1, len(table) - 1)
    fraction = index - lower
    return table[lower] * (1 - fraction) + table[upper] * fraction


def _profiles(rng: np.random.Generator, rows: int, length: int) -> list[np.ndarray]:
    tables = [rng.normal(size=(rows, length)) for _ in range(3)]
    for table in tables:
        table[rng.random(table.shape) < 0.1] = np.nan
        table[:, :3] = np.nan  # a profile's end without evidence
    return tables


def test_lattice_means_are_the_means_of_the_interpolated_walls():
    rng = np.random.default_rng(3)
    rows, length, walls = 2, 60, 5
    tables = _profiles(rng, rows, length)
    which = np.array([0] + [1] * (walls - 2) + [2])
    offsets = rng.uniform(-4, 20, size=(rows, 6))
    pitches = rng.uniform(9, 13, size=(rows, 4))
    means = grid._Tables(tables).lattice_means(offsets, pitches, which)
    for r in range(rows):
        for i, offset in enumerate(offsets[r]):
            for j, pitch in enumerate(pitches[r]):
                values = [_interpolated(tables[which[k]][r], offset + k * pitch) for k in range(walls)]
                expected = np.nanmean(values) if not np.isnan(values).all() else -np.inf
                assert means[r, i, j] == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_lattice_means_of_lattices_reaching_far_beyond_the_profile():
    rng = np.random.default_rng(4)
    tables = _profiles(rng, 1, 30)
    which = np.array([0, 1, 2])
    offsets = np.array([[-80.0, 5.0, 200.0]])  # beyond the zero padding on either side
    pitches = np.array([[10.0, 60.0]])
    means = grid._Tables(tables).lattice_means(offsets, pitches, which)
    for i, offset in enumerate(offsets[0]):
        for j, pitch in enumerate(pitches[0]):
            values = [_interpolated(tables[which[k]][0], offset + k * pitch) for k in range(3)]
            expected = np.nanmean(values) if not np.isnan(values).all() else -np.inf
            assert means[0, i, j] == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_best_lattice_with_the_pruned_penalty_is_the_best_of_all_penalised():
    rng = np.random.default_rng(5)
    walls = 7  # n = 6 cells: the one-cell-off penalty applies
    first, middle, last = _profiles(rng, 1, 120)
    opening = rng.normal(size=(1, 120))
    responses = grid._Responses(grid._Tables([first, middle, last]), grid._Tables([opening]))
    offsets = rng.uniform(0, 15, size=(1, 40))
    pitches = rng.uniform(14, 17, size=(1, 50))
    best, score = grid._best_lattices(responses, offsets, pitches, walls - 1)
    which = [0] + [1] * (walls - 2) + [2]
    scores = np.full((40, 50), -np.inf)
    for i, offset in enumerate(offsets[0]):
        for j, pitch in enumerate(pitches[0]):
            values = [_interpolated((first, middle, last)[which[k]][0], offset + k * pitch) for k in range(walls)]
            if np.isnan(values).all():
                continue
            middles = np.nan_to_num([_interpolated(opening[0], offset + (k + 0.5) * pitch) for k in range(walls - 1)])
            scores[i, j] = np.nanmean(values) - 0.5 * (middles.max() - np.median(middles))
    assert best[0] == scores.argmax()
    assert score[0] == pytest.approx(scores.max(), rel=1e-9)


def test_row_medians_are_numpys_nanmedian():
    rng = np.random.default_rng(6)
    for _ in range(50):
        values = np.round(rng.normal(size=(rng.integers(1, 8), rng.integers(1, 40))), 1)
        values[rng.random(values.shape) < 0.5] = np.nan
        values[:, 0] = rng.normal(size=len(values))  # every row holds a number
        assert np.array_equal(grid._row_medians(values), np.nanmedian(values, axis=1))


@pytest.mark.parametrize("count", [2, 3, 10, 317, 4000])
def test_distinct_pairs_replay_numpys_choice(count):
    drawn = _distinct_pairs(np.random.default_rng(count), count, 60)
    rng = np.random.default_rng(count)
    assert drawn == [rng.choice(count, size=2, replace=False).tolist() for _ in range(60)]


def test_excess_green_in_bands_is_2g_minus_r_minus_b_saturated():
    rng = np.random.default_rng(7)
    image = rng.integers(0, 256, size=(150, 37, 3), dtype=np.uint8)  # 150 rows: bands of 64 do not divide it
    b, g, r = (image[..., c].astype(int) for c in range(3))
    assert np.array_equal(excess_green(image), np.clip(2 * g - r - b, 0, 255).astype(np.uint8))


@pytest.mark.parametrize("kernel", [2, 5])
def test_filters_in_bands_equal_the_whole_image_filtered(kernel):
    rng = np.random.default_rng(8)
    image = (rng.random((301, 45)) < 0.4).astype(np.uint8) * 255
    image[:, 20:] = cv2.GaussianBlur(rng.integers(0, 256, size=(301, 25), dtype=np.uint8), (5, 5), 0)
    structure = cv2.getStructuringElement(cv2.MORPH_RECT, (kernel, kernel))

    def opened(rows: np.ndarray) -> np.ndarray:
        return cv2.morphologyEx(cv2.threshold(cv2.GaussianBlur(rows, (5, 5), 0), 90, 255, cv2.THRESH_BINARY)[1], cv2.MORPH_OPEN, structure)

    whole = opened(image)
    banded = in_bands(len(image), 2 + 2 * kernel, lambda lo, hi: opened(image[lo:hi]), band_rows=64)
    pair = in_bands(len(image), 2 + 2 * kernel, lambda lo, hi: (opened(image[lo:hi]), image[lo:hi] // 2), band_rows=50)
    assert np.array_equal(banded, whole)
    assert np.array_equal(pair[0], whole) and np.array_equal(pair[1], image // 2)


def test_view_homography_is_the_warps():
    spec = parse_tray_spec("50")
    photo = SourceImage(np.zeros((1277, 2548, 3), dtype=np.uint8))
    corners = np.array([[80.0, 40.0], [2460.0, 60.0], [2450.0, 1250.0], [90.0, 1230.0]])
    for scale in (0.8, 4.4):
        assert np.array_equal(view_homography(photo, corners, spec, scale), rectify(photo, corners, spec, scale).homography)


def test_a_padded_view_holds_the_regions_own_pixels_and_marks_what_lies_past_the_picture():
    spec = parse_tray_spec("50")
    rng = np.random.default_rng(3)
    photo = rng.integers(0, 256, size=(700, 1200, 3), dtype=np.uint8)
    inside = np.array([[100.0, 80.0], [1100.0, 90.0], [1090.0, 620.0], [110.0, 610.0]])
    plain, padded = rectify(photo, inside, spec, 2.0, coverage=True), rectify(photo, inside, spec, 2.0, coverage=True, pad_px=30)
    height, width = plain.image.shape[:2]
    assert padded.image.shape[:2] == (height + 60, width + 60)
    assert np.array_equal(padded.image[30 : 30 + height, 30 : 30 + width], plain.image)
    assert plain.coverage is None and padded.coverage is None  # the padded view still lies inside the picture
    assert np.allclose(padded.to_source(np.array([[30.0, 30.0]])), plain.to_source(np.array([[0.0, 0.0]])))
    edge = np.array([[5.0, 5.0], [1195.0, 5.0], [1195.0, 695.0], [5.0, 695.0]])
    past = rectify(photo, edge, spec, 2.0, coverage=True, pad_px=30)
    assert past.coverage is not None and past.coverage[0, 0] == 0 and past.coverage[40, 40] == 255


@pytest.mark.parametrize("leaf_exg, green_min", [(25.0, 10.0), (31.7, 4.5), (0.0, 0.0)])
def test_moss_fractions_are_the_plain_share(leaf_exg, green_min):
    rng = np.random.default_rng(9)
    image = rng.integers(0, 256, size=(60, 80, 3), dtype=np.uint8)
    image[..., 1] = np.clip(image[..., 1].astype(int) + 60, 0, 255)  # greener than random
    b, g, r = (image[..., c].astype(int) for c in range(3))
    leaves = (np.clip(2 * g - r - b, 0, 255) >= leaf_exg).astype(np.uint8)
    near_leaf = cv2.dilate(leaves, np.ones((3, 3), np.uint8)) > 0
    moss = (np.minimum(np.clip(g - r, 0, 255), np.clip(g - b, 0, 255)) >= green_min) & ~near_leaf
    boxes = np.array([[0, 0, 80, 60], [10.4, 5.6, 30.2, 40.0], [-5, -5, 12, 9], [70, 50, 95, 70], [20, 20, 20, 30]])
    expected = []
    for x0, y0, x1, y1 in np.rint(boxes).astype(int):
        x0, x1, y0, y1 = max(0, x0), min(80, x1), max(0, y0), min(60, y1)
        expected.append(moss[y0:y1, x0:x1].mean() if x1 > x0 and y1 > y0 else 0.0)
    assert moss_fractions(image, boxes, leaf_exg, green_min) == pytest.approx(expected, abs=1e-12)

