"""The host's decisions without a bus: cull policy, path order, verification ledger."""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.config import CullConfig, load_config
from core.motion import trapezoid_s
from core.tour import Layout, Motion, plan, tour_s
from core.tray import parse_tray_spec
from host.policy import CellDecision, cull_set, decide
from host.verify import PlcCellResults, TrayLedger

CONFIG = load_config()
MOTION = Motion.from_config(CONFIG)


def _cell(index, cls, confidence):
    return SimpleNamespace(index=index, cls=cls, confidence=confidence)


# --- policy ----------------------------------------------------------------------------------


def test_confident_cells_follow_the_cull_classes():
    cells = [_cell(0, "healthy", 0.99), _cell(1, "weak", 0.9), _cell(2, "empty", 0.8)]
    decisions = decide(cells, CullConfig())
    assert [d.action for d in decisions] == ["keep", "cull", "cull"]
    assert not any(d.unsure for d in decisions)
    only_empty = decide(cells, CullConfig(classes=("empty",)))
    assert cull_set(only_empty) == {2}


@pytest.mark.parametrize("rule, expected", [("cull", {0, 1, 3}), ("keep", {1})])
def test_unsure_cells_follow_the_rule_and_are_flagged(rule, expected):
    cells = [_cell(0, "healthy", 0.5), _cell(1, "weak", 0.95), _cell(2, "healthy", 0.61), _cell(3, None, None)]
    decisions = decide(cells, CullConfig(confidence_min=0.6, unsure_action=rule))
    assert cull_set(decisions) == expected
    assert [d.unsure for d in decisions] == [True, False, False, True]
    assert "unsure (healthy at 0.50 < 0.60)" in decisions[0].reason and "unreadable" in decisions[3].reason


# --- path ------------------------------------------------------------------------------------


def test_trapezoid_and_triangle_moves():
    # 600 mm/s, 3000 mm/s^2: 120 mm to reach cruise speed
    assert trapezoid_s(1200, 600, 3000) == pytest.approx(1200 / 600 + 0.2)
    assert trapezoid_s(30, 600, 3000) == pytest.approx(2 * (30 / 3000) ** 0.5)
    assert trapezoid_s(0, 600, 3000) == 0.0


def _layout(spec_name="50", supply_next=0, start=(0.0, 0.0)):
    return Layout.from_config(CONFIG, parse_tray_spec(spec_name), supply_next=supply_next, start_xy=start)


def test_row_major_is_the_papers_order():
    assert plan([12, 3, 40, 7], "row-major", _layout(), MOTION) == [3, 7, 12, 40]
    with pytest.raises(ValueError, match="unknown path order"):
        plan([1], "shortest", _layout(), MOTION)


@pytest.mark.parametrize("seed", range(4))
def test_optimized_order_is_the_best_tour_on_small_jobs(seed):
    rng = np.random.default_rng(seed)
    cells = sorted(rng.choice(21, 6, replace=False).tolist())
    layout = _layout("21", supply_next=int(rng.integers(0, 21)), start=(float(rng.uniform(0, 1700)), 40.0))
    best = min(tour_s(p, layout, MOTION) for p in itertools.permutations(cells))
    optimized = plan(cells, "optimized", layout, MOTION)
    assert sorted(optimized) == cells
    assert tour_s(optimized, layout, MOTION) == pytest.approx(best)


@settings(max_examples=25, deadline=None)
@given(st.sets(st.integers(0, 71), min_size=1, max_size=30), st.integers(0, 71))
def test_optimized_order_is_a_permutation_never_slower(cells, supply_next):
    layout = _layout("72", supply_next=supply_next)
    optimized = plan(cells, "optimized", layout, MOTION)
    assert sorted(optimized) == sorted(cells)
    assert tour_s(optimized, layout, MOTION) <= tour_s(sorted(cells), layout, MOTION) + 1e-9


def test_supply_is_taken_row_major_and_restarts_on_a_fresh_tray():
    layout = _layout("21", supply_next=20)
    spec = layout.supply.spec
    assert layout.supply_xy(0) == layout.supply.machine_xy(spec.rows, spec.cols)
    assert layout.supply_xy(1) == layout.supply.machine_xy(1, 1)


# --- verification ledger -----------------------------------------------------------------------


def _decisions(cull: set[int], unsure: set[int] = frozenset(), n: int = 10) -> list[CellDecision]:
    return [CellDecision(i, "cull" if i in cull else "keep", i in unsure, "") for i in range(n)]


def _results(done, cull_failed=(), replant_failed=()):
    return PlcCellResults(frozenset(done), frozenset(cull_failed), frozenset(replant_failed))


def test_first_pass_and_verified_counts():
    ledger = TrayLedger(_decisions({1, 2, 3, 4}, unsure={4}))
    outcomes = ledger.record_job(_results({1, 2, 3, 4}, cull_failed={2}, replant_failed={3}))
    assert outcomes == {1: "ok", 2: "not_culled", 3: "replant_failed", 4: "ok"}
    # the picture also shows cell 4's seedling fallen over, and a bad cell 7 the first picture missed
    after_check = ledger.record_check(_decisions({2, 3, 4, 7}))
    assert after_check[4] == "replant_failed"
    first = ledger.first_pass()
    assert (first.failed_cells, first.not_culled, first.replant_failed) == (4, 1, 2)
    assert ledger.retry_targets() == {2, 3, 4, 7}
    ledger.start_retry(ledger.retry_targets())
    ledger.record_job(_results({2, 3, 4, 7}, replant_failed={7}))
    ledger.record_check(_decisions({7}))
    final = ledger.final()
    assert (final.failed_cells, final.not_culled, final.replant_failed) == (5, 0, 1)
    assert final.q_pct == pytest.approx(80.0)
    assert ledger.first_pass().q_pct == pytest.approx(25.0)  # unchanged by the retries
    assert ledger.flagged == {4} and ledger.verified
    assert ledger.culled_replanted() == (3 + 4, 1 + 3)


def test_without_a_picture_the_plc_results_decide():
    ledger = TrayLedger(_decisions({0, 5}))
    ledger.record_job(_results({0}))  # stopped before cell 5
    ledger.record_check(None)
    assert ledger.retry_targets() == {5} and not ledger.verified
    final = ledger.final()
    assert (final.failed_cells, final.not_culled, final.replant_failed) == (2, 1, 0)


def test_a_tray_with_nothing_to_cull_scores_none():
    ledger = TrayLedger(_decisions(set()))
    ledger.record_job(_results(set()))
    ledger.record_check(_decisions(set()))
    assert ledger.first_pass().q_pct is None and ledger.retry_targets() == set()


def test_holes_are_plc_replant_failures_not_camera_ones():
    ledger = TrayLedger(_decisions({1, 2, 3}))
    ledger.record_job(_results({1, 2, 3}, replant_failed={2}))
    # the camera finds 2 (empty cavity) and 3 (a seedling fallen over) unqualified
    ledger.record_check(_decisions({2, 3}))
    assert ledger.retry_targets() == {2, 3}
    assert ledger.holes() == {2}  # only the PLC's lost replant left an empty cavity; 3 still holds a plug


def test_a_hole_left_by_a_cut_job_is_replanted_without_a_cull_after_the_resumed_job():
    """Issue 14: the e-stop came with cell 2's plug out (the PLC reports it REPLANT_FAILED); the resumed job works
    the rest (5); the check after it finds 2 empty: a replant-only retry, never a cull gripping nothing."""
    ledger = TrayLedger(_decisions({1, 2, 5}))
    ledger.record_job(_results({1, 2}, replant_failed={2}))  # cut before 5
    ledger.start_retry([5], resumes=True)
    ledger.record_job(_results({5}))
    ledger.record_check(_decisions({2}))
    assert ledger.retry_targets() == {2} and ledger.holes() == {2}
    ledger.start_retry([2])
    ledger.record_job(_results({2}))  # replanted; the camera then sees it fallen over: a cull next time
    ledger.record_check(_decisions({2}))
    assert ledger.holes() == set()
