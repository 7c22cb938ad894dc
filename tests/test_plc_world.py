"""The PLC over the real bench world (conveyor.world.BenchWorld) and conveyor controller: the whole
machine side, trays fed by the seeded source, scored at the outfeed against their truth."""

import pytest

from core.contract.vocabulary import CellResult
from plc_emulator.virtual import WorldHost


@pytest.mark.slow
def test_trays_through_the_bench_world_are_worked_and_reported_as_the_truth_has_it():
    host = WorldHost("50", seed=3)
    host.start()
    reports = [host.work_tray() for _ in range(4)]
    host.finish(3)
    scores = {s.tray_id: s for s in host.world.scores()}
    assert len(scores) >= 3
    for report in reports:
        score = scores.get(report["tray_id"])
        if score is None:
            continue  # still on its way to the outfeed
        results = report["status"].cell_results
        cull_failed = sum(results[i] == CellResult.CULL_FAILED for i in report["cells"])
        replant_failed = sum(results[i] == CellResult.REPLANT_FAILED for i in report["cells"])
        assert score.failed_cells == len(report["cells"]) > 0
        assert score.not_culled == cull_failed  # the jaw tells the PLC every plug that stayed
        assert replant_failed <= score.replant_failed  # a seedling that fell over after planting it cannot see
        assert score.healthy_culled == 0
    assert not [e for e in host.world.events if "collision" in e[1]]
    assert host.rt.status().scan.scans > 0
