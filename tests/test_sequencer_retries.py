"""The PLC's own retries within a job (pick.cull_retries, pick.replant_retries; the product defaults 1 and 1).

The jaw's gripping input tells the PLC at once that a plug stayed in its cell (no grip after the lift) or that
the seedling was lost on the way (no grip on arrival): with a retry left it grips the plug again, or fetches
another seedling, in the same job, instead of leaving the cell to the host's re-image and next round. The
paper's profile keeps its single pass.
"""

import pytest

from core.contract.vocabulary import CellResult
from core.pick_model import PickPhysics
from plc_emulator.virtual import VirtualPlc, fast_config, paper_config


class Perfect(PickPhysics):
    """Every pick works, but for the failures forced on it (PickPhysics.force_failures)."""

    def cull_probability(self, *args) -> float:
        return 1.0

    def replant_probability(self, *args) -> float:
        return 1.0


def run(cells, *, config, fail: str, count: int = 1):
    physics = Perfect(0)
    physics.force_failures(count, fail)
    rig = VirtualPlc(config.tray.tray_spec("50"), cells, config=config, physics=physics)
    rig.home()
    rig.to_wait_job()
    rig.start_job(cells)
    assert rig.finish_job(), rig.rt.status().alarm_name
    return rig.rt.last_job


def steps(job, cell):
    return [s for c, s, *_ in job.timings if c == cell]


def test_the_product_defaults_retry_once_in_the_job_and_the_paper_keeps_its_single_pass():
    pick = fast_config().pick
    assert (pick.cull_retries, pick.replant_retries) == (1, 1)
    paper = paper_config().pick
    assert (paper.cull_retries, paper.replant_retries) == (0, 0)


def test_a_plug_that_stayed_put_is_gripped_again_at_once():
    job = run([7, 12], config=fast_config(tray={"spec": "50"}), fail="cull")
    assert job.results[7] == job.results[12] == CellResult.OK
    assert steps(job, 7)[:8] == ["to_cell", "descend_cull", "close_cull", "lift_cull", "release", "descend_cull", "close_cull",
                                 "lift_cull"]
    assert job.counts["cull_failed"] == 0 and job.counts["replanted_ok"] == 2


def test_a_seedling_lost_on_the_way_is_replaced_from_the_supply():
    job = run([7], config=fast_config(tray={"spec": "50"}, cull={"supply_order": "row-major"}), fail="replant")
    assert job.results[7] == CellResult.OK and job.counts["replant_failed"] == 0
    assert steps(job, 7).count("to_supply") == 2 and steps(job, 7).count("release") == 1
    assert job.supply_cells[7] == 1  # the first seedling (supply cell 0) was lost: the cell got the next


@pytest.mark.parametrize("fail, result", [("cull", CellResult.CULL_FAILED), ("replant", CellResult.REPLANT_FAILED)])
def test_the_retries_are_bounded_and_zero_is_the_papers_single_pass(fail, result):
    once = fast_config(tray={"spec": "50"}, pick={"cull_retries": 1, "replant_retries": 1})
    assert run([7], config=once, fail=fail, count=2).results[7] == result  # two failures: one retry is not enough
    single = fast_config(tray={"spec": "50"}, pick={"cull_retries": 0, "replant_retries": 0})
    job = run([7], config=single, fail=fail)
    assert job.results[7] == result and "release" in steps(job, 7)
