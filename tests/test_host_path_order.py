"""The emulated PLC works a job in the order the host gives (its optimized path), or refuses it clearly."""

from __future__ import annotations

import pytest

from core.contract.vocabulary import CellResult, Command, CommandResult
from core.pick_model import PickPhysics
from core.tray import parse_tray_spec
from plc_emulator.refused import Refused
from plc_emulator.virtual import VirtualPlc, fast_config, work_order


def _rig(bad):
    spec = parse_tray_spec("21")
    rig = VirtualPlc(spec, bad, config=fast_config(tray={"spec": "21"}), physics=PickPhysics(1))
    rig.home()
    rig.to_wait_job()
    return rig


def test_the_job_is_worked_in_the_given_order():
    rig = _rig([2, 9, 16])
    rig.rt.stage_job(job_id=4, tray_rows=3, tray_cols=7, cull_mask=frozenset({2, 9, 16}), cull_order=(16, 2, 9))
    assert rig.send(Command.START_JOB) == CommandResult.ACCEPTED
    assert rig.finish_job()
    assert work_order(rig.rt) == [16, 2, 9]
    assert all(rig.rt.status().cell_results[i] != CellResult.PENDING for i in (2, 9, 16))


@pytest.mark.parametrize("order, why", [((9,), "leaves out cell 2"), ((2, 9, 9), "lists cell 9 twice"),
                                        ((2, 9, 16), "cell 16 is not in the staged cull_mask")])
def test_an_order_that_is_not_the_masks_cells_is_refused_at_staging_and_a_new_mask_clears_it(order, why):
    rig = _rig([2, 9])
    rig.rt.stage_job(job_id=4, tray_rows=3, tray_cols=7, cull_mask=frozenset({2, 9}), cull_order=(9, 2))
    with pytest.raises(Refused, match=why) as refused:
        rig.rt.stage_job(cull_order=order)
    assert refused.value.kind == "illegal_value"  # Modbus exception 03
    assert rig.rt.staged.cull_order == (9, 2)  # a refused order changes nothing
    rig.rt.stage_job(cull_mask=frozenset({9, 2}))  # clears the order: row-major again
    assert rig.send(Command.START_JOB) == CommandResult.ACCEPTED
    assert rig.finish_job()
    assert work_order(rig.rt) == [2, 9]


class AlwaysHolds(PickPhysics):
    """Every pick succeeds: the order's own effect (with failures, the k-th pick's outcome lands on another cell)."""

    def cull_succeeds(self, *args) -> bool:
        return True

    def replant_outcome(self, *args) -> str:
        return "ok"


def test_the_optimized_order_is_never_slower_than_row_major_by_the_plcs_cycle_and_the_emulator_agrees():
    from core.cycle_model import CycleModel, Working
    from host.path import plan_job

    config = fast_config(tray={"spec": "50"})
    spec = config.tray.tray_spec("50")
    cells = [2, 7, 11, 24, 30, 38, 46]
    head = (config.axes.park_x_mm, config.axes.park_y_mm)
    order = plan_job(config, spec, cells, "optimized", supply_remaining=spec.cell_count, head_xy=head)
    assert sorted(order) == cells and order != cells
    model = CycleModel(config, spec, Working.from_config(config))
    start = (*head, 0.0)
    assert sum(model.job_s(order, start=start)) < sum(model.job_s(cells, start=start))
    measured = {}
    for name, worked in (("row-major", cells), ("optimized", order)):
        rig = VirtualPlc(spec, cells, config=config, physics=AlwaysHolds(0), start_mm={"x": head[0], "y": head[1], "z": 0.0})
        rig.home()
        rig.to_wait_job()
        rig.rt.stage_job(job_id=1, tray_rows=spec.rows, tray_cols=spec.cols, cull_mask=frozenset(cells),
                         cull_order=tuple(worked))
        assert rig.send(Command.START_JOB) == CommandResult.ACCEPTED and rig.finish_job()
        assert work_order(rig.rt) == list(worked)
        measured[name] = sum(rig.rt.last_job.cycle_s.values())
    assert measured["optimized"] <= measured["row-major"]
