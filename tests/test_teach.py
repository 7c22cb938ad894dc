"""Three-point teach-in (AgriEngineering 2024, eqs. 5-6) on rotated and sheared trays."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.teach import TeachError, TrayFrame
from core.tray import parse_tray_spec


def affine_pose(rotation_deg: float, shear_deg: float, origin: tuple[float, float]):
    """Tray mm -> machine mm for a tray turned by rotation_deg whose columns lean by shear_deg."""
    a = math.radians(rotation_deg)
    s = math.radians(shear_deg)
    ux = (math.cos(a), math.sin(a))  # along a row
    uy = (-math.sin(a + s), math.cos(a + s))  # along a column, leaning by the shear

    def to_machine(x: float, y: float) -> tuple[float, float]:
        return (origin[0] + x * ux[0] + y * uy[0], origin[1] + x * ux[1] + y * uy[1])

    return to_machine


def eq6(p11, p1n, pm1, rows, cols, i, j):
    """The paper's eq. 6, written out literally."""
    x = p11[0] + (j - 1) * (p1n[0] - p11[0]) / (cols - 1) + (i - 1) * (pm1[0] - p11[0]) / (rows - 1)
    y = p11[1] + (i - 1) * (pm1[1] - p11[1]) / (rows - 1) + (j - 1) * (p1n[1] - p11[1]) / (cols - 1)
    return x, y


@pytest.mark.parametrize("holes", ["21", "50", "200", "288"])
def test_rotated_and_sheared_tray_matches_eq6_and_the_true_pose(holes):
    spec = parse_tray_spec(holes)
    pose = affine_pose(rotation_deg=6.5, shear_deg=1.8, origin=(713.25, 98.5))
    truth = {(c.row, c.col): pose(*spec.centre_mm(c.row, c.col)) for c in spec.cells()}
    p11, p1n, pm1 = truth[(1, 1)], truth[(1, spec.cols)], truth[(spec.rows, 1)]
    frame = TrayFrame.taught(spec, p11, p1n, pm1)
    for (row, col), expected in truth.items():
        got = frame.machine_xy(row, col)
        assert got == pytest.approx(eq6(p11, p1n, pm1, spec.rows, spec.cols, row, col), abs=1e-9)
        assert got == pytest.approx(expected, abs=1e-9)
    assert frame.rotation_deg == pytest.approx(6.5, abs=1e-9)
    assert frame.shear_deg == pytest.approx(1.8, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(
    holes=st.sampled_from(["21", "32", "50", "72", "105", "128", "200", "288"]),
    rotation=st.floats(-15, 15),
    shear=st.floats(-3, 3),
    ox=st.floats(0, 1000),
    oy=st.floats(0, 300),
)
def test_any_pose_is_reproduced(holes, rotation, shear, ox, oy):
    spec = parse_tray_spec(holes)
    pose = affine_pose(rotation, shear, (ox, oy))
    p11, p1n, pm1 = (pose(*spec.centre_mm(r, c)) for r, c in ((1, 1), (1, spec.cols), (spec.rows, 1)))
    frame = TrayFrame.taught(spec, p11, p1n, pm1)
    for cell in spec.cells():
        assert frame.machine_xy(cell.row, cell.col) == pytest.approx(pose(*spec.centre_mm(cell.row, cell.col)), abs=1e-9)


def test_pose_taught_on_one_tray_carries_to_another_spec():
    pose = affine_pose(rotation_deg=-4.0, shear_deg=0.7, origin=(700.0, 120.0))
    taught_spec, other = parse_tray_spec("50"), parse_tray_spec("200")
    frame = TrayFrame.taught(taught_spec, *(pose(*taught_spec.centre_mm(r, c)) for r, c in ((1, 1), (1, 10), (5, 1))))
    moved = frame.for_spec(other)
    for cell in other.cells():
        assert moved.machine_xy(cell.row, cell.col) == pytest.approx(pose(*other.centre_mm(cell.row, cell.col)), abs=1e-9)


def test_nominal_frame_is_the_perfect_placement():
    spec = parse_tray_spec("32")
    frame = TrayFrame.nominal(spec, (700.0, 110.0))
    assert frame.machine_xy(1, 1) == pytest.approx((700 + 10 + 65 / 2, 110 + 10 + 65 / 2))
    assert frame.machine_xy(4, 8) == pytest.approx((700 + 530 - 65 / 2, 110 + 270 - 65 / 2))
    assert frame.teach_points[1] == pytest.approx(frame.machine_xy(1, 8))


def test_one_row_tray_takes_the_row_direction_perpendicular():
    spec = parse_tray_spec("1x5")
    frame = TrayFrame.taught(spec, (100.0, 100.0), (500.0, 100.0), (100.0, 100.0))
    assert frame.machine_xy(1, 3) == pytest.approx((300.0, 100.0))
    assert frame.shear_deg == pytest.approx(0.0)


def test_collinear_or_bad_points_are_refused():
    spec = parse_tray_spec("50")
    with pytest.raises(TeachError, match="collinear"):
        TrayFrame.taught(spec, (0, 0), (100, 0), (50, 0))
    with pytest.raises(TeachError, match=r"taught point \(1,N\) must be two numbers"):
        TrayFrame.taught(spec, (0, 0), (100,), (0, 50))
    with pytest.raises(TeachError, match="must be finite"):
        TrayFrame.taught(spec, (0, 0), (float("nan"), 0), (0, 50))
