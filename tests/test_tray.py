import itertools

import pytest

from core.tray import MAX_CELLS, PRESETS, TraySpec, TraySpecError, parse_tray_spec

EXPECTED_GRIDS = {21: (3, 7), 32: (4, 8), 50: (5, 10), 72: (6, 12), 105: (7, 15), 128: (8, 16), 200: (10, 20), 288: (12, 24)}


@pytest.mark.parametrize("holes", sorted(EXPECTED_GRIDS))
def test_preset_grid_and_every_cell_centre(holes):
    spec = parse_tray_spec(str(holes))
    rows, cols = EXPECTED_GRIDS[holes]
    assert (spec.rows, spec.cols, spec.cell_count) == (rows, cols, holes)
    assert (spec.outer_x_mm, spec.outer_y_mm) == (540.0, 280.0)
    pitch_x, pitch_y = (540 - 20) / cols, (280 - 20) / rows
    assert spec.pitch_x_mm == pytest.approx(pitch_x)
    assert spec.pitch_y_mm == pytest.approx(pitch_y)
    assert 0 < spec.cell_top_x_mm < spec.pitch_x_mm and 0 < spec.cell_top_y_mm < spec.pitch_y_mm
    for row, col in itertools.product(range(1, rows + 1), range(1, cols + 1)):
        x, y = spec.centre_mm(row, col)
        assert x == pytest.approx(10 + (col - 0.5) * pitch_x, abs=1e-9)
        assert y == pytest.approx(10 + (row - 0.5) * pitch_y, abs=1e-9)
    # the grid is centred in the outer size
    first, last = spec.centre_mm(1, 1), spec.centre_mm(rows, cols)
    assert first[0] + last[0] == pytest.approx(540.0)
    assert first[1] + last[1] == pytest.approx(280.0)


def test_row_major_index_and_working_order():
    spec = parse_tray_spec("50")
    cells = list(spec.cells())
    assert [(c.row, c.col) for c in cells[:12]] == [(1, c) for c in range(1, 11)] + [(2, 1), (2, 2)]
    for cell in cells:
        assert cell.index == (cell.row - 1) * spec.cols + (cell.col - 1) == spec.index(cell.row, cell.col)
        assert spec.cell_at(cell.index) == cell


def test_custom_grid_and_preset_equivalence():
    assert parse_tray_spec("5x10") == parse_tray_spec("50")
    custom = parse_tray_spec("9x13")
    assert (custom.rows, custom.cols, custom.name) == (9, 13, "9x13")
    assert parse_tray_spec(" 4 X 8 ").name == "32"


@pytest.mark.parametrize(
    "text, message",
    [
        ("51", "no preset with 51 holes"),
        ("abc", "expected a preset hole count"),
        ("0x5", "rows 0 is out of range"),
        ("5x65", "cols 65 is out of range"),
        ("40x40", "at most 1024 are supported"),
    ],
)
def test_bad_specs_name_the_problem(text, message):
    with pytest.raises(TraySpecError, match=message):
        parse_tray_spec(text)


def test_cells_outside_the_tray_are_refused():
    spec = parse_tray_spec("21")
    with pytest.raises(TraySpecError, match=r"cell \(4,1\) is outside tray 21"):
        spec.centre_mm(4, 1)
    with pytest.raises(TraySpecError, match="index 21 is outside"):
        spec.cell_at(21)


def test_explicit_geometry_is_checked():
    with pytest.raises(TraySpecError, match="pitch_x_mm 60 x 10 cols = 600 mm does not fit outer_x_mm 540"):
        TraySpec(rows=5, cols=10, pitch_x_mm=60, pitch_y_mm=50, cell_top_x_mm=50, cell_top_y_mm=45)
    with pytest.raises(TraySpecError, match="cell_top_y_mm 60 must be > 0 and <= pitch_y_mm 50"):
        TraySpec(rows=5, cols=10, pitch_x_mm=50, pitch_y_mm=50, cell_top_x_mm=45, cell_top_y_mm=60)
    assert max(r * c for r, c, _ in PRESETS.values()) <= MAX_CELLS
