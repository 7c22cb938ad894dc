"""One cell-centre formula (core.tray.cell_centres_mm) for the tray spec, the vision grid and the renderer."""

import numpy as np
import pytest

from classifier.grid import nominal_boxes
from core.tray import cell_centres_mm, parse_tray_spec
from scene.materials import MATERIAL_TABLE
from scene.tray_body import CellGrid


@pytest.mark.parametrize("preset", ["21", "200", "7x3"])
def test_every_cell_centre_is_the_same_everywhere(preset):
    spec = parse_tray_spec(preset)
    centres = spec.centres_mm()
    assert centres.shape == (spec.cell_count, 2)
    rendered = CellGrid.from_spec(spec, next(iter(MATERIAL_TABLE.values())))
    boxes = nominal_boxes(spec, 2.0)
    for cell in spec.cells():
        assert tuple(centres[cell.index]) == spec.centre_mm(cell.row, cell.col)
        assert rendered.cell_centre_mm(cell.row - 1, cell.col - 1) == spec.centre_mm(cell.row, cell.col)
        assert (boxes[cell.index, :2] + boxes[cell.index, 2:]) / 4 == pytest.approx(centres[cell.index])
    # row-major, pitch apart, the grid centred in the outer size
    assert centres[1, 0] - centres[0, 0] == pytest.approx(spec.pitch_x_mm)
    assert centres.mean(axis=0) == pytest.approx((spec.outer_x_mm / 2, spec.outer_y_mm / 2))


def test_the_formula_broadcasts_rows_against_columns():
    grid = cell_centres_mm((10.0, 20.0), (5.0, 4.0), np.arange(3)[:, None], np.arange(2)[None, :])
    assert grid.shape == (3, 2, 2)
    assert grid[2, 1].tolist() == [10.0 + 1.5 * 5.0, 20.0 + 2.5 * 4.0]
