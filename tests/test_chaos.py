"""bench chaos (issue 14), bounded: a few trays with every fault drawn at random, and a run in which only the host is
killed, 20 times. The checks are the bench's own (bench/bench_chaos.py), from the bench world's truth and the records."""

from __future__ import annotations

import pytest

from bench.bench_chaos import chaos


def _held(figures: dict) -> None:
    failed = {name: result for name, result in figures["checks"].items() if result != "held"}
    assert not failed, (failed, figures["faults"], figures["trays_by_status"])


@pytest.mark.slow
def test_a_few_trays_through_every_kind_of_fault_keep_the_records_true():
    """Seed 11 meets a jam: the reset of CONVEYOR_JAM re-syncs the conveyor, which runs the trays on the belt out
    unworked; the host kept their records open ("pictured, waiting for the station") for ever before."""
    figures = chaos(trays=4, seed=11, timeout_s=240, gap_s=(0.3, 1.5))
    assert sum(figures["faults"].values()) >= 4
    _held(figures)


@pytest.mark.slow
def test_a_host_killed_20_times_misses_no_picture_skips_no_check_and_the_line_goes_back_to_auto_by_itself():
    """Issue 14's acceptance: no tray passes unworked for want of a picture the camera still had, no job ends without
    its check, the line is back in auto after each kill without an operator (the checks of those names)."""
    figures = chaos(trays=18, seed=5, timeout_s=480, kinds=("host_kill",), weights=(1,), gap_s=(0.2, 1.0), most=20)
    assert figures["faults"] == {"host_kill": 20}, figures["faults"]
    _held(figures)
    assert figures["trays_by_status"].get("done", 0) >= 15  # nothing but the host failed: the trays were worked
