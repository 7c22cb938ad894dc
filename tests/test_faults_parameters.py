"""A shift with faults (issue 14): a parameter changed while the PLC is busy is kept, shown waiting, applied
between jobs, and each job's record holds the parameters it ran with; no alarm for a busy PLC."""

from __future__ import annotations

import pytest
from fault_rig import fault_bench, host_on  # noqa: F401 - the fixture
from test_host_line import _start_line

from core.contract.vocabulary import State
from host.records import Records


@pytest.mark.slow
def test_a_parameter_changed_while_the_machine_is_busy_waits_and_runs_with_the_next_job(rig, tmp_path):
    b = rig(seed=4, trays=2, plc={"hold_tray_after_job": True})
    depth = b.rig.rt.params["picking_depth_mm"]
    service = host_on(b, tmp_path)
    try:
        _start_line(service, b)
        b.wait(lambda: b.status().state == State.AUTO_WORKING, what="first job")
        assert service.command("pause", user="test").ok  # paused mid-job: the PLC refuses parameter writes (busy)
        b.wait(lambda: b.status().state == State.PAUSED, what="paused")
        service.set_parameters({"pick.picking_depth_mm": depth - 2.0}, user="ana")
        b.wait(lambda: "pick.picking_depth_mm" in service.parameters()["pending"], what="the change shown pending")
        seen = service.plc.readings
        b.wait(lambda: service.plc.readings > seen + 5, what="readings while paused")
        pending = service.parameters()["pending"]["pick.picking_depth_mm"]
        assert pending == {"desired": depth - 2.0, "in_force": depth, "status": "waiting for the job to end"}
        assert service.command("resume", user="test").ok
        b.wait(lambda: service.line.trays_done >= 2, timeout_s=120, what="two trays done")
        assert service.parameters()["pending"] == {}
    finally:
        service.stop()
    records = Records(tmp_path / "r.db")
    first, second = (records.jobs(t["tray_id"])[0] for t in records.tray_rows())
    assert first.parameters["picking_depth_mm"] == pytest.approx(depth)
    assert second.parameters["picking_depth_mm"] == pytest.approx(depth - 2.0)  # the next job ran with it
    assert b.rig.rt.params["picking_depth_mm"] == pytest.approx(depth - 2.0)
    assert not [a for a in records.alarms() if a["name"] == "PARAMETER_REFUSED"]  # no alarm for a busy PLC
    records.close()
