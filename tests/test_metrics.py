"""The paper's indicators, checked against rows of its Tables 5 and 6."""

import pytest

from core.metrics import CullCounts, accuracy_pct, breakage_pct, mean_pct, survival_pct, total


@pytest.mark.parametrize(
    "s, s1, s2, q1, q2, q",
    [
        (4, 0, 1, 100.0, 75.0, 75.0),  # Table 5, 21 holes, test 2
        (4, 1, 0, 75.0, 100.0, 75.0),  # Table 5, test 9
        (8, 1, 1, 87.5, 87.5, 75.0),  # Table 6, 32 holes, test 2
        (7, 0, 1, 100.0, 85.71, 85.71),  # Table 6, test 5
    ],
)
def test_rows_of_the_papers_tables(s, s1, s2, q1, q2, q):
    c = CullCounts(s, s1, s2)
    assert (round(c.q1_pct, 2), round(c.q2_pct, 2), round(c.q_pct, 2)) == (q1, q2, q)


def test_average_of_table_6_q1():
    per_tray = [CullCounts(*row) for row in [(4, 0, 0), (8, 1, 1), (5, 1, 0), (5, 0, 1), (7, 0, 1), (5, 1, 0), (4, 0, 1),
                                             (4, 1, 0), (3, 0, 0), (5, 0, 1)]]
    assert mean_pct(c.q1_pct for c in per_tray) == pytest.approx(92.25)
    assert mean_pct(c.q_pct for c in per_tray) == pytest.approx(83.07, abs=0.01)
    summed = total(per_tray)
    assert (summed.failed_cells, summed.not_culled, summed.replant_failed) == (50, 4, 5)


def test_nothing_to_do_is_not_a_score():
    assert CullCounts(0, 0, 0).q_pct is None
    assert mean_pct([None, 80.0]) == 80.0 and mean_pct([]) is None
    assert accuracy_pct(0, 0) is None


def test_breakage_survival_and_bad_counts():
    assert breakage_pct(100.0, 93.3) == pytest.approx(6.7)
    assert survival_pct(20, 21) == pytest.approx(95.238, abs=1e-3)
    with pytest.raises(ValueError, match="cannot exceed"):
        CullCounts(2, 2, 1)
    with pytest.raises(ValueError):
        survival_pct(22, 21)
