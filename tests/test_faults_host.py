"""A shift with faults (issue 14): a job cut off by an e-stop ends in a true state, never `done` with Q 0 %.

The host against the PLC runtime over real Modbus TCP (tests/test_host_line.py's bench): the
e-stop goes through the host's own command, the recovery is the operator's (reset alarm, home,
start), and the records are read back from the SQLite file.
"""

from __future__ import annotations

import pytest
from fault_rig import fault_bench, host_on  # noqa: F401 - the fixture
from test_host_line import _start_line

from core.contract.vocabulary import State
from host.records import Records
from host.service import HostService
from host.verify import PlcCellResults


def _estop_mid_job(service: HostService, b) -> None:
    """Cut the first job after its first cell, then recover as the operator would: reset alarm, home, start."""
    b.wait(lambda: b.status().state == State.AUTO_WORKING and b.status().cells_done >= 1, what="first cell done")
    assert service.command("estop", user="test").ok
    b.wait(lambda: b.status().state == State.ESTOP, what="e-stop")
    b.wait(lambda: service.line.tray_in_hand() and service.line.tray_in_hand()["phase"] == "interrupted",
           what="the host sees the job cut")


def _recover(service: HostService, b) -> None:
    assert service.command("reset_alarm", user="test").ok
    b.wait(lambda: b.status().state == State.BOOT, what="reset")
    _start_line(service, b)


@pytest.mark.slow
def test_a_job_cut_by_an_estop_is_finished_after_the_recovery(rig, tmp_path):
    b = rig(seed=4, plc={"hold_tray_after_job": True})
    service = host_on(b, tmp_path)
    try:
        _start_line(service, b)
        _estop_mid_job(service, b)
        assert service.line.trays_done == 0  # not closed as done while the machine stands
        _recover(service, b)
        b.wait(lambda: service.line.trays_done >= 1, what="tray done")
    finally:
        service.stop()
    records = Records(tmp_path / "r.db")
    (tray,) = records.tray_rows()
    cut, rest = records.jobs(tray["tray_id"])
    decided = sorted(c.idx for c in records.cells(tray["tray_id"], 0) if c.action == "cull")
    assert cut.status == "stopped" and cut.result == "cut: e-stop" and rest.status == "done"
    ops = records.operations(tray["tray_id"])
    done_first = {op.idx for op in ops if op.round == 0}
    assert done_first and set(rest.cells) == set(decided) - done_first  # the rest, as the PLC's bitmaps had it
    assert sorted(op.idx for op in ops) == decided  # every bad cell worked once
    assert tray["status"] == "done" and tray["recovery"].startswith("resumed after e-stop: cells ")
    assert tray["failed_cells"] == len(decided) and tray["Q_pct"] is not None and tray["Q_pct"] > 0
    assert tray["parameters"]["picking_depth_mm"] == pytest.approx(b.rig.rt.params["picking_depth_mm"])
    records.close()


@pytest.mark.slow
def test_a_cut_tray_let_pass_is_interrupted_and_left_out_of_the_figures(rig, tmp_path):
    b = rig(seed=4, plc={"hold_tray_after_job": True})
    service = host_on(b, tmp_path)
    try:
        _start_line(service, b)
        _estop_mid_job(service, b)
        answer = service.command("let_pass", user="test")
        assert answer.ok, answer
        _recover(service, b)
        b.wait(lambda: service.line.trays_done >= 1, what="tray let pass")
        b.wait(lambda: b.status().state == State.AUTO_WAIT_TRAY, what="tray released")
        stats = service.statistics()
    finally:
        service.stop()
    (tray,) = stats["trays"]
    assert tray["status"] == "interrupted" and "e-stop; let pass by the operator" in tray["close_reason"]
    assert tray["cells_unworked"] and tray["Q_pct"] is None and tray["throughput_trays_h"] is None
    records = Records(tmp_path / "r.db")
    assert len(records.jobs(tray["tray_id"])) == 1  # nothing more was worked
    worked = {op.idx for op in records.operations(tray["tray_id"])}
    assert not worked & set(tray["cells_unworked"])
    records.close()
    totals = stats["totals"]
    assert totals["trays_by_status"] == {"interrupted": 1} and totals["trays_done"] == 0
    assert totals["interrupted"] == {"trays": 1, "cells_unworked": len(tray["cells_unworked"])}
    assert totals["Q_pct"] is None and totals["failed_cells"] == 0



def test_a_restarted_host_rebuilds_a_resumed_tray_as_one_pass(tmp_path):
    """The rest of a cut job is the same pass continued, also for a host that reads it back from the records."""
    from types import SimpleNamespace

    from core.tray import parse_tray_spec
    from host.policy import CellDecision
    from host.recovery import Recovery
    from host.work import Pending

    records = Records(tmp_path / "r.db")
    tray = records.new_tray(spec_name="21", rows=3, cols=7, capture_seq=1, captured_t_s=1.0, method="cnn",
                            path_order="row-major")
    cut = records.stage_job(tray, 0, job_id=1, cells=[3, 8, 12])
    records.record_operation(cut, idx=3, position=0, cull_ok=True, replant_ok=True, cycle_s=5.0)
    records.update_job(cut, status="stopped", result="cut: e-stop")
    rest = records.stage_job(tray, 1, job_id=2, cells=[8, 12])
    records.update_job(rest, status="accepted")
    decisions = [CellDecision(i, "cull" if i in (3, 8, 12) else "keep", False, "") for i in range(21)]
    work = Recovery(SimpleNamespace(records=records))._restored_work(Pending(tray, 1, parse_tray_spec("21"), decisions))
    assert work.round_no == 1 and work.resumes == 1 and work.order == [8, 12]
    work.ledger.record_job(PlcCellResults(frozenset({8, 12}), frozenset(), frozenset()))
    assert work.ledger.first_pass().failed_cells == 3 and work.ledger.first_pass().not_culled == 0  # one pass, all culled
    records.close()
