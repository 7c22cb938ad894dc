"""An empty cavity left by a replant lost on the way is replanted without a cull (contract point replant_mask).

Culling such a cell again closes the jaw on nothing (CULL_FAILED) and the cell is never
replanted: without replant-only cells, half of all replant failures could never be fixed.
"""

from __future__ import annotations

import pytest
from test_host_line import Bench, _start_line

from core.contract.vocabulary import CellResult, Command, CommandResult
from core.pick_model import PickPhysics
from core.tray import parse_tray_spec
from host.records import Records
from host.service import HostService
from plc_emulator.virtual import EMPTY, VirtualPlc, fast_config


def _rig(bad, empty=()):
    spec = parse_tray_spec("21")
    rig = VirtualPlc(spec, bad, config=fast_config(plc={"hold_tray_after_job": True}, tray={"spec": "21"}),
              physics=PickPhysics(3))
    for index in empty:
        rig.plant.work[index] = EMPTY
    rig.home()
    rig.to_wait_job()
    return rig


def test_a_replant_only_cell_is_fetched_for_not_culled():
    rig = _rig(bad=[8], empty=[5])
    rig.rt.stage_job(job_id=1, tray_rows=3, tray_cols=7, cull_mask=frozenset({5, 8}))
    rig.rt.stage_job(replant_mask=frozenset({5}))
    assert rig.send(Command.START_JOB) == CommandResult.ACCEPTED
    assert rig.finish_job()
    results = rig.rt.status().cell_results
    assert results[5] in (CellResult.OK, CellResult.REPLANT_FAILED)  # never CULL_FAILED: no cull was tried
    assert rig.rt.last_job.counts["culled_ok"] <= 1  # only cell 8's plug can have been pulled
    assert not any(step == "descend_cull" for cell, step, *_ in rig.rt.last_job.timings if cell == 5)


def test_replant_mask_must_lie_in_the_cull_mask_and_a_new_cull_mask_clears_it():
    rig = _rig(bad=[8])
    rig.rt.stage_job(job_id=1, tray_rows=3, tray_cols=7, cull_mask=frozenset({8}))
    rig.rt.stage_job(replant_mask=frozenset({9}))
    assert rig.send(Command.START_JOB) == CommandResult.REFUSED_INVALID_JOB
    assert "replant_mask cell 9 is not in cull_mask" in rig.rt.status().command_message
    rig.rt.stage_job(cull_mask=frozenset({8, 9}))  # clears the replant mask
    assert rig.send(Command.START_JOB) == CommandResult.ACCEPTED
    assert rig.finish_job()
    assert rig.rt.status().cell_results[9] != CellResult.NOT_IN_JOB


@pytest.mark.slow
def test_the_host_retries_a_lost_replant_as_replant_only(tmp_path):
    bench = Bench(tmp_path, spec_name="21", seed=4, plc={"hold_tray_after_job": True}, cull={"verify_rounds": 1})
    # the first replant is lost on the way, and so is the seedling the PLC fetches for it in the same job
    # (pick.replant_retries = 1 in the defaults): the cell is left to the host
    bench.rig.plant.physics.force_failures(1 + bench.config.pick.replant_retries, "replant")
    service = HostService(bench.config, plc_url=bench.url, camera_source=str(bench.image), verify_camera_source="",
                          db_path=str(tmp_path / "r.db"), image_dir=str(tmp_path / "img")).start()
    try:
        _start_line(service, bench)
        bench.wait(lambda: service.line.trays_done >= 1, what="tray done")
    finally:
        service.stop()
        bench.stop()
    records = Records(tmp_path / "r.db")
    (tray,) = records.tray_rows()
    first, retry = records.jobs(tray["tray_id"])
    lost = [c.idx for c in records.cells(tray["tray_id"], 0) if c.outcome == "replant_failed"]
    assert lost and set(lost) <= set(retry.cells)
    # the lost one was replanted straight from the supply: the PLC never reported it as a plug that stayed
    assert all(bench.rig.rt.status().cell_results[i] != CellResult.CULL_FAILED for i in lost)
    retried = [op for op in records.operations(tray["tray_id"]) if op.round == 1 and op.idx in lost]
    assert retried and all(op.cull_ok is None for op in retried)  # no cull was tried: never read as a second cull
    records.close()
