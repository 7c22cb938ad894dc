"""The lens instrument of `cullreplant bench lens`: where it says a scene point lands is where the distorted picture
shows it, so the bench scores the grid against the true cell centres."""

import cv2
import numpy as np
import pytest

from bench.bench_lens import distorted, distorted_box, distorted_points


@pytest.mark.parametrize("k", [0.0, 0.1, 0.2])
def test_a_dot_lands_where_the_point_map_says(k):
    image = np.zeros((600, 900, 3), np.uint8)
    dots = [(80.0, 70.0), (820.0, 90.0), (450.0, 300.0), (700.0, 540.0), (120.0, 500.0)]
    for x, y in dots:
        cv2.circle(image, (int(x), int(y)), 6, (255, 255, 255), -1)
    bent = distorted(image, k)
    count, _, _, centroids = cv2.connectedComponentsWithStats((bent[:, :, 0] > 127).astype(np.uint8))
    found = centroids[1:]
    for expected in distorted_points(dots, image.shape, k):
        assert np.min(np.hypot(*(found - expected).T)) < 1.0
    assert count - 1 == len(dots)


def test_barrel_distortion_draws_the_corners_in_and_the_box_with_them():
    shape = (600, 900, 3)
    corner, centre = distorted_points([(0.0, 0.0), (449.5, 299.5)], shape, 0.2)
    assert corner[0] > 50 and corner[1] > 30  # the picture's corner moves in by 13 % of the half-diagonal
    assert np.allclose(centre, (449.5, 299.5))
    x0, y0, x1, y1 = distorted_box((100.0, 80.0, 800.0, 520.0), shape, 0.2)
    assert 100 < x0 < x1 < 800 and 80 < y0 < y1 < 520
    assert distorted_box((100.0, 80.0, 800.0, 520.0), shape, 0.0) == pytest.approx((100.0, 80.0, 800.0, 520.0))
