"""bench_speed's step breakdown: the docs' table of where a cycle's time goes is read from it."""

import pytest

from bench.bench_speed import profiles, work_trays


@pytest.mark.parametrize("name", ["paper", "defaults"])
def test_the_step_times_add_up_to_the_cycle_seconds_blended_or_not(name):
    measured = work_trays(profiles("21")[name], trays=2, seed=3)
    steps = measured["step_s_per_cell"]
    assert {"to_cell", "lift_cull", "to_cell_replant", "descend_replant"} <= steps.keys()
    assert all(v >= 0 for v in steps.values())
    total_s = sum(steps.values()) * measured["cycles"]
    assert total_s == pytest.approx(measured["cycle_s"], rel=0.01, abs=0.05 * len(steps))
