"""The colour looks of the evidence rule (classifier.features.add_colour_leaves) on drawn cells.

A brown, grainy substrate; a leaf that excess green does not see (teal, near-white yellowish, or
red); the distractors the looks must leave alone: a cream wall the grid cut into the cell's edge,
white perlite grains, a teal leaf reaching in from a neighbour at the edge, a pale grain turned pink
by a warm-magenta white balance, a greyish-pink grain on dark peat.
"""

import cv2
import numpy as np
import pytest

import classifier.features
from classifier.features import LeafMask, add_colour_leaves, cell_colour, excess_green, substrate

SIDE = 60
SUBSTRATE_BGR = (40, 60, 90)  # dark brown peat
TEAL_BGR = (200, 140, 90)  # hue ~106 (OpenCV), excess green < 0
CHLOROTIC_BGR = (205, 250, 250)  # near-white, a little yellow: saturation ~45, hue 30
PERLITE_BGR = (235, 238, 240)  # white grains: no saturation to speak of
CREAM_BGR = (200, 235, 245)  # cream foam: as pale and yellow as a chlorotic leaf
RED_BGR = (60, 40, 150)  # a red lettuce leaf: hue ~174 (OpenCV), value 150, saturation ~187, excess green < 0
PINK_GRAIN_BGR = (175, 160, 215)  # a perlite grain under a magenta cast: hue ~172, value 215, saturation ~65
DARK_PEAT_BGR = (22, 32, 48)
DARK_RED_BGR = (34, 26, 50)  # a red leaf in the shade: hue ~170, saturation ~122, value 50; 13 from dark peat in Lab chroma
GREY_PINK_GRAIN_BGR = (118, 110, 130)  # a greyish-pink grain: hue ~168, saturation ~39; 12 from dark peat in Lab chroma


def tray_of(cells: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Cells side by side in one image, and their boxes."""
    image = np.hstack(cells)
    boxes = np.array([(i * SIDE, 0, (i + 1) * SIDE, SIDE) for i in range(len(cells))])
    return image, boxes


def peat(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    cell = np.full((SIDE, SIDE, 3), SUBSTRATE_BGR, np.float32) + rng.normal(0, 6, (SIDE, SIDE, 1))
    return np.clip(cell, 0, 255).astype(np.uint8)


def grainy_dark_peat(seed: int) -> np.ndarray:
    """Dark peat with coloured grains: a chroma texture of 8, so the texture level asks 24 of a leaf."""
    rng = np.random.default_rng(seed)
    cell = np.full((SIDE, SIDE, 3), DARK_PEAT_BGR, np.float32) + rng.normal(0, 4, (SIDE, SIDE, 1)) + rng.normal(0, 8, (SIDE, SIDE, 3))
    return np.clip(cell, 0, 255).astype(np.uint8)


def look(image, boxes, index, which):
    leaf = LeafMask(np.zeros(image.shape[:2], np.uint8), None, 0.0, 0.0)
    colour = cell_colour(image, tuple(boxes[index]), substrate(image, boxes), index)
    return add_colour_leaves(colour, leaf, tuple(boxes[index]), opening_px=2, look=which), leaf.crop(leaf.mask, tuple(boxes[index]))


def with_blob(cell: np.ndarray, bgr, centre, radius) -> np.ndarray:
    cell = cell.copy()
    cv2.circle(cell, centre, radius, bgr, -1)
    return cell


def test_a_teal_leaf_has_no_excess_green_but_the_chroma_look_finds_it():
    teal = with_blob(peat(1), TEAL_BGR, (30, 30), 7)
    assert excess_green(teal)[30, 30] == 0
    image, boxes = tray_of([peat(s) for s in range(2, 8)] + [teal])
    found, mask = look(image, boxes, 6, "chroma")
    assert found == pytest.approx(np.pi * 7 * 7, rel=0.3)
    assert mask[30, 30] == 255
    assert look(image, boxes, 0, "chroma")[0] == 0  # bare peat: nothing


def test_a_near_white_chlorotic_leaf_is_found_by_the_pale_look_and_white_perlite_is_not():
    chlorotic = with_blob(peat(1), CHLOROTIC_BGR, (30, 30), 6)
    perlite = peat(2)
    for centre in ((15, 15), (40, 20), (25, 42), (44, 44)):
        perlite = with_blob(perlite, PERLITE_BGR, centre, 3)
    image, boxes = tray_of([peat(s) for s in range(3, 8)] + [chlorotic, perlite])
    assert look(image, boxes, 5, "pale")[0] > 60
    assert look(image, boxes, 6, "pale")[0] == 0
    assert look(image, boxes, 6, "chroma")[0] == 0


def test_a_wall_or_a_neighbours_leaf_at_the_cell_edge_is_no_seedling():
    wall = peat(1)
    wall[:, :9] = CREAM_BGR  # the grid box cut 9 px into the cream foam wall
    neighbour = with_blob(peat(2), TEAL_BGR, (2, 30), 9)  # a teal leaf reaching in across the wall
    image, boxes = tray_of([peat(s) for s in range(3, 8)] + [wall, neighbour])
    assert look(image, boxes, 5, "pale")[0] == 0
    assert look(image, boxes, 5, "chroma")[0] == 0
    assert look(image, boxes, 6, "chroma")[0] == 0


def test_a_red_leaf_is_found_by_the_chroma_look_and_a_pale_grain_turned_pink_by_a_cast_is_not():
    red = with_blob(peat(1), RED_BGR, (30, 30), 7)
    assert excess_green(red)[30, 30] == 0
    pink = with_blob(peat(2), PINK_GRAIN_BGR, (30, 30), 7)  # as large as the leaf, as far from the peat in chroma
    image, boxes = tray_of([peat(s) for s in range(3, 8)] + [red, pink])
    found, mask = look(image, boxes, 5, "chroma")
    assert found == pytest.approx(np.pi * 7 * 7, rel=0.3)
    assert mask[30, 30] == 255
    assert look(image, boxes, 6, "chroma")[0] == 0
    assert look(image, boxes, 0, "chroma")[0] == 0  # bare peat: nothing


def test_a_dark_red_leaf_on_grainy_peat_is_found_and_a_greyish_pink_grain_as_close_in_chroma_is_not(monkeypatch):
    """Lab compresses chroma as it darkens: a red leaf in the shade lies nearer the peat than the texture level; a
    saturated red pixel needs only the noise floor, the texture (orange to grey grains) is never saturated red."""
    leaf = with_blob(grainy_dark_peat(1), DARK_RED_BGR, (30, 30), 7)
    grain = with_blob(grainy_dark_peat(2), GREY_PINK_GRAIN_BGR, (30, 30), 7)
    image, boxes = tray_of([grainy_dark_peat(s) for s in range(3, 8)] + [leaf, grain])
    assert substrate(image, boxes).chroma_spread >= 7
    found, mask = look(image, boxes, 5, "chroma")
    assert found == pytest.approx(np.pi * 7 * 7, rel=0.3)
    assert mask[30, 30] == 255
    assert look(image, boxes, 6, "chroma")[0] == 0
    assert look(image, boxes, 0, "chroma")[0] == 0  # bare grainy peat: nothing
    monkeypatch.setattr(classifier.features, "_RED_RELAXED_SATURATION_MIN", 256)  # the texture level alone
    assert look(image, boxes, 5, "chroma")[0] == 0
    monkeypatch.setattr(classifier.features, "_RED_RELAXED_SATURATION_MIN", 0)  # any red pixel at the noise floor
    assert look(image, boxes, 6, "chroma")[0] > 0
